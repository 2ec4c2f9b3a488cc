"""A stage's outs, copied aside before its run and put back as they were after a failed one.

:func:`backup` copies the outs ``dvc.yaml`` declares to ``.dvc/tmp/ssmdp-backup/<stage>``, with a
``COMPLETE`` marker once the copy is whole; :func:`restore` puts back only the outs that differ, each
by a rename where it can be, so a restore needs no free space and leaves no half-written file.
:mod:`ssmdp.stage` decides when.
"""

from __future__ import annotations

import errno
import os
import shutil
from pathlib import Path

import yaml

BACKUP_ROOT = Path(".dvc/tmp/ssmdp-backup")
#: The marker of a whole backup: one without it was cut short, and its outs were never touched.
COMPLETE = "COMPLETE"


class RestoreError(RuntimeError):
    """Putting the outs back stopped part-way; the message says which are back and where the rest are."""


def backup_dir(stage: str) -> Path:
    return BACKUP_ROOT / stage.replace("/", "_")


def backup(stage: str, outs: list[Path]) -> Path:
    """Copy the existing ``outs`` aside; a ``COMPLETE`` marker says the copy is whole."""
    root = backup_dir(stage)
    shutil.rmtree(root, ignore_errors=True)
    (root / "files").mkdir(parents=True)
    present = []
    for out in outs:
        dest = root / "files" / out
        if out.is_file():
            dest.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(out, dest)
            present.append(str(out))
        elif out.is_dir():
            shutil.copytree(out, dest)
            present.append(str(out))
    (root / "outs.yaml").write_text(yaml.safe_dump({"outs": [str(o) for o in outs], "present": present}))
    (root / COMPLETE).touch()
    return root


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    else:
        path.unlink(missing_ok=True)


def _same(a: Path, b: Path) -> bool:
    """Whether ``a`` and ``b`` are the same files (or trees of them), byte for byte."""
    if a.is_file() and b.is_file():
        if a.stat().st_size != b.stat().st_size:
            return False
        with a.open("rb") as fa, b.open("rb") as fb:
            while chunk := fa.read(1 << 20):
                if chunk != fb.read(len(chunk)):
                    return False
        return True
    if a.is_dir() and b.is_dir():
        names = sorted(p.name for p in a.iterdir())
        return names == sorted(p.name for p in b.iterdir()) and all(_same(a / n, b / n) for n in names)
    return False


def _move(src: Path, dst: Path) -> None:
    """Rename ``src`` onto ``dst`` (which is no directory): no space needed, never half-written.

    Across file systems, copy next to ``dst`` and rename that; the copy is deleted if it fails.
    """
    try:
        os.replace(src, dst)
        return
    except OSError as err:
        if err.errno != errno.EXDEV:
            raise
    tmp = dst.with_name(f".{dst.name}.restore.tmp")
    try:
        if src.is_dir():
            shutil.copytree(src, tmp)
        else:
            shutil.copy2(src, tmp)
        os.replace(tmp, dst)
    except BaseException:
        _remove(tmp)
        raise
    _remove(src)


def _put_back(saved: Path | None, out: Path) -> None:
    """Make ``out`` its backup ``saved`` again (``None``: it did not exist), touching it only if it differs.

    The copy is moved, not copied, out of the backup, so a copy missing from it was put back already.
    """
    if saved is None:
        _remove(out)
        return
    if not saved.exists() or _same(saved, out):
        return
    out.parent.mkdir(parents=True, exist_ok=True)
    if not (saved.is_dir() or out.is_dir()):
        _move(saved, out)
        return
    # A directory cannot be renamed onto an existing one: set the run's version aside for the swap,
    # and back again if the swap fails, so that the out is never missing.
    aside = out.with_name(f".{out.name}.restore.old")
    _remove(aside)
    if out.exists() or out.is_symlink():
        os.replace(out, aside)
    try:
        _move(saved, out)
    except BaseException:
        if not out.exists() and aside.exists():
            os.replace(aside, out)
        raise
    _remove(aside)


def restore(root: Path) -> list[str]:
    """Put the outs recorded in ``root`` back as they were (removing those that did not exist).

    Only the outs that differ from their copies are touched, each by a rename where it can be: a
    restore needs no free space, and what the run did not change keeps its inode and mtime. If it
    stops part-way (any OSError: ENOSPC when the backup is on another file system), a
    :class:`RestoreError` says which outs are back and that the rest are still in ``root``, no
    temporary file is left, and ``--restore`` later carries on from there.
    """
    record = yaml.safe_load((root / "outs.yaml").read_text())
    present = set(record["present"])
    done: list[str] = []
    for out in record["outs"]:
        try:
            _put_back(root / "files" / out if out in present else None, Path(out))
        except OSError as err:
            pending = [o for o in record["outs"] if o not in done]
            why = err.strerror or (os.strerror(err.errno) if err.errno else str(err))
            why += f": {err.filename}" if err.filename else ""
            raise RestoreError(
                f"[stage] {root.name}: restoring its outs stopped ({why}); as they were: "
                f"{', '.join(done) or 'none'}; not yet: {', '.join(pending)}, whose copies are still in "
                f"{root}; free some space and run `python -m ssmdp.stage --restore`"
            ) from err
        done.append(out)
    shutil.rmtree(root)
    return sorted(present)
