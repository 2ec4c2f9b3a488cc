"""The whole pipeline on tiny settings, in a scratch copy of the repo — every stage runs, in minutes.

    python -m ssmdp.demo [--dest /tmp/ssmdp-demo] [--task Hopper-v5]

Copies the repo's tracked code (not its artefacts) to ``dest``, writes tiny params for one task
and runs ``dvc repro`` there. The numbers it makes mean nothing; that every notebook executes does.
The end-to-end test uses the same two functions. A copy is held by the process that made it until
that process ends, so a second demo refuses it rather than deleting it from under the first.
"""

from __future__ import annotations

import argparse
import fcntl
import os
import shutil
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import IO, Any

import yaml

from ssmdp.layout import DATA, DVC_LOCK, EXECUTED, PARAMS_FILE, RESULTS

REPO = Path(__file__).resolve().parent.parent
#: Not copied: the paper-scale artefacts (the demo makes its own) and local state.
ARTEFACTS = (str(DATA), str(EXECUTED), str(RESULTS), DVC_LOCK)
#: Marks a directory as a scratch copy made here, so that only such a directory is ever replaced.
SCRATCH_MARKER = ".ssmdp-scratch"
#: Lines of the pipeline's log the demo shows as it runs: stage starts and the stages' progress.
PROGRESS_PREFIXES = ("Running stage", "Stage ", "[", "ERROR")
#: The destinations this process holds, each with its locked file (held until the process ends).
_HELD: dict[Path, IO[str]] = {}


class DestinationInUse(RuntimeError):
    """Another live process (a demo, the end-to-end test, the paper-victims run) holds the copy."""


def tiny_params(raw: dict[str, Any], tasks: str | Sequence[str] = "Hopper-v5") -> dict[str, Any]:
    """``raw`` (params.yaml as loaded) cut down to ``tasks`` (one or several) and a budget of seconds
    per stage and task."""
    raw = yaml.safe_load(yaml.safe_dump(raw))  # a deep copy
    tasks = [tasks] if isinstance(tasks, str) else list(tasks)
    tiny_ppo = {"n_envs": 2, "n_steps": 64, "batch_size": 64, "n_epochs": 1}

    def only(mapping: dict[str, Any]) -> dict[str, Any]:
        return {t: mapping[t] for t in tasks}

    raw["tasks"] = list(tasks)
    raw["frame_attack_tasks"] = list(tasks)
    raw["epsilon"] = only(raw["epsilon"])
    raw["source"] = only(raw["source"])
    raw["rollout_envs"] = 2
    for stage in ("victim", "adversary", "gate"):
        if stage in raw:
            raw[stage]["ppo"].update(tiny_ppo)
            raw[stage].update(eval_every=128, selection_episodes=2, timesteps={t: 256 for t in tasks})
    for stage in ("victim", "adversary"):
        raw[stage]["final_episodes"] = 2
    raw["adversary"]["scan"] = {t: raw["adversary"]["scan"][t][:2] for t in tasks}
    raw["adversary"]["warm_start"] = only(raw["adversary"]["warm_start"])
    raw["adversary"]["distill"].update(pgd_steps=2, rounds=2, episodes=2, iterations=20, batch_size=32)
    if "sarsa" in raw:
        raw["sarsa"].update(
            hidden=[16, 16],
            batch_size=64,
            iterations=50,
            target_update=10,
            train_episodes=2,
            stochastic_episodes=1,
            attack_rates=[0.5],
            attacked_episodes=1,
            heldout_episodes=2,
            diagnostic={"states": 4, "episodes": 1, "horizon": 5, "gamma": 0.99},
        )
    if "tentative" in raw:
        raw["tentative"].update(quantiles=[0.25, 0.5, 0.75], episodes=2)
    if "gate" in raw:
        raw["gate"]["frontier"] = {
            "tasks": list(tasks),
            "attack_costs": {t: [0.5] for t in tasks},
            "train_seeds": [1],
            "timesteps": {t: 256 for t in tasks},
            "selection_episodes": 2,
            "start": raw["gate"]["frontier"]["start"],
        }
    if "rates" in raw:
        raw["rates"].update(
            tasks=list(tasks),
            targets=[0.1, 0.5],
            search={"episodes": 2, "iterations": 2},
            # What the tiny run does not shrink (the clone's label smoothing) stays as params.yaml sets it.
            clone={
                "episodes": 1,
                "iterations": 20,
                "learning_rate": 1e-3,
                "batch_size": 64,
                **{k: v for k, v in raw["rates"]["clone"].items() if k == "label_smoothing"},
            },
            burst_episodes=1,
        )
        gate = raw["rates"]["gate"]
        gate.update(
            train_seeds=[1, 2], timesteps={t: 256 for t in tasks}, eval_every=128, selection_episodes=2
        )
        if "long_runs" in gate:  # the first target's runs are the long ones, on the first task only
            first = raw["rates"]["targets"][0]
            gate["long_runs"] = {"up_to_rate": first, "timesteps": {tasks[0]: 384}, "eval_every": 64}
    if "burst_diagnostic" in raw:
        raw["burst_diagnostic"].update(
            tasks=list(tasks), episodes=2, states=3, bursts=[1, 2], horizons=[3, 5]
        )
    if "sarsa_fits" in raw:
        raw["sarsa_fits"].update(tasks=list(tasks), fits=[1])
    if "evaluate" in raw:
        raw["evaluate"].update(episodes=3, random_rates=[0.5], bootstrap_reps=50)
    return raw


def claim(dest: str | Path) -> Path:
    """Hold ``dest`` for the rest of this process, or raise :class:`DestinationInUse` if a live one does.

    The lock is a file beside ``dest``, not in it, since the copy is deleted and remade under it;
    ``flock`` is released by the kernel when its holder dies, so a killed demo blocks nothing. The
    file holds the holder's pid, for the message.
    """
    dest = Path(dest).resolve()
    if dest in _HELD:
        return dest
    lock = dest.with_name(f"{dest.name}.lock")
    lock.parent.mkdir(parents=True, exist_ok=True)
    handle = lock.open("a+")  # not "w": that would blank a live holder's pid
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        handle.seek(0)
        holder = handle.read().strip() or "?"
        handle.close()
        raise DestinationInUse(
            f"{dest} is in use by another run (pid {holder}, lock {lock}): choose another --dest or wait"
        ) from None
    handle.truncate(0)
    handle.write(f"{os.getpid()}\n")
    handle.flush()
    _HELD[dest] = handle
    return dest


def scratch_copy(dest: str | Path, repo: str | Path = REPO, keep_artefacts: bool = False) -> Path:
    """Copy the repo's git-tracked files, minus its artefacts, to a fresh git repo at ``dest``.

    With ``keep_artefacts``, an earlier copy's artefacts (and ``dvc.lock``) stay and only the code
    and params are refreshed, so ``dvc repro`` there reruns just what changed since. ``dest`` is
    first claimed (:func:`claim`): one that another live process holds is refused, untouched.
    """
    claim(dest)
    repo, dest = Path(repo), Path(dest)
    if dest.exists() and any(dest.iterdir()) and not (dest / SCRATCH_MARKER).is_file():
        raise FileExistsError(
            f"{dest} exists and is not a scratch copy made by ssmdp ({SCRATCH_MARKER} missing): "
            "refusing to overwrite it; choose another --dest or remove it yourself"
        )
    if dest.exists() and not keep_artefacts:
        shutil.rmtree(dest)
    dest.mkdir(parents=True, exist_ok=True)
    (dest / SCRATCH_MARKER).write_text("a scratch copy of ssmdp; ssmdp.demo may replace this directory\n")
    # Tracked files as they are in the work tree, and new files not yet added (but not ignored ones).
    files = subprocess.run(
        ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        cwd=repo, check=True, capture_output=True, text=True,
    ).stdout.split("\0")  # fmt: skip
    for name in filter(None, files):
        if name.split("/")[0] in ARTEFACTS or not (repo / name).is_file():
            continue
        (dest / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(repo / name, dest / name)
    subprocess.run(["git", "init", "-q"], cwd=dest, check=True)
    return dest


def dvc(args: list[str], cwd: Path, capture: bool = True) -> subprocess.CompletedProcess:
    """Run DVC of this interpreter's environment (papermill and the kernel on its PATH) in ``cwd``;
    its output is captured, or else goes to this process's own."""
    bindir = str(Path(sys.executable).parent)
    env = {**os.environ, "PATH": bindir + os.pathsep + os.environ.get("PATH", "")}
    return subprocess.run(
        [sys.executable, "-m", "dvc", *args], cwd=cwd, env=env, capture_output=capture, text=True
    )


def dvc_with_progress(args: list[str], cwd: Path, log: Path) -> int:
    """Run DVC in ``cwd``, its whole output to ``log`` and its progress lines to stdout as they come."""
    bindir = str(Path(sys.executable).parent)
    env = {**os.environ, "PATH": bindir + os.pathsep + os.environ.get("PATH", "")}
    with log.open("w") as out:
        proc = subprocess.Popen(
            [sys.executable, "-m", "dvc", *args], cwd=cwd, env=env, text=True,
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        )  # fmt: skip
        for line in proc.stdout:
            out.write(line)
            if line.startswith(PROGRESS_PREFIXES):
                print(line.rstrip(), flush=True)
        return proc.wait()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dest", default="/tmp/ssmdp-demo")
    ap.add_argument("--task", default="Hopper-v5")
    args = ap.parse_args()
    try:
        dest = scratch_copy(args.dest)
    except (DestinationInUse, FileExistsError) as err:
        sys.exit(f"[demo] {err}")
    params = tiny_params(yaml.safe_load((dest / PARAMS_FILE).read_text()), args.task)
    (dest / PARAMS_FILE).write_text(yaml.safe_dump(params, sort_keys=False))
    print(f"running the pipeline on tiny settings in {dest} (full log: {dest}/demo.log) ...", flush=True)
    code = dvc_with_progress(["repro"], dest, dest / "demo.log")
    if code:
        print(f"the pipeline failed; see {dest}/demo.log", file=sys.stderr)
        sys.exit(code)
    print(f"done: see {dest}/executed/ for the executed notebooks and {dest}/results/ for Table 1 and Fig. 2")


if __name__ == "__main__":
    main()
