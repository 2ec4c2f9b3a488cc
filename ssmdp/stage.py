"""Run one DVC stage's notebook so that a failed, killed or badly configured run loses nothing.

    python -m ssmdp.stage <stage>[@<item>] <notebook> <executed> [-p name value ...]
    python -m ssmdp.stage --restore            # after a SIGKILL
    python -m ssmdp.stage --check-params FILE  # what ``make repro`` runs before ``dvc repro``

``dvc.yaml`` calls this for every stage. It

1. validates ``params.yaml`` (:func:`ssmdp.config.load_params`) before anything is touched;
2. takes a lock on the stage (its file holds the run's pid), so that two runs of it never write
   the same artefacts at once;
3. copies the stage's outs, as ``dvc.yaml`` declares them, to a backup under ``.dvc/tmp``
   (:mod:`ssmdp.stage_backup`);
4. executes the notebook with papermill, in its own process group, into a temporary file, with the
   commit it runs at as the parameter ``ran_at_commit`` (:func:`code_commit`); every
   process of the run carries :data:`RUN_ENV` in its environment, so that it can be found even
   after its parent has died;
5. on success renames that file onto ``<executed>`` and drops the backup; on failure, SIGTERM,
   SIGINT, SIGHUP or the death of the ``dvc`` process that started it, stops papermill and its
   kernel within seconds and puts back every out that differs from its copy. A run killed with
   SIGKILL takes papermill with it (``PR_SET_PDEATHSIG``), and the kernel exits once papermill has
   (ipykernel polls its parent); its backup stays behind, and the next run of any stage (or
   ``python -m ssmdp.stage --restore``) first stops whatever of that run still lives, then puts the
   outs back.

The kernel's own log lines (``[IPKernelApp] ...``: TCP without encryption, the KeyboardInterrupt
that jupyter_client's shutdown interrupt causes) are shown only if the notebook fails.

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
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO, BinaryIO, NamedTuple

import yaml

from ssmdp.config import ConfigError, load_params
from ssmdp.layout import DVC_YAML, EXECUTED, PARAMS_FILE
from ssmdp.stage_backup import BACKUP_ROOT, COMPLETE, RestoreError, backup, backup_dir, restore

LOCK_ROOT = Path(".dvc/tmp/ssmdp-locks")
CHECKPOINT_ROOT = Path(".dvc/tmp/ssmdp-checkpoints")
#: The out of the ``check_params`` stage, which every other stage depends on, so that a plain
#: ``dvc repro`` validates ``params.yaml`` before any stage runs.
VALID_MARK = "params.yaml is valid (ssmdp.config)\n"
#: A stage's executed notebook while papermill writes it: ``.<stem>.<pid>.tmp.ipynb``.
TEMPORARY_NOTEBOOK = re.compile(r"^\.(?P<stem>.+)\.(?P<pid>\d+)\.tmp\.ipynb$")
#: What a stage's result is made of, besides the artefacts of the stages before it.
CODE = ("ssmdp", "notebooks", DVC_YAML, PARAMS_FILE)
#: Seconds between SIGTERM and SIGKILL when stopping papermill and its kernel.
GRACE_SECONDS = 5.0
#: In the environment of every process a run starts (inherited by the kernel and its children):
#: the repo and the stage, so that what outlives the run's parent is still found.
RUN_ENV = "SSMDP_STAGE_RUN"
#: How the kernel's own log lines start; held back, and shown only if the notebook fails.
KERNEL_LOG_PREFIX = b"[IPKernelApp] "
PR_SET_PDEATHSIG = 1


class StageError(RuntimeError):
    """The stage could not run; nothing was changed."""


class Stale(NamedTuple):
    """What :func:`restore_stale` did: the stages restored, one line for each it could not restore,
    and one for each it left alone as a live run of it holds its lock."""

    restored: list[str]
    refused: dict[str, str]
    running: dict[str, str]


def stage_outs(stage: str, dvc_yaml: Path = Path(DVC_YAML)) -> list[Path]:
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


def _lock_path(stage: str) -> Path:
    return LOCK_ROOT / f"{stage.replace('/', '_')}.lock"


def _lock(stage: str) -> IO[str] | None:
    """An exclusive lock on ``stage``, or ``None`` if a live run of it holds one (released at exit).

    The file then holds this process's pid, for messages; the lock itself, not the pid, says
    whether the run lives, so a pid left by a killed run misleads nothing.
    """
    LOCK_ROOT.mkdir(parents=True, exist_ok=True)
    handle = _lock_path(stage).open("a+")  # not "w": that would blank a live holder's pid
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        handle.close()
        return None
    handle.truncate(0)
    handle.write(f"{os.getpid()}\n")
    handle.flush()
    return handle


def _holder(stage: str) -> str:
    """The pid recorded by the run that holds ``stage``'s lock, or ``?``."""
    with contextlib.suppress(OSError):
        return _lock_path(stage).read_text().strip() or "?"
    return "?"


def _run_marker(stage: str) -> str:
    """The value of :data:`RUN_ENV` for ``stage`` in this repo (the working directory)."""
    return f"{Path.cwd().resolve()} {stage.replace('/', '_')}"


def _run_processes(marker: str) -> list:
    """The live processes (``psutil.Process``) whose environment carries ``marker``, except this one."""
    import psutil

    found = []
    for p in psutil.process_iter():
        if p.pid == os.getpid():
            continue
        with contextlib.suppress(psutil.Error):  # gone, a zombie, or another user's
            if p.environ().get(RUN_ENV) == marker:
                found.append(p)
    return found


def _stop(processes: list) -> list:
    """SIGTERM ``processes``, SIGKILL what is left after :data:`GRACE_SECONDS`; return the survivors."""
    import psutil

    for p in processes:
        with contextlib.suppress(psutil.NoSuchProcess):
            p.terminate()
    _, alive = psutil.wait_procs(processes, timeout=GRACE_SECONDS)
    for p in alive:
        with contextlib.suppress(psutil.NoSuchProcess):
            p.kill()
    return psutil.wait_procs(alive, timeout=GRACE_SECONDS)[1]


def restore_stale() -> Stale:
    """Restore the backups that killed runs left behind; drop incomplete ones (outs untouched then).

    A backup whose stage is running right now (its lock is held) is left alone
    (:attr:`Stale.running`). Otherwise what is left of the killed run (the kernel, its children) is
    stopped first, so that nothing rewrites an out once it is back; a stage whose processes survive
    that, or whose restore fails, is refused with one line in :attr:`Stale.refused`, its backup kept.
    """
    stale = Stale([], {}, {})
    if not BACKUP_ROOT.is_dir():
        return stale
    for root in sorted(BACKUP_ROOT.iterdir()):
        name = root.name
        lock = _lock(name)
        if lock is None:
            stale.running[name] = (
                f"[stage] {name} is running (pid {_holder(name)}): not restored; "
                "it puts its outs back itself if it fails or is stopped"
            )
            continue
        try:
            leftovers = _run_processes(_run_marker(name))
            if leftovers:
                pids = ", ".join(str(p.pid) for p in leftovers)
                print(
                    f"[stage] stopping what is left of a killed run of {name}: pids {pids}", file=sys.stderr
                )
            survivors = _stop(leftovers)
            if survivors:
                stale.refused[name] = (
                    f"[stage] {name}: pids {', '.join(str(p.pid) for p in survivors)} of a killed run "
                    f"outlived SIGKILL; not restored (backup in {root}); stop them and rerun --restore"
                )
            elif (root / COMPLETE).is_file():
                restore(root)
                stale.restored.append(name)
                print(f"[stage] restored the artefacts of an interrupted run of {name}", flush=True)
            else:
                shutil.rmtree(root, ignore_errors=True)
        except RestoreError as err:
            stale.refused[name] = str(err)
        finally:
            lock.close()
    return stale


def remove_dead_temporaries(root: Path = EXECUTED) -> list[Path]:
    """Delete the temporary executed notebooks under ``root`` whose papermill run has died; return
    them. A live run's temporary file is left alone."""
    removed = []
    for path in sorted(root.rglob(".*.tmp.ipynb")) if root.is_dir() else []:
        match = TEMPORARY_NOTEBOOK.match(path.name)
        if match and not _alive(int(match["pid"])):
            path.unlink(missing_ok=True)
            removed.append(path)
    return removed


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


def _die_with_parent() -> Callable[[], None] | None:
    """A ``preexec_fn`` by which Linux SIGKILLs the child when this process dies, even by a SIGKILL
    that leaves nothing here to act (Linux only; elsewhere ``None``: ``--restore`` stops the rest)."""
    if not sys.platform.startswith("linux"):
        return None
    import ctypes

    prctl = ctypes.CDLL(None, use_errno=True).prctl  # looked up before the fork, not in the child
    parent = os.getpid()

    def preexec() -> None:
        prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        if os.getppid() != parent:  # the parent died before the request took effect
            os._exit(1)

    return preexec


def _relay(stream: BinaryIO, out: BinaryIO, held: list[bytes]) -> None:
    """Copy ``stream`` to ``out`` line by line, holding back the kernel's own log lines in ``held``."""
    for line in iter(stream.readline, b""):
        if line.startswith(KERNEL_LOG_PREFIX):
            held.append(line)
        else:
            out.write(line)
            out.flush()


class _Child:
    """papermill in its own process group, stopped with everything it started.

    Some of the kernel's children leave the group (Ray's agents start sessions of their own), and
    some outlive their parents, so the whole tree and every process carrying the run's marker are
    collected before anything is signalled. Its stderr passes through :func:`_relay`.
    """

    def __init__(self, argv: list[str], env: dict[str, str]):
        self.marker = env[RUN_ENV]
        self.kernel_log: list[bytes] = []
        self.proc = subprocess.Popen(
            argv, start_new_session=True, env=env, stderr=subprocess.PIPE, preexec_fn=_die_with_parent()
        )
        self._relay = threading.Thread(
            target=_relay, args=(self.proc.stderr, sys.stderr.buffer, self.kernel_log), daemon=True
        )
        self._relay.start()

    def wait(self) -> int:
        code = self.proc.wait()
        self._relay.join(timeout=5)  # a process that outlives papermill may hold its stderr open
        return code

    def show_kernel_log(self) -> None:
        sys.stderr.buffer.write(b"".join(self.kernel_log))
        sys.stderr.flush()

    def stop(self) -> None:
        import psutil

        try:
            tree = [psutil.Process(self.proc.pid), *psutil.Process(self.proc.pid).children(recursive=True)]
        except psutil.NoSuchProcess:
            tree = []
        tree += [p for p in _run_processes(self.marker) if p not in tree]
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, signal.SIGTERM)
        _stop(tree)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, signal.SIGKILL)
        self.wait()


def _ignore_signals() -> None:
    """Let nothing interrupt putting the artefacts back."""
    for s in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
        signal.signal(s, signal.SIG_IGN)


class _Interrupted(Exception):
    def __init__(self, why: str):
        super().__init__(why)
        self.why = why


def code_commit() -> str:
    """The commit the stage runs at, ``+changes`` if its code or params (:data:`CODE`) differ from
    it; ``unknown`` outside a git checkout. Papermill writes it into the executed notebook."""
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True)
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--", *CODE],
            capture_output=True,
            text=True,
            check=True,
        )
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head.stdout.strip() + ("+changes" if dirty.stdout.strip() else "")


def run(stage: str, notebook: Path, executed: Path, parameters: list[tuple[str, str]]) -> int:
    """Run ``notebook`` into ``executed`` as described in the module docstring; return the exit code."""
    try:
        load_params(PARAMS_FILE)
    except ConfigError as err:
        print(f"[stage] {stage}: {err}\nnothing was run; every artefact is as it was", file=sys.stderr)
        return 2
    if not notebook.is_file():
        print(f"[stage] {stage}: notebook not found: {notebook}", file=sys.stderr)
        return 2
    stale = restore_stale()
    for line in stale.refused.values():  # a live run of another stage is no concern of this one
        print(line, file=sys.stderr)
    if stage.replace("/", "_") in stale.refused:
        return 2  # its backup may hold the only good copy of its outs: no new backup over it
    lock = _lock(stage)
    if lock is None:
        print(f"[stage] {stage} is already running in this repo (pid {_holder(stage)})", file=sys.stderr)
        return 2
    outs = stage_outs(stage)
    try:
        root = backup(stage, outs)
    except OSError as err:
        shutil.rmtree(backup_dir(stage), ignore_errors=True)
        print(f"[stage] {stage}: could not back up its outs ({err}); nothing was run", file=sys.stderr)
        return 2
    executed.parent.mkdir(parents=True, exist_ok=True)
    tmp = executed.with_name(f".{executed.stem}.{os.getpid()}.tmp.ipynb")
    argv = [sys.executable, "-m", "papermill", str(notebook), str(tmp), "-k", "python3"]
    argv += ["--log-output", "--no-progress-bar", "-p", "ran_at_commit", code_commit()]
    for name, value in parameters:
        argv += ["-p", name, value]

    interrupted: list[str] = []

    def on_signal(signum, _frame):
        raise _Interrupted(signal.Signals(signum).name)

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)}
    watched = _dvc_ancestors()
    from ssmdp.checkpoint import ENV_VAR as CHECKPOINT_ENV  # here: it imports torch and MuJoCo

    checkpoints = CHECKPOINT_ROOT / stage.replace("/", "_")
    env = {**os.environ, CHECKPOINT_ENV: str(checkpoints.resolve()), RUN_ENV: _run_marker(stage)}
    child = _Child(argv, env)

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
        code = child.wait()
        missing = [str(o) for o in outs if o != executed and not o.exists()]
        if code == 0 and missing:
            print(f"[stage] {stage}: the notebook did not write {', '.join(missing)}", file=sys.stderr)
            code = 1
    except _Interrupted as sig:
        _ignore_signals()
        child.stop()
        why = interrupted[0] if interrupted else sig.why
        tmp.unlink(missing_ok=True)
        try:
            restore(root)
        except RestoreError as err:
            print(f"[stage] {stage} interrupted ({why})\n{err}", file=sys.stderr, flush=True)
            return 130
        print(f"[stage] {stage} interrupted ({why}): artefacts restored", file=sys.stderr, flush=True)
        return 130
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    if code != 0:
        _ignore_signals()
        child.show_kernel_log()
        failed, see = executed.with_name(f"{executed.stem}.failed.ipynb"), ""
        if tmp.is_file():
            os.replace(tmp, failed)
            see = f"; see {failed}"
        try:
            restore(root)
        except RestoreError as err:
            print(f"[stage] {stage} failed{see}\n{err}", file=sys.stderr)
            return code
        print(f"[stage] {stage} failed: artefacts restored{see}", file=sys.stderr)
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
    ap.add_argument("--check-params", type=Path, metavar="FILE", help="only validate a params file")
    ap.add_argument("--mark", type=Path, metavar="OUT", help="with --check-params: write OUT if it is valid")
    args = ap.parse_args(argv)
    if args.check_params:
        try:
            load_params(args.check_params)
        except ConfigError as err:
            print(err, file=sys.stderr)
            return 2
        if args.mark:
            from ssmdp.io import atomic_save

            # Always the same bytes: the stages after it see an unchanged dep and do not rerun.
            atomic_save(args.mark, lambda p: p.write_text(VALID_MARK))
        return 0
    if args.restore:
        stale = restore_stale()
        for line in [*stale.running.values(), *stale.refused.values()]:
            print(line, file=sys.stderr)
        print("restored:", ", ".join(stale.restored) or "nothing")
        removed = remove_dead_temporaries()
        if removed:
            print("removed the temporary notebooks of killed runs:", ", ".join(map(str, removed)))
        return 1 if stale.running or stale.refused else 0
    if not (args.stage and args.notebook and args.executed):
        ap.error("stage, notebook and executed are required")
    return run(args.stage, args.notebook, args.executed, [tuple(p) for p in args.p])


if __name__ == "__main__":
    sys.exit(main())
