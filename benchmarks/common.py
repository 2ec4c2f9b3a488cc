"""What every section shares: the paper's params, the machine and commit a run names, interleaved
repeats and their medians, the log, and one timed evaluation of the committed artefacts."""

from __future__ import annotations

import os
import platform
import statistics
import subprocess
import time
from datetime import UTC, datetime
from functools import cache
from pathlib import Path

from settings import DATA, REPO

from ssmdp import layout

# ssmdp's other modules, torch, SB3 and Ray are imported where they are used: a stage child (peak
# RSS) must load only what its stage loads.


@cache
def paper_params():
    from ssmdp.config import load_params

    return load_params(REPO / layout.PARAMS_FILE)


def with_updates(params, updates: dict):
    """``params`` with dotted keys (``"gate.ppo.n_steps"``) replaced, validated again."""
    from ssmdp.config import parse_params

    raw = params.model_dump()
    for key, value in updates.items():
        *path, last = key.split(".")
        node = raw
        for part in path:
            node = node[part]
        node[last] = value
    return parse_params(raw)


def git(*args: str) -> str:
    return subprocess.run(["git", *args], cwd=REPO, capture_output=True, text=True, check=True).stdout.strip()


def machine() -> dict:
    cpu = next(
        (
            line.split(":", 1)[1].strip()
            for line in Path("/proc/cpuinfo").read_text().splitlines()
            if line.startswith("model name")
        ),
        platform.processor() or "unknown",
    )
    dirty = bool(git("status", "--porcelain", "--untracked-files=no"))
    return {
        "cores": os.cpu_count(),
        "cpu": cpu,
        "commit": git("rev-parse", "--short", "HEAD") + ("-dirty" if dirty else ""),
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "python": platform.python_version(),
        "torch_threads": paper_params().torch_threads,
        "load_average_start": [round(x, 2) for x in os.getloadavg()],
    }


def interleaved(cases: list[str], repeats: int):
    """(repeat, case) in the order A B C, C B A, A B C, ...: drift hits every case alike."""
    for rep in range(repeats):
        for case in cases if rep % 2 == 0 else cases[::-1]:
            yield rep, case


def median(values) -> float:
    return float(statistics.median(values))


def log(msg: str) -> None:
    print(f"[bench {time.strftime('%H:%M:%S')}] {msg}", flush=True)


@cache
def attack(task: str):
    """The committed victim, Optimal Attack and learned gate of ``task``."""
    from ssmdp.attacks import OptimalAttack
    from ssmdp.gates import LearnedGate
    from ssmdp.victim import Victim

    p = paper_params()
    dirs = layout.TaskDirs.of(task, DATA)
    victim = Victim.load(dirs.victim, task)
    adversary = OptimalAttack.load(dirs.adversary, p.epsilon[task], victim)
    gate = LearnedGate.load(dirs.gate, victim, p.gate.show_delta, adversary)
    return victim, adversary, gate


def eval_seeds(n: int) -> list[int]:
    from ssmdp.seeds import episode_seeds

    return episode_seeds(paper_params().seeds.evaluation, n)


def timed_rollout(task: str, seeds: list[int], attacked: bool) -> tuple[float, object]:
    """Wall seconds and result of one evaluation, one slot per episode (n_envs = len(seeds))."""
    from ssmdp.rollout import rollout

    victim, adversary, gate = attack(task)
    kw = {"adversary": adversary, "gate": gate} if attacked else {}
    t0 = time.perf_counter()
    res = rollout(victim, task, seeds, n_envs=len(seeds), **kw)
    return time.perf_counter() - t0, res
