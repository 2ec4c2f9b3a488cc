"""Run one DVC stage's notebook so that a failed, killed or badly configured run loses nothing.

    python -m ssmdp.stage <stage>[@<item>] <notebook> <executed> [-p name value ...]

``dvc.yaml`` calls this for every stage. It

1. validates ``params.yaml`` (:func:`ssmdp.config.load_params`) before anything is touched;
2. takes a lock on the stage, so that two runs of it never write the same artefacts at once;
3. copies the stage's outs, as ``dvc.yaml`` declares them, to a backup under ``.dvc/tmp``;
4. executes the notebook with papermill, in its own process group, into a temporary file;
5. on success renames that file onto ``<executed>`` and drops the backup; on failure, SIGTERM,
   SIGINT, SIGHUP or the death of the ``dvc`` process that started it, stops papermill and its
   kernel within seconds and puts every out back exactly as it was. A run killed with SIGKILL
   leaves its backup behind; the next run of any stage (or ``python -m ssmdp.stage --restore``)
   puts it back first.

Long trainings inside the notebook checkpoint to ``.dvc/tmp/ssmdp-checkpoints/<stage>``
(:mod:`ssmdp.checkpoint`), so a rerun after an interruption resumes them rather than starting
over; the folder is deleted once the stage has succeeded.

The outs are ``persist: true`` in ``dvc.yaml``, so DVC itself never deletes them before the run.
A failed notebook is kept as ``<executed stem>.failed.ipynb`` (git-ignored) for its traceback.
This module decides nothing a stage computes, so it is no stage's dep.
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import yaml

from ssmdp.config import ConfigError, load_params

BACKUP_ROOT = Path(".dvc/tmp/ssmdp-backup")
LOCK_ROOT = Path(".dvc/tmp/ssmdp-locks")
CHECKPOINT_ROOT = Path(".dvc/tmp/ssmdp-checkpoints")
#: Seconds between SIGTERM and SIGKILL when stopping papermill and its kernel.
GRACE_SECONDS = 5.0
COMPLETE = "COMPLETE"


class StageError(RuntimeError):
    """The stage could not run; nothing was changed."""


def stage_outs(stage: str, dvc_yaml: Path = Path("dvc.yaml")) -> list[Path]:
    """The outs, metrics and plots that ``dvc.yaml`` declares for ``stage`` (``name`` or ``name@item``)."""
    name, _, item = stage.partition("@")
    stages = yaml.safe_load(dvc_yaml.read_text())["stages"]
    if name not in stages:
        raise StageError(f"dvc.yaml has no stage {name!r}")
    spec = stages[name].get("do", stages[name])
    paths = []
    for kind in ("outs", "metrics", "plots"):
        for entry in spec.get(kind, []):
            path = next(iter(entry)) if isinstance(entry, dict) else entry
            paths.append(Path(str(path).replace("${item}", item)))
    return paths


def _backup_dir(stage: str) -> Path:
    return BACKUP_ROOT / stage.replace("/", "_")


def _lock(stage: str):
    """An exclusive lock on ``stage``, or ``None`` if a live run of it holds one (released at exit)."""
    LOCK_ROOT.mkdir(parents=True, exist_ok=True)
    handle = (LOCK_ROOT / f"{stage.replace('/', '_')}.lock").open("w")
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        handle.close()
        return None
    return handle


def backup(stage: str, outs: list[Path]) -> Path:
    """Copy the existing ``outs`` aside; a ``COMPLETE`` marker says the copy is whole."""
    root = _backup_dir(stage)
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


def restore(root: Path) -> list[str]:
    """Put the outs recorded in ``root`` back as they were (removing those that did not exist)."""
    record = yaml.safe_load((root / "outs.yaml").read_text())
    present = set(record["present"])
    for out in map(Path, record["outs"]):
        saved = root / "files" / out
        if out.is_dir():
            shutil.rmtree(out)
        if str(out) in present and saved.is_dir():
            shutil.copytree(saved, out)
        elif str(out) in present:
            out.parent.mkdir(parents=True, exist_ok=True)
            tmp = out.with_name(f".{out.name}.restore.tmp{out.suffix}")
            shutil.copy2(saved, tmp)
            os.replace(tmp, out)
        else:
            out.unlink(missing_ok=True)
    shutil.rmtree(root)
    return sorted(present)


def restore_stale() -> list[str]:
    """Restore the backups that killed runs left behind; drop incomplete ones (outs untouched then).
    A backup whose stage is running right now (its lock is held) is left alone."""
    restored = []
    if BACKUP_ROOT.is_dir():
        for root in sorted(BACKUP_ROOT.iterdir()):
            lock = _lock(root.name)
            if lock is None:
                continue
            lock.close()
            if (root / COMPLETE).is_file():
                restore(root)
                restored.append(root.name)
                print(f"[stage] restored the artefacts of an interrupted run of {root.name}", flush=True)
            else:
                shutil.rmtree(root, ignore_errors=True)
    return restored


def _dvc_ancestors() -> list[int]:
    """This process's ancestors up to the ``dvc`` process that started it; none if DVC did not.

    DVC does not pass SIGTERM on to its command, so the stage watches them and stops when one
    ends. Started by hand, the stage gets its signals directly and watches nothing.
    """
    chain, pid = [], os.getppid()
    while pid > 1:
        chain.append(pid)
        try:
            cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ")
            stat = Path(f"/proc/{pid}/stat").read_text()
        except OSError:
            break
        if b"dvc" in cmdline:
            return chain
        pid = int(stat.rsplit(")", 1)[1].split()[1])
    return []


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class _Child:
    """papermill in its own process group, stopped with everything it started.

    Some of the kernel's children leave the group (Ray's agents start sessions of their own), so
    the whole tree is collected before anything is signalled.
    """

    def __init__(self, argv: list[str], env: dict[str, str]):
        self.proc = subprocess.Popen(argv, start_new_session=True, env=env)

    def stop(self) -> None:
        import psutil

        try:
            tree = [psutil.Process(self.proc.pid), *psutil.Process(self.proc.pid).children(recursive=True)]
        except psutil.NoSuchProcess:
            tree = []
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, signal.SIGTERM)
        for p in tree:
            with contextlib.suppress(psutil.NoSuchProcess):
                p.terminate()
        _, alive = psutil.wait_procs(tree, timeout=GRACE_SECONDS)
        for p in alive:
            with contextlib.suppress(psutil.NoSuchProcess):
                p.kill()
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait()


def _ignore_signals() -> None:
    """Let nothing interrupt putting the artefacts back."""
    for s in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
        signal.signal(s, signal.SIG_IGN)


class _Interrupted(Exception):
    def __init__(self, why: str):
        super().__init__(why)
        self.why = why


def run(stage: str, notebook: Path, executed: Path, parameters: list[tuple[str, str]]) -> int:
    """Run ``notebook`` into ``executed`` as described in the module docstring; return the exit code."""
    try:
        load_params("params.yaml")
    except ConfigError as err:
        print(f"[stage] {stage}: {err}\nnothing was run; every artefact is as it was", file=sys.stderr)
        return 2
    if not notebook.is_file():
        print(f"[stage] {stage}: notebook not found: {notebook}", file=sys.stderr)
        return 2
    restore_stale()
    lock = _lock(stage)
    if lock is None:
        print(f"[stage] {stage} is already running in this repo (lock in {LOCK_ROOT})", file=sys.stderr)
        return 2
    outs = stage_outs(stage)
    root = backup(stage, outs)
    executed.parent.mkdir(parents=True, exist_ok=True)
    tmp = executed.with_name(f".{executed.stem}.{os.getpid()}.tmp.ipynb")
    argv = [sys.executable, "-m", "papermill", str(notebook), str(tmp), "-k", "python3"]
    argv += ["--log-output", "--no-progress-bar"]
    for name, value in parameters:
        argv += ["-p", name, value]

    interrupted: list[str] = []

    def on_signal(signum, _frame):
        raise _Interrupted(signal.Signals(signum).name)

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)}
    watched = _dvc_ancestors()
    from ssmdp.checkpoint import ENV_VAR as CHECKPOINT_ENV  # here: it imports torch and MuJoCo

    checkpoints = CHECKPOINT_ROOT / stage.replace("/", "_")
    child = _Child(argv, {**os.environ, CHECKPOINT_ENV: str(checkpoints.resolve())})

    def watch() -> None:
        while child.proc.poll() is None:
            dead = [p for p in watched if not _alive(p)]
            if dead:
                interrupted.append(f"the process {dead[0]} that started this stage ended")
                os.kill(os.getpid(), signal.SIGTERM)
                return
            time.sleep(0.5)

    threading.Thread(target=watch, daemon=True).start()
    try:
        code = child.proc.wait()
        missing = [str(o) for o in outs if o != executed and not o.exists()]
        if code == 0 and missing:
            print(f"[stage] {stage}: the notebook did not write {', '.join(missing)}", file=sys.stderr)
            code = 1
    except _Interrupted as sig:
        _ignore_signals()
        child.stop()
        why = interrupted[0] if interrupted else sig.why
        print(f"[stage] {stage} interrupted ({why}): artefacts restored", file=sys.stderr, flush=True)
        restore(root)
        tmp.unlink(missing_ok=True)
        return 130
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    if code != 0:
        _ignore_signals()
        restore(root)
        if tmp.is_file():
            failed = executed.with_name(f"{executed.stem}.failed.ipynb")
            os.replace(tmp, failed)
            print(f"[stage] {stage} failed: artefacts restored; see {failed}", file=sys.stderr)
        else:
            print(f"[stage] {stage} failed: artefacts restored", file=sys.stderr)
        return code
    os.replace(tmp, executed)
    executed.with_name(f"{executed.stem}.failed.ipynb").unlink(missing_ok=True)
    shutil.rmtree(root)
    shutil.rmtree(checkpoints, ignore_errors=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("stage", nargs="?", help="the dvc.yaml stage, e.g. victim@Hopper-v5")
    ap.add_argument("notebook", nargs="?", type=Path)
    ap.add_argument("executed", nargs="?", type=Path)
    ap.add_argument("-p", nargs=2, action="append", default=[], metavar=("NAME", "VALUE"))
    ap.add_argument("--restore", action="store_true", help="only restore what killed runs left behind")
    args = ap.parse_args(argv)
    if args.restore:
        print("restored:", ", ".join(restore_stale()) or "nothing")
        return 0
    if not (args.stage and args.notebook and args.executed):
        ap.error("stage, notebook and executed are required")
    return run(args.stage, args.notebook, args.executed, [tuple(p) for p in args.p])


if __name__ == "__main__":
    sys.exit(main())
