"""Does a code change keep every result? The tiny pipeline at a base revision and at the work tree.

    python -m ssmdp.equivalence --base <rev> [--tasks HalfCheetah-v5 Ant-v5] [--report FILE]

Both sides are scratch copies (:func:`ssmdp.demo.scratch_copy`) on the same tiny settings
(:func:`ssmdp.demo.tiny_params`), each run by ``dvc repro`` with its own ``ssmdp`` first on the path.
Every out that either side's ``dvc.lock`` lists is then compared, file by file: bit for bit, except
where ``docs/design.md`` says a run is not bit-identical (see :data:`VOLATILE_KEYS` and
:func:`same_file`). Prints ``equivalent`` and exits 0, or names the first out that differs and the
stage that made it and exits 1. Sides are cached by their content (code, notebooks, tiny
settings), so a second check against the same base, or a check against the commit that the last
checked work tree became, runs one side.

The default tasks cover every task-specific code path at a tiny budget: HalfCheetah's PPO
overrides and Ant's warm-started adversary, besides the frontier on Ray, the rate gates and the burst
diagnostic that every task runs.
"""

from __future__ import annotations

import argparse
import datetime as dt
import hashlib
import io
import json
import os
import re
import shutil
import subprocess
import sys
import tarfile
import zipfile
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import yaml

from ssmdp.demo import REPO, SCRATCH_MARKER, claim, scratch_copy, tiny_params
from ssmdp.layout import DVC_LOCK, MANIFEST_FILE, PARAMS_FILE

#: Tasks whose tiny pipelines cover every task-specific code path (see the module docstring).
DEFAULT_TASKS = ("HalfCheetah-v5", "Ant-v5")
#: Where finished base sides are kept, one folder per (commit, tasks, tiny settings).
DEFAULT_CACHE = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "ssmdp-equivalence"
#: Marks a side whose ``dvc repro`` finished, so a cached side is only ever a whole one.
DONE_MARKER = ".ssmdp-equivalence-done"
#: A side's ``dvc repro`` output.
LOG = "repro.log"
#: Files no stage reads: a change to them alone keeps every out. (ssmdp.demo's tiny settings are
#: in each side's params.yaml, which the key reads.)
NOT_RUN = ("docs", "records", "experiments", "benchmarks", "tests", "tools", "README.md")
NOT_RUN_MODULES = ("ssmdp/equivalence.py", "ssmdp/demo.py")
#: JSON keys and CSV columns that measure the run, not its result: wall-clock durations, speeds, dates,
#: and the sha256 of other files (SB3 stamps ``model.zip`` with the time of its save; every file
#: such a hash names is an out compared on its own).
VOLATILE_KEYS = ("seconds", "wall", "date", "duration", "per_second", "sha256")
#: Members of SB3's ``model.zip`` that describe the machine, not the model.
VOLATILE_ZIP_MEMBERS = ("system_info.txt",)
#: A memory address in a repr (``<function f at 0x7f...>``).
ADDRESS = re.compile(r" at 0x[0-9a-f]+")


@dataclass
class Difference:
    """The first out that differs, the stage that made it, and how."""

    path: str
    stage: str
    why: str


@dataclass
class Report:
    """What one check compared, and its verdict (written with ``--report``)."""

    base: str
    head: str
    date: str
    tasks: list[str]
    targets: list[str]
    compared: int = 0
    skipped: list[str] = field(default_factory=list)
    new_stages: list[str] = field(default_factory=list)
    differing_stages: list[str] = field(default_factory=list)
    difference: Difference | None = None

    @property
    def equivalent(self) -> bool:
        return self.difference is None


def git(args: Sequence[str], repo: Path) -> str:
    """``git args`` in ``repo``; its stdout, stripped."""
    return subprocess.run(["git", *args], cwd=repo, check=True, capture_output=True, text=True).stdout.strip()


def head_description(repo: Path) -> str:
    """The work tree as ``<commit>`` or ``<commit>+changes`` when it differs from that commit."""
    commit = git(["rev-parse", "HEAD"], repo)
    dirty = git(["status", "--porcelain", "--untracked-files=no"], repo)
    return f"{commit}+changes" if dirty else commit


def export_revision(rev: str, dest: Path, repo: Path) -> Path:
    """The tracked files of ``rev``, minus the artefacts, as a fresh scratch copy at ``dest``."""
    from ssmdp.demo import ARTEFACTS

    claim(dest)
    if dest.exists():
        if not (dest / SCRATCH_MARKER).is_file():
            raise FileExistsError(f"{dest} exists and is not a scratch copy made by ssmdp")
        shutil.rmtree(dest)
    dest.mkdir(parents=True)
    archive = subprocess.run(
        ["git", "archive", "--format=tar", rev], cwd=repo, check=True, capture_output=True
    )
    with tarfile.open(fileobj=io.BytesIO(archive.stdout)) as tar:
        members = [m for m in tar.getmembers() if m.name.split("/")[0] not in ARTEFACTS]
        tar.extractall(dest, members=members, filter="data")
    (dest / SCRATCH_MARKER).write_text("a scratch copy of ssmdp; ssmdp.equivalence may replace it\n")
    subprocess.run(["git", "init", "-q"], cwd=dest, check=True)
    return dest


def write_tiny_params(side: Path, tasks: Sequence[str]) -> str:
    """Cut ``side``'s params.yaml down to the tiny settings of ``tasks``; return their text."""
    params = tiny_params(yaml.safe_load((side / PARAMS_FILE).read_text()), tasks)
    text = yaml.safe_dump(params, sort_keys=False)
    (side / PARAMS_FILE).write_text(text)
    return text


def run_side(side: Path, targets: Sequence[str], log: Path) -> None:
    """``dvc repro [targets]`` in ``side`` with ``side``'s own ``ssmdp`` first on the path."""
    bindir = str(Path(sys.executable).parent)
    env = {
        **os.environ,
        "PATH": bindir + os.pathsep + os.environ.get("PATH", ""),
        "PYTHONPATH": str(side),
    }
    probe = [sys.executable, "-c", "import ssmdp, pathlib; print(pathlib.Path(ssmdp.__file__).resolve())"]
    found = subprocess.run(
        probe, cwd=side, env=env, check=True, capture_output=True, text=True
    ).stdout.strip()
    if not Path(found).is_relative_to(side.resolve()):
        raise RuntimeError(f"{side}: imports ssmdp from {found}, not its own copy")
    with log.open("w") as out:
        code = subprocess.run(
            [sys.executable, "-m", "dvc", "repro", *targets], cwd=side, env=env, stdout=out,
            stderr=subprocess.STDOUT,
        ).returncode  # fmt: skip
    if code:
        raise RuntimeError(f"dvc repro failed in {side} (exit {code}); see {log}")


def lock_outs(side: Path) -> dict[str, str]:
    """Every out path of ``side``'s ``dvc.lock``, with the stage that made it."""
    lock = yaml.safe_load((side / DVC_LOCK).read_text()) or {}
    return {
        out["path"]: stage for stage, entry in lock.get("stages", {}).items() for out in entry.get("outs", [])
    }


def _strip_volatile(value: Any) -> Any:
    if isinstance(value, dict):
        return {
            k: _strip_volatile(v)
            for k, v in value.items()
            if not any(tag in k.lower() for tag in VOLATILE_KEYS)
        }
    if isinstance(value, list):
        return [_strip_volatile(v) for v in value]
    return value


def _same_zip(a: Path, b: Path) -> str | None:
    import torch

    with zipfile.ZipFile(a) as za, zipfile.ZipFile(b) as zb:
        names = sorted(set(za.namelist()) | set(zb.namelist()))
        for name in names:
            if name.split("/")[-1] in VOLATILE_ZIP_MEMBERS:
                continue
            if name not in za.namelist() or name not in zb.namelist():
                return f"member {name} is on one side only"
            da, db = za.read(name), zb.read(name)
            if da == db:
                continue
            if name == "data" and _sb3_description(da) == _sb3_description(db):
                continue
            if name.endswith(".pth"):
                ta = torch.load(io.BytesIO(da), weights_only=True, map_location="cpu")
                tb = torch.load(io.BytesIO(db), weights_only=True, map_location="cpu")
                if _same_tensors(ta, tb):
                    continue
            return f"member {name} differs"
    return None


def _sb3_description(data: bytes) -> Any:
    """SB3's ``data`` member of ``model.zip`` without what describes the process that saved it: the
    wall-clock ``start_time``, cloudpickled callables (which hold their source file's path) and the
    memory addresses in the reprs of methods. ssmdp reads only the policy's tensors from the file."""

    def strip(value: Any) -> Any:
        if isinstance(value, dict):
            return {k: strip(v) for k, v in value.items() if k not in (":serialized:", "start_time")}
        if isinstance(value, list):
            return [strip(v) for v in value]
        return ADDRESS.sub("", value) if isinstance(value, str) else value

    return strip(json.loads(data))


def _same_tensors(a: Any, b: Any) -> bool:
    import torch

    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same_tensors(a[k], b[k]) for k in a)
    if isinstance(a, torch.Tensor) and isinstance(b, torch.Tensor):
        return a.dtype == b.dtype and a.shape == b.shape and bool(torch.equal(a, b))
    return a == b


def same_file(a: Path, b: Path) -> str | None:
    """``None`` if ``a`` and ``b`` hold the same result, else why not.

    Bytes first. Where bytes differ, what ``docs/design.md`` allows to differ is set aside: JSON keys
    and CSV columns that time the run (:data:`VOLATILE_KEYS`; a manifest's file hashes are checked
    through the files themselves), ``model.zip`` members compared as tensors, minus SB3's machine
    and process description (:func:`_sb3_description`).
    """
    if a.read_bytes() == b.read_bytes():
        return None
    if a.suffix == ".json":
        ja, jb = json.loads(a.read_text()), json.loads(b.read_text())
        if a.name == MANIFEST_FILE:  # its files' hashes
            ja.pop("files", None), jb.pop("files", None)
        return None if _strip_volatile(ja) == _strip_volatile(jb) else "its values differ"
    if a.suffix == ".csv":
        import pandas as pd

        fa, fb = pd.read_csv(a), pd.read_csv(b)
        volatile = [c for c in {*fa.columns, *fb.columns} if any(tag in c.lower() for tag in VOLATILE_KEYS)]
        fa, fb = fa.drop(columns=volatile, errors="ignore"), fb.drop(columns=volatile, errors="ignore")
        return None if fa.equals(fb) else "its values differ"
    if a.suffix == ".zip":
        return _same_zip(a, b)
    if a.suffix == ".pt":
        import torch

        ta, tb = (torch.load(p, weights_only=True, map_location="cpu") for p in (a, b))
        return None if _same_tensors(ta, tb) else "its tensors differ"
    return "its bytes differ"


def _files(root: Path, out: str) -> list[str]:
    path = root / out
    if path.is_dir():
        return sorted(
            str(p.relative_to(root))
            for p in path.rglob("*")
            if p.is_file() and not any(part.startswith(".") for part in p.relative_to(path).parts)
        )
    return [out] if path.is_file() else []


def compare(base: Path, head: Path, report: Report) -> Report:
    """Fill ``report``: the first out that differs, in the base's pipeline order (``None`` if none
    does), and every stage with an out that differs."""
    outs, head_outs = lock_outs(base), lock_outs(head)
    # A stage the change adds has no base to match; it is listed, and its outs are not compared.
    report.new_stages = sorted(set(head_outs.values()) - set(outs.values()))
    for out, stage in outs.items():  # dvc.lock lists the stages in the order they ran
        if stage in report.differing_stages:
            continue
        why, name = _differs(base, head, out, head_outs, report)
        if why:
            report.differing_stages.append(stage)
            report.difference = report.difference or Difference(name, stage, why)
    return report


def _differs(base: Path, head: Path, out: str, head_outs: dict, report: Report) -> tuple[str | None, str]:
    """Why ``out`` differs between the sides, and the file that does (``None`` if it does not)."""
    if out not in head_outs:
        return "the changed pipeline no longer makes it", out
    if out.startswith("executed/"):
        report.skipped.append(out)  # the record of a run: timestamps and durations differ
        return None, out
    fa, fb = _files(base, out), _files(head, out)
    if fa != fb:
        return f"{', '.join(sorted(set(fa) ^ set(fb))[:3]) or out} exists on one side only", out
    for name in fa:
        report.compared += 1
        why = same_file(base / name, head / name)
        if why:
            return why, name
    return None, out


def content_key(side: Path, targets: Sequence[str]) -> str:
    """A hash of every file a side's run reads (its code, notebooks, tiny params) and of the targets:
    two sides with one key make the same outs, whatever commit each came from."""
    digest = hashlib.sha256(json.dumps(list(targets)).encode())
    from ssmdp.demo import ARTEFACTS

    skip = {".git", SCRATCH_MARKER, DONE_MARKER, LOG, *NOT_RUN, *ARTEFACTS}
    for path in sorted(p for p in side.rglob("*") if p.is_file()):
        rel = path.relative_to(side)
        if rel.parts[0] in skip or rel.parts[:2] == (".dvc", "tmp") or str(rel) in NOT_RUN_MODULES:
            continue  # a run's outs and scratch, and what no stage runs
        digest.update(str(rel).encode() + b"\0" + hashlib.sha256(path.read_bytes()).digest())
    return digest.hexdigest()[:16]


def cached_run(scratch: Path, targets: Sequence[str], cache: Path) -> Path:
    """``scratch``'s outs: from the cache when a finished side with its content key is there (then
    ``scratch`` is removed), else ``scratch`` run and kept in the cache under that key."""
    side = cache / content_key(scratch, targets)
    if (side / DONE_MARKER).is_file():
        shutil.rmtree(scratch)
        return side
    if side.exists():
        claim(side)
        shutil.rmtree(side)
    scratch.rename(side)
    run_side(side, targets, side / LOG)
    (side / DONE_MARKER).write_text("dvc repro finished\n")
    return side


def check(
    base: str,
    tasks: Sequence[str] = DEFAULT_TASKS,
    targets: Sequence[str] = (),
    repo: Path = REPO,
    cache: Path = DEFAULT_CACHE,
) -> Report:
    """Run both sides and compare them. A side whose code and settings were run before (the base of
    an earlier check, or the work tree of one that was then committed) comes from the cache."""
    repo, cache = Path(repo).resolve(), Path(cache).resolve()
    report = Report(
        base=git(["rev-parse", f"{base}^{{commit}}"], repo),
        head=head_description(repo),
        date=dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        tasks=list(tasks),
        targets=list(targets),
    )
    # The work tree is copied first, as ``report.head`` names it: a commit made while the base side
    # runs is not what this check compared.
    head_scratch = scratch_copy(cache / "head", repo=repo)
    write_tiny_params(head_scratch, tasks)
    base_scratch = export_revision(report.base, cache / "base", repo)
    write_tiny_params(base_scratch, tasks)
    base_dir = cached_run(base_scratch, targets, cache)
    head_dir = cached_run(head_scratch, targets, cache)
    return compare(base_dir, head_dir, report)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--base", help="the revision to compare the work tree with")
    ap.add_argument("--tasks", nargs="+", default=list(DEFAULT_TASKS))
    ap.add_argument("--targets", nargs="*", default=[], help="dvc repro targets (default: every stage)")
    ap.add_argument("--repo", type=Path, default=REPO)
    ap.add_argument("--cache", type=Path, default=DEFAULT_CACHE)
    ap.add_argument("--report", type=Path, help="write what was compared, and the verdict, as JSON")
    ap.add_argument("--record-dir", type=Path, help="write the report as <dir>/<date>-<base>.json")
    ap.add_argument("--warm", action="store_true", help="only run the work tree's side into the cache")
    args = ap.parse_args(argv)
    if args.warm:
        side = scratch_copy(args.cache.resolve() / "head", repo=args.repo)
        write_tiny_params(side, args.tasks)
        print(f"cached: {cached_run(side, args.targets, args.cache.resolve())}")
        return 0
    if not args.base:
        ap.error("--base is required (or --warm)")
    report = check(args.base, args.tasks, args.targets, args.repo, args.cache)
    paths = [args.report] if args.report else []
    if args.record_dir:
        paths.append(args.record_dir / f"{report.date[:10]}-{report.base[:12]}.json")
    for path in paths:
        from ssmdp.io import write_json

        write_json(path, {**asdict(report), "equivalent": report.equivalent})
    if report.equivalent:
        print(f"equivalent ({report.compared} files; base {report.base[:12]}, head {report.head[:12]})")
        return 0
    d = report.difference
    print(f"not equivalent: {d.path} (stage {d.stage}): {d.why}")
    print(f"stages with an out that differs: {', '.join(report.differing_stages)}")
    return 1


if __name__ == "__main__":
    sys.exit(main())
