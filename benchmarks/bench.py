"""What the pipeline costs here, as ratios measured side by side, and how that cost grows.

    make bench                                 # = python benchmarks/bench.py
    python benchmarks/bench.py --quick         # tiny sizes, writes to /tmp/ssmdp-bench/: checks it runs

One run measures everything and writes ``benchmarks/results.json`` and ``benchmarks/results.md`` (the
table the README quotes). Each ratio is measured in this run: its cases alternate within every repeat
(A B, B A, ...) and the medians are compared. Nothing is asserted: the targets are printed
next to what was measured. Both files name the machine (cores, CPU model, load average at start and
end), the commit (``-dirty`` if tracked files differ from it) and the date; run it on an idle machine.

Sections, top to bottom, one function each:

1. ``raw``: the vector env of every rollout (``make_rollout_envs``) stepped with random actions, and
   ``mujoco.mj_step`` alone: the floor of any attacked loop.
2. ``eval_vs_raw``: ``ssmdp.rollout.rollout`` (victim, Optimal Attack, learned gate; and clean) with
   one slot per episode, in env steps (sum of episode lengths) per second over the raw rate.
3. ``eval_2core_vs_1core``: the same episodes split across 2 processes against 1 process.
4. ``train_vs_sb3_default``: the pipeline's victim PPO against SB3's default PPO, env steps per second.
5. ``grid_parallel_speedup``: a small gate grid through ``ssmdp.frontier.run_grid`` on Ray against
   ``train_and_evaluate`` in a loop; per-run cost and the paper-scale grid projected from it.
6. growth: evaluation wall time against parallel episodes, a no-op ``dvc repro`` on a fresh clone,
   the stage wall times the stages recorded, peak RSS of each stage kind, and the projected
   ``dvc repro --force``.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import dataclasses
import json
import math
import multiprocessing
import os
import platform
import shutil
import signal
import statistics
import subprocess
import sys
import time
from datetime import UTC, datetime
from functools import cache
from pathlib import Path

import numpy as np

from ssmdp import layout  # paths only: no torch

# ssmdp's other modules, torch, SB3 and Ray are imported where they are used: a stage child (peak
# RSS) must load only what its stage loads.

REPO = Path(__file__).resolve().parent.parent
DATA = REPO / layout.DATA
SCRATCH = Path("/tmp/ssmdp-bench")  # clones, grid outputs, stage outputs, --quick results
#: Stage kinds whose peak RSS is measured (a frontier run: what one Ray worker of the frontier runs).
RSS_KINDS = ("victim", "adversary", "sarsa", "tentative", "gate", "frontier_run", "evaluate", "report")
HWM_MARK = "VmHWM_kB"  # the last line a stage child prints: its peak RSS


@dataclasses.dataclass(frozen=True)
class Sizes:
    tasks: tuple[str, ...]  # tasks of the per-task figures (1-3)
    repeats: int  # interleaved repeats of every ratio; medians are reported
    episodes: int  # episodes of one evaluation, all in parallel (n_envs = episodes)
    raw_steps: int  # batched steps of the raw vector env per repeat
    mj_steps: int  # mujoco.mj_step calls per repeat
    train_steps: int  # env steps of each PPO of train_vs_sb3_default
    grid_costs: tuple[float, ...]  # λ of the small gate grid
    grid_seeds: tuple[int, ...]  # PPO seeds of the small gate grid
    grid_steps: int  # gate-training env steps of each grid run
    grid_episodes: int  # selection and evaluation episodes of each grid run
    grid_repeats: int  # interleaved repeats of the grid (sequential / Ray)
    scaling_episodes: tuple[int, ...]  # parallel episodes of the growth figure
    stage_steps: int  # PPO env steps of the short stage versions (peak RSS)
    rss_kinds: tuple[str, ...]  # stage kinds whose peak RSS is measured
    quick: bool


FULL = Sizes(
    tasks=("Hopper-v5", "HalfCheetah-v5", "Walker2d-v5", "Ant-v5"),
    repeats=3,
    episodes=50,
    raw_steps=300,
    mj_steps=20_000,
    train_steps=49_152,  # 12 rollouts of the pipeline's PPO (16 x 256), 24 of the default (1 x 2048)
    grid_costs=(0.1, 1.0),
    grid_seeds=(1, 2),
    grid_steps=32_768,  # 8 rollouts of the gate's PPO
    grid_episodes=50,  # as gate.selection_episodes and evaluate.episodes in params.yaml
    grid_repeats=2,
    scaling_episodes=(10, 50, 200),
    stage_steps=8_192,  # 2 rollouts of 16 x 256
    rss_kinds=RSS_KINDS,
    quick=False,
)
QUICK = Sizes(
    tasks=("Hopper-v5",),
    repeats=1,
    episodes=4,
    raw_steps=20,
    mj_steps=1_000,
    train_steps=2_048,
    grid_costs=(0.1,),
    grid_seeds=(1, 2),
    grid_steps=2_048,
    grid_episodes=4,
    grid_repeats=1,
    scaling_episodes=(2, 4, 8),
    stage_steps=256,
    rss_kinds=("gate",),  # one child: the others run the same code (each checked once with --quick sizes)
    quick=True,
)
#: Tasks of the one-task figures (training, grid, growth, peak RSS).
ONE_TASK = "Hopper-v5"
#: Ray workers the paper-scale frontier grid is projected onto (besides this machine's cores).
RAY_WORKERS = (8, 32)
#: The gate PPO of the --quick grid: rollouts of 16 x 64 instead of 16 x 256.
QUICK_GATE_PPO = {"n_steps": 64, "batch_size": 256}
#: A worker's half of an evaluation fails the benchmark (instead of hanging it) after this many seconds.
POOL_TIMEOUT_S = 900
#: A no-op dvc repro is killed (and reported so) after this many seconds.
DVC_TIMEOUT_S = 600
#: The targets each figure is read against: key → (comparison, value).
TARGETS = {
    "eval_vs_raw": (">=", 0.9),
    "eval_2core_vs_1core": (">=", 1.6),
    "train_vs_sb3_default": (">=", 4.0),
    "grid_parallel_speedup": (">=", 1.8),
    "dvc_noop_seconds": ("<", 10.0),
    "peak_rss_mb": ("<", 2048.0),
    "table1_chain_hours_2_cores": ("<=", 2.0),
}
#: Stage kind → its notebook (executed/<task>/<notebook>.ipynb records its wall time).
NOTEBOOKS = {
    "victim": "01_victim",
    "adversary": "02_adversary",
    "sarsa": "03_robust_sarsa",
    "tentative": "04_tentative",
    "gate": "05_gate",
    "evaluate": "06_evaluate",
    "frontier": "07_frontier",
}
TABLE1_CHAIN = ("victim", "adversary", "sarsa", "tentative", "gate", "evaluate")


# ----------------------------------------------------------------------------------------------- helpers


@cache
def paper_params():
    from ssmdp.config import load_params

    return load_params(REPO / "params.yaml")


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
    victim = Victim.load(DATA / task / "victim", task)
    adversary = OptimalAttack.load(DATA / task / "adversary", p.epsilon[task], victim)
    gate = LearnedGate.load(DATA / task / "gate", victim, p.gate.show_delta, adversary)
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


# ------------------------------------------------------------------------------------ 1. raw stepping


def raw_vector_env_rate(task: str, n: int, steps: int) -> float:
    """Env steps/s of ``make_rollout_envs(task, n)`` with random actions; done envs are reset as the
    rollout loop resets them (autoreset off: a done env must be reset before its next step)."""
    from ssmdp.envs import make_rollout_envs

    envs = make_rollout_envs(task, n)
    space = envs.single_action_space
    actions = np.random.default_rng(0).uniform(space.low, space.high, size=(steps, n, space.shape[0]))
    actions = actions.astype(np.float32)
    envs.reset(seed=list(range(n)))
    t0 = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = envs.step(a)
        done = terminated | truncated
        if done.any():
            envs.reset(seed=[0] * n, options={"reset_mask": done})
    dt = time.perf_counter() - t0
    envs.close()
    return steps * n / dt


def mj_step_rate(task: str, steps: int) -> tuple[float, int]:
    """``mujoco.mj_step`` calls/s on the task's model and data, and the task's frame skip."""
    import mujoco

    from ssmdp.envs import make_env

    env = make_env(task)
    env.reset(seed=0)
    model, data = env.unwrapped.model, env.unwrapped.data
    t0 = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(model, data)
    dt = time.perf_counter() - t0
    frame_skip = int(env.unwrapped.frame_skip)
    env.close()
    return steps / dt, frame_skip


def measure_raw(s: Sizes) -> dict:
    out = {}
    for task in s.tasks:
        rates: dict[str, list[float]] = {"vector_env": [], "mj_step": []}
        frame_skip = 1
        for _, case in interleaved(list(rates), s.repeats):
            if case == "vector_env":
                rates[case].append(raw_vector_env_rate(task, s.episodes, s.raw_steps))
            else:
                rate, frame_skip = mj_step_rate(task, s.mj_steps)
                rates[case].append(rate)
        out[task] = {
            "n_envs": s.episodes,
            "vector_env_steps_per_s": median(rates["vector_env"]),
            "mj_step_per_s": median(rates["mj_step"]),
            "frame_skip": frame_skip,
            "mj_step_as_env_steps_per_s": median(rates["mj_step"]) / frame_skip,
        }
        log(f"raw {task}: {out[task]['vector_env_steps_per_s']:,.0f} env steps/s (vector env)")
    return out


# ---------------------------------------------------------------------------- 2. evaluation vs raw


def measure_eval_vs_raw(s: Sizes) -> dict:
    """Per task: clean and attacked evaluation of ``s.episodes`` episodes (one slot each) against raw
    stepping of the same vector env. A slot whose episode ended is no longer stepped, but the policies
    still run on the whole batch until the longest episode ends: ``slot_use`` = Σ lengths / (slots ×
    longest) is the share of the batched inference that counts."""
    from ssmdp.envs import make_rollout_envs

    out = {}
    seeds = eval_seeds(s.episodes)
    for task in s.tasks:
        attack(task)  # loaded outside the timing
        walls: dict[str, list[float]] = {"clean": [], "attacked": [], "make_envs": []}
        raw_rates, results = [], {}
        for _, case in interleaved(["raw", "clean", "attacked"], s.repeats):
            if case == "raw":
                raw_rates.append(raw_vector_env_rate(task, s.episodes, s.raw_steps))
                t0 = time.perf_counter()
                make_rollout_envs(task, s.episodes).close()
                walls["make_envs"].append(time.perf_counter() - t0)
            else:
                wall, res = timed_rollout(task, seeds, attacked=case == "attacked")
                walls[case].append(wall)
                results[case] = res
        raw = median(raw_rates)
        row = {"n_envs": s.episodes, "episodes": s.episodes, "raw_env_steps_per_s": raw}
        for case in ("clean", "attacked"):
            res, wall = results[case], median(walls[case])
            steps, longest = int(res.lengths.sum()), int(res.lengths.max())
            row[case] = {
                "wall_s": wall,
                "env_steps": steps,
                "mean_length": steps / len(res.lengths),
                "env_steps_per_s": steps / wall,
                "ratio": steps / wall / raw,
                "slot_use": steps / (len(res.lengths) * longest),
            }
        row["make_rollout_envs_s"] = median(walls["make_envs"])
        out[task] = row
        log(f"eval_vs_raw {task}: clean {row['clean']['ratio']:.2f}, attacked {row['attacked']['ratio']:.2f}")
    return out


# ------------------------------------------------------------------------------ 3. two cores vs one


def _worker_init() -> None:
    import torch

    torch.set_num_threads(1)


def _worker_rollout(task: str, seeds: list[int]) -> tuple[list[float], list[int]]:
    _, res = timed_rollout(task, seeds, attacked=True)
    return res.returns.tolist(), res.lengths.tolist()


def split_evaluation(pool, task: str, seeds: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """One evaluation as 2 processes, each running ``rollout`` on half of the seeds."""
    half = len(seeds) // 2
    futures = [pool.submit(_worker_rollout, task, part) for part in (seeds[:half], seeds[half:])]
    parts = [f.result(timeout=POOL_TIMEOUT_S) for f in futures]
    return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])


def measure_2core(s: Sizes) -> dict:
    """Attacked evaluation of ``s.episodes`` episodes: 1 process (this one) against 2 worker processes
    (forked, torch threads 1). A pool starts its workers at the first submit, so each task's first
    split run is untimed (workers started, artefacts loaded); ``cold_s`` records that first run of
    the first task (forking the workers included). The 2-process returns are also checked against
    the same two halves run in this process (same batch layout: they must be identical)."""
    seeds = eval_seeds(s.episodes)
    half = len(seeds) // 2
    out = {}
    # fork: the workers inherit this process's imports and loaded artefacts, as a stage could.
    ctx = multiprocessing.get_context("fork")
    with concurrent.futures.ProcessPoolExecutor(2, mp_context=ctx, initializer=_worker_init) as pool:
        for i, task in enumerate(s.tasks):
            t0 = time.perf_counter()
            split_evaluation(pool, task, seeds)  # warm-up: both workers load the task's artefacts
            if i == 0:
                out["cold_s"] = {"task": task, "wall_2_processes_incl_start_s": time.perf_counter() - t0}
            walls: dict[str, list[float]] = {"1 process": [], "2 processes": []}
            for _, case in interleaved(list(walls), s.repeats):
                t0 = time.perf_counter()
                if case == "1 process":
                    _, one = timed_rollout(task, seeds, attacked=True)
                else:
                    two_returns, two_lengths = split_evaluation(pool, task, seeds)
                walls[case].append(time.perf_counter() - t0)
            halves = np.concatenate(
                [timed_rollout(task, part, attacked=True)[1].returns for part in (seeds[:half], seeds[half:])]
            )
            diff = np.abs(one.returns - two_returns)
            out[task] = {
                "episodes": s.episodes,
                "wall_1_process_s": median(walls["1 process"]),
                "wall_2_processes_s": median(walls["2 processes"]),
                "ratio": median(walls["1 process"]) / median(walls["2 processes"]),
                "identical_to_halves_in_1_process": int((halves == two_returns).sum()),
                "same_lengths": int((one.lengths == two_lengths).sum()),
                "returns_within_1e-6": int(np.isclose(one.returns, two_returns, rtol=1e-6, atol=1e-6).sum()),
                "max_abs_return_diff": float(diff.max()),
                "mean_return_1_process": float(one.returns.mean()),
                "mean_return_2_processes": float(two_returns.mean()),
            }
            log(f"eval_2core_vs_1core {task}: {out[task]['ratio']:.2f}")
    return out


# --------------------------------------------------------------------------- 4. training throughput


def victim_ppo(task: str):
    """The victim PPO settings of ``task`` (``victim.ppo`` with the task's overrides)."""
    from ssmdp.ppo import with_overrides

    v = paper_params().victim
    return with_overrides(v.ppo, v.overrides.get(task, {}))


def ppo_rate(kind: str, task: str, steps: int, seed: int = 0) -> float:
    """Env steps/s of ``model.learn(steps)``: the pipeline's victim PPO (``build_ppo`` on a
    VecNormalize'd ``make_vec_env``, as ``train_victim`` builds it) or SB3's default PPO."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.logger import Logger
    from stable_baselines3.common.vec_env import VecNormalize

    from ssmdp.ppo import build_ppo

    p = paper_params()
    if kind == "pipeline":
        ppo = victim_ppo(task)
        env = VecNormalize(
            make_vec_env(task, n_envs=ppo.n_envs, seed=seed),
            norm_obs=True,
            norm_reward=True,
            clip_obs=p.victim.clip_obs,
            clip_reward=p.victim.clip_obs,
            gamma=ppo.gamma,
        )
        model = build_ppo(ppo, env, seed=seed)
    else:
        env = make_vec_env(task, n_envs=1, seed=seed)
        model = PPO("MlpPolicy", env, device="cpu", seed=seed)
        model.set_logger(Logger(folder=None, output_formats=[]))  # else SB3 makes /tmp/SB3-<time>/
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps)
    rate = model.num_timesteps / (time.perf_counter() - t0)
    env.close()
    return rate


def measure_train(s: Sizes) -> dict:
    rates: dict[str, list[float]] = {"pipeline": [], "sb3_default": []}
    for _, case in interleaved(list(rates), s.repeats):
        rates[case].append(ppo_rate(case, ONE_TASK, s.train_steps))
    ppo = victim_ppo(ONE_TASK)
    out = {
        "task": ONE_TASK,
        "steps": s.train_steps,
        "pipeline": {
            "settings": f"n_envs {ppo.n_envs}, n_steps {ppo.n_steps}, batch {ppo.batch_size}, "
            f"epochs {ppo.n_epochs}, net {ppo.net_arch}",
            "env_steps_per_s": median(rates["pipeline"]),
        },
        "sb3_default": {
            "settings": "n_envs 1, n_steps 2048, batch 64, epochs 10, net [64, 64]",
            "env_steps_per_s": median(rates["sb3_default"]),
        },
        "ratio": median(rates["pipeline"]) / median(rates["sb3_default"]),
        "note": "throughput only: returns are not compared (that needs full training runs)",
    }
    log(f"train_vs_sb3_default: {out['ratio']:.2f}")
    return out


# --------------------------------------------------------------------------------- 5. the gate grid


def grid_params(s: Sizes):
    p = paper_params()
    t = ONE_TASK
    updates = {
        f"gate.frontier.attack_costs.{t}": list(s.grid_costs),
        "gate.frontier.train_seeds": list(s.grid_seeds),
        f"gate.frontier.timesteps.{t}": s.grid_steps,
        "gate.frontier.selection_episodes": s.grid_episodes,
        "evaluate.episodes": s.grid_episodes,
    }
    if s.quick:
        updates.update({f"gate.ppo.{k}": v for k, v in QUICK_GATE_PPO.items()})
    return with_updates(p, updates)


def selection_checks(timesteps: int, rollout: int, every: int) -> int:
    """How often ``SelectBest`` scores a gate run (the untrained start included), as ``ssmdp.ppo``
    schedules it: after each rollout that passes a multiple of ``every``, and at the end if the last
    rollout was not scored."""
    done, next_check, checks, last = 0, every, 1, 0
    while done < timesteps:
        done += rollout
        if done >= next_check:
            next_check += every
            checks, last = checks + 1, done
    return checks + (last != done)


def run_sequential(p, out_dir: Path) -> tuple[list[dict], list[dict]]:
    """The grid as a loop of ``train_and_evaluate``; per run its result and its timing parts."""
    import pandas as pd

    from ssmdp.frontier import grid, train_and_evaluate

    results, parts = [], []
    for run in grid(ONE_TASK, p):
        t0 = time.perf_counter()
        res = train_and_evaluate(ONE_TASK, p, str(DATA / ONE_TASK), run, str(out_dir / run.name))
        wall = time.perf_counter() - t0
        curve = pd.read_csv(out_dir / run.name / "curve.csv")
        results.append(res)
        # learn() = selection checks + training; the rest = loading, set-up, final evaluation.
        parts.append(
            {"run_s": wall, "learn_s": res["wall_seconds"], "first_check_s": float(curve.wall_seconds[0])}
        )
    return results, parts


def run_on_ray(p, out_dir: Path) -> tuple[list[dict], float, float]:
    """The grid through ``run_grid`` on a fresh local Ray with every core; (results, grid seconds,
    Ray start + stop seconds)."""
    import ray

    from ssmdp.frontier import run_grid

    t0 = time.perf_counter()
    # address="local": a new instance of our own, never one another job started on this machine.
    ray.init(
        address="local",
        num_cpus=os.cpu_count(),
        include_dashboard=False,
        log_to_driver=False,
        _temp_dir=str(SCRATCH / "ray"),
    )
    t1 = time.perf_counter()
    try:
        results = run_grid(ONE_TASK, p, DATA / ONE_TASK, out_dir)
    finally:
        t2 = time.perf_counter()
        ray.shutdown()
    return results, t2 - t1, (t1 - t0) + (time.perf_counter() - t2)


def measure_grid(s: Sizes) -> dict:
    p = grid_params(s)
    walls: dict[str, list[float]] = {"sequential": [], "ray": [], "ray_incl_start": []}
    parts, seq_results, ray_results = [], [], []
    for rep, case in interleaved(["sequential", "ray"], s.grid_repeats):
        out_dir = SCRATCH / "grid" / f"{case}-{rep}"
        shutil.rmtree(out_dir, ignore_errors=True)
        if case == "sequential":
            t0 = time.perf_counter()
            seq_results, run_parts = run_sequential(p, out_dir)
            walls["sequential"].append(time.perf_counter() - t0)
            parts += run_parts
        else:
            ray_results, grid_s, start_s = run_on_ray(p, out_dir)
            walls["ray"].append(grid_s)
            walls["ray_incl_start"].append(grid_s + start_s)
        log(f"grid {case} (repeat {rep}): {walls[case][-1]:.1f} s")
    same = max(
        float(np.max(np.abs(np.subtract(a["returns"], b["returns"]))))
        for a, b in zip(seq_results, ray_results, strict=True)
    )
    g = p.gate
    rollout = g.ppo.n_envs * g.ppo.n_steps
    steps_done = math.ceil(s.grid_steps / rollout) * rollout
    checks = selection_checks(s.grid_steps, rollout, g.eval_every)
    # Per run: one selection check ≈ the first (the untrained gate); training = learn − checks.
    check_s = median([x["first_check_s"] for x in parts])
    train_s_per_step = median([(x["learn_s"] - checks * x["first_check_s"]) / steps_done for x in parts])
    fixed_s = median([x["run_s"] - x["learn_s"] for x in parts])
    out = {
        "task": ONE_TASK,
        "runs": len(seq_results),
        "grid": f"{len(s.grid_costs)} λ × {len(s.grid_seeds)} seeds, {s.grid_steps:,} steps each",
        "workers": os.cpu_count(),
        "sequential_s": median(walls["sequential"]),
        "ray_s": median(walls["ray"]),
        "ray_incl_start_s": median(walls["ray_incl_start"]),
        "speedup": median(walls["sequential"]) / median(walls["ray"]),
        "speedup_incl_ray_start": median(walls["sequential"]) / median(walls["ray_incl_start"]),
        "ray_equals_sequential_max_abs_return_diff": same,
        "per_run": {
            "wall_s": median([x["run_s"] for x in parts]),
            "selection_checks": checks,
            "selection_check_s": check_s,
            "train_s_per_100k_steps": train_s_per_step * 1e5,
            "fixed_s": fixed_s,
            "whole_run_s_per_100k_steps": median([x["run_s"] for x in parts]) / steps_done * 1e5,
        },
    }
    log(f"grid_parallel_speedup: {out['speedup']:.2f} ({out['speedup_incl_ray_start']:.2f} with Ray's start)")
    return out


def project_frontier(grid: dict) -> dict:
    """The paper-scale frontier grid of params.yaml from the measured per-run cost. A paper run of
    task T = fixed + checks × check + steps × train cost, with the costs measured on ONE_TASK and
    scaled by T's recorded gate-stage seconds per step over ONE_TASK's (ratios of records made at
    similar load)."""
    p = paper_params()
    f, g = p.gate.frontier, p.gate
    rollout = g.ppo.n_envs * g.ppo.n_steps
    per_run, speedup = grid["per_run"], grid["speedup"]

    def recorded_s_per_step(task: str) -> float | None:
        path = DATA / task / "gate" / "metrics.json"
        if not path.is_file():
            return None
        m = json.loads(path.read_text())
        return m["wall_seconds"] / m["timesteps"]

    base = recorded_s_per_step(ONE_TASK)
    tasks = {}
    for task in p.frame_attack_tasks:
        own = recorded_s_per_step(task)
        scale = own / base if own and base else 1.0
        steps = math.ceil(f.timesteps[task] / rollout) * rollout
        checks = selection_checks(f.timesteps[task], rollout, g.eval_every)
        run_s = scale * (
            per_run["fixed_s"]
            + checks * per_run["selection_check_s"]
            + steps * per_run["train_s_per_100k_steps"] / 1e5
        )
        runs = len(f.attack_costs[task]) * len(f.train_seeds)
        tasks[task] = {"runs": runs, "steps_per_run": f.timesteps[task], "scale": scale, "run_s": run_s}
    sequential = sum(t["runs"] * t["run_s"] for t in tasks.values())
    # dvc runs the frontier stages one after another; each stage's runs spread over the workers.
    on_workers = {
        str(n): sum(math.ceil(t["runs"] / n) * t["run_s"] for t in tasks.values()) for n in RAY_WORKERS
    }
    return {
        "tasks": tasks,
        "runs": sum(t["runs"] for t in tasks.values()),
        "sequential_h": sequential / 3600,
        "this_machine_h": sequential / speedup / 3600,
        "this_machine_cores": os.cpu_count(),
        "ray_workers_h": {n: s / 3600 for n, s in on_workers.items()},
        "assumes": "one core per Ray worker at this machine's per-core speed; each task's frontier "
        "stage waits for the previous one (dvc runs stages in turn); summarize's random controls "
        "(one evaluation per λ) and Ray's start are left out",
    }


# -------------------------------------------------------------------------------------- 6. growth


def measure_scaling(s: Sizes) -> dict:
    """Attacked evaluation wall time against the number of parallel episodes (n_envs = episodes)."""
    walls: dict[str, list[float]] = {str(n): [] for n in s.scaling_episodes}
    steps = {}
    for _, case in interleaved(list(walls), s.repeats):
        wall, res = timed_rollout(ONE_TASK, eval_seeds(int(case)), attacked=True)
        walls[case].append(wall)
        steps[case] = int(res.lengths.sum())
    out = {
        n: {"wall_s": median(w), "env_steps": steps[n], "env_steps_per_s": steps[n] / median(w)}
        for n, w in walls.items()
    }
    log("eval wall time: " + ", ".join(f"{n} episodes {v['wall_s']:.2f} s" for n, v in out.items()))
    return {"task": ONE_TASK, "attacked": True, "episodes": out}


def run_killable(cmd: list[str], cwd: Path, env: dict, timeout: float) -> tuple[int | None, str, float]:
    """Run ``cmd`` in its own process group; on timeout kill that group. (returncode or None, output, s)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(
        cmd,
        cwd=cwd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    try:
        output, _ = proc.communicate(timeout=timeout)
        code = proc.returncode
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        output, _ = proc.communicate()
        code = None
    return code, output, time.perf_counter() - t0


def measure_dvc_noop(quick: bool) -> dict:
    """``python -m dvc repro`` on a fresh ``git clone`` (the committed state), the venv's bin first on
    PATH. A first clone checks with ``dvc status`` that nothing would run; if something would, the
    second clone times ``dvc repro --dry`` instead, so the benchmark never starts a stage. --quick
    times the ``dvc status`` of the first clone only."""
    env = {**os.environ, "PATH": str(Path(sys.executable).parent) + os.pathsep + os.environ.get("PATH", "")}

    def fresh_clone(name: str) -> Path:
        dest = SCRATCH / name
        shutil.rmtree(dest, ignore_errors=True)
        subprocess.run(["git", "clone", "--quiet", "--no-hardlinks", str(REPO), str(dest)], check=True)
        return dest

    def dvc(args: list[str], clone: str) -> tuple[int | None, str, float]:
        return run_killable([sys.executable, "-m", "dvc", *args], fresh_clone(clone), env, DVC_TIMEOUT_S)

    cmd = ["status"]
    code, output, wall = dvc(cmd, "clone-status")
    up_to_date = code == 0 and "up to date" in output
    stale = [x.rstrip(":") for x in output.splitlines() if x.endswith(":") and x[:1] not in ("", " ", "\t")]
    changed = sorted({x.split(":", 1)[1].strip() for x in output.splitlines() if "modified:" in x})
    if not quick:
        cmd = ["repro"] if up_to_date else ["repro", "--dry"]
        code, output, wall = dvc(cmd, "clone-repro")
    lines = [x.strip() for x in output.splitlines() if x.strip()]
    printed = lines[-1] if up_to_date and lines else f"{len(stale)} stages not up to date: {', '.join(stale)}"
    out = {
        "command": "python -m dvc " + " ".join(cmd),
        "up_to_date": up_to_date,
        "returncode": code,
        "wall_s": wall,
        "printed": printed[:300],
        "dvc_status_changed": changed,  # what a fresh clone's dvc status lists as modified
    }
    log(f"dvc: {out['command']} {wall:.1f} s ({out['printed'][:80]})")
    return out


def stage_records() -> list[dict]:
    """Each stage's wall time as recorded by the stage: its notebook's papermill duration (the whole
    stage) and the timing keys of its metrics.json; and how many other recorded stages ran at the same
    time (other jobs on the machine are not recorded anywhere, so they cannot be counted)."""
    rows = []
    items = [(kind, task, f"{task}/{nb}") for task in paper_params().tasks for kind, nb in NOTEBOOKS.items()]
    for kind, task, nb in [*items, ("report", None, "08_report")]:
        path = REPO / "executed" / f"{nb}.ipynb"
        if not path.is_file():
            continue
        pm = json.loads(path.read_text())["metadata"].get("papermill", {})
        metrics_path = DATA / task / kind / "metrics.json" if task else None
        metrics = json.loads(metrics_path.read_text()) if metrics_path and metrics_path.is_file() else {}
        rows.append(
            {
                "stage": f"{kind}@{task}" if task else kind,
                "kind": kind,
                "task": task,
                "notebook_s": pm.get("duration"),
                "start": pm.get("start_time"),
                "end": pm.get("end_time"),
                "metrics": {k: v for k, v in metrics.items() if k.endswith("_seconds") or k == "timesteps"},
            }
        )
    timed = [r for r in rows if r["start"] and r["end"]]
    spans = [(datetime.fromisoformat(r["start"]), datetime.fromisoformat(r["end"])) for r in timed]
    for r in rows:
        r["overlapping_stages"] = None
    for r, (a0, a1) in zip(timed, spans, strict=True):
        r["overlapping_stages"] = sum(b0 < a1 and a0 < b1 for b0, b1 in spans) - 1
    return rows


def project_table1(records: list[dict]) -> dict:
    """``dvc repro --force`` of Table 1's chain (victim … evaluate per task, then report) from the
    recorded stage times: as dvc runs it (one stage at a time), and as 2 lanes (the per-task chains
    split over 2 cores, longest first)."""
    seconds = {r["stage"]: r["notebook_s"] for r in records if r["notebook_s"] is not None}
    chains, missing = {}, []
    for task in paper_params().frame_attack_tasks:
        stages = [f"{k}@{task}" for k in TABLE1_CHAIN]
        missing += [st for st in stages if st not in seconds]
        chains[task] = sum(seconds.get(st, 0.0) for st in stages)
    report = seconds.get("report", 0.0)
    lanes = [0.0, 0.0]
    for chain in sorted(chains.values(), reverse=True):
        lanes[lanes.index(min(lanes))] += chain
    return {
        "chains_h": {t: c / 3600 for t, c in chains.items()},
        "one_stage_at_a_time_h": (sum(chains.values()) + report) / 3600,
        "two_lanes_h": (max(lanes) + report) / 3600,
        "missing_records": missing,
        "source": "stage wall times as recorded by the stages (executed notebooks' papermill duration)",
    }


def measure_peak_rss(s: Sizes) -> dict:
    """Peak RSS of each stage kind: a short version of the stage's core function in a child process
    (``--stage-child``), which prints its own ``VmHWM`` last. Not ``ru_maxrss``: on Linux a child's
    ``ru_maxrss`` starts at its parent's RSS (inherited across fork and exec), so every child of
    this large process would report at least this process's size."""
    out = {}
    logs = SCRATCH / "stage-logs"
    logs.mkdir(parents=True, exist_ok=True)
    for kind in s.rss_kinds:
        missing = report_inputs_missing() if kind == "report" else []
        if missing:
            out[kind] = {"skipped": f"its inputs are not there yet: {', '.join(missing)}"}
            continue
        cmd = [sys.executable, str(Path(__file__).resolve()), "--stage-child", kind] + (["--quick"] * s.quick)
        log_path = logs / f"{kind}.log"
        t0 = time.perf_counter()
        with log_path.open("w") as log_file:
            code = subprocess.run(cmd, cwd=REPO, stdout=log_file, stderr=subprocess.STDOUT).returncode
        wall = time.perf_counter() - t0
        lines = log_path.read_text().strip().splitlines() or ["no output"]
        out[kind] = {"wall_s": wall, "returncode": code}
        if code == 0 and lines[-1].startswith(HWM_MARK):
            out[kind]["peak_rss_mb"] = int(lines[-1].split()[1]) / 1024
            log(f"peak RSS {kind}: {out[kind]['peak_rss_mb']:.0f} MB ({wall:.0f} s)")
        else:
            out[kind]["error"] = lines[-1][:200]
            log(f"peak RSS {kind}: failed (exit {code}), see {log_path}")
    return out


def vm_hwm_kb() -> int:
    """This process's peak resident set size (kB), from /proc/self/status."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1])
    raise RuntimeError("no VmHWM in /proc/self/status")


def report_inputs_missing() -> list[str]:
    paths = []
    for task in paper_params().frame_attack_tasks:
        for name in ("evaluate/summary.json", "evaluate/curves.csv", "frontier/points.csv"):
            if not (DATA / task / name).is_file():
                paths.append(f"data/{task}/{name}")
    return paths


def stage_params(kind: str, quick: bool):
    """The settings of a stage kind's short version. Full mode: paper settings with PPO training cut
    to ``FULL.stage_steps`` steps and Robust Sarsa to 500 iterations (its data at full size),
    tentative and evaluate at full size; --quick: the demo's tiny settings."""
    import yaml

    from ssmdp.config import parse_params
    from ssmdp.demo import tiny_params

    t, n, p = ONE_TASK, FULL.stage_steps, paper_params()
    if quick:
        return parse_params(tiny_params(yaml.safe_load((REPO / "params.yaml").read_text()), t))
    short = {
        "victim": {f"victim.timesteps.{t}": n, "victim.eval_every": n},
        "adversary": {
            f"adversary.timesteps.{t}": n,
            "adversary.eval_every": n,
            f"adversary.scan.{t}": p.adversary.scan[t][:1],
        },
        "sarsa": {"sarsa.iterations": 500, "sarsa.diagnostic.states": 20},
        "gate": {f"gate.timesteps.{t}": n, "gate.eval_every": n},
        "frontier_run": {f"gate.frontier.timesteps.{t}": n, "gate.eval_every": n},
    }
    return with_updates(p, short.get(kind, {}))


def stage_child(kind: str, quick: bool) -> None:
    """One stage kind's core function on :func:`stage_params` (ONE_TASK), outputs under SCRATCH; prints
    its peak RSS last."""
    import torch

    t, p = ONE_TASK, stage_params(kind, quick)
    torch.set_num_threads(p.torch_threads)
    out = SCRATCH / "stage-out" / kind
    shutil.rmtree(out, ignore_errors=True)
    data = DATA / t
    if kind == "victim":
        from ssmdp.victim_training import train_victim

        train_victim(t, p, out)
    elif kind == "adversary":
        from ssmdp.adversary_training import train_adversary

        train_adversary(t, p, data / "victim", out)
    elif kind == "sarsa":
        from ssmdp.sarsa_training import train_sarsa

        train_sarsa(t, p, data / "victim", data / "adversary", out)
    elif kind == "tentative":
        from ssmdp.tentative import search_beta

        search_beta(t, p, data, out)
    elif kind == "gate":
        from ssmdp.gate_training import train_gate

        train_gate(t, p, data / "victim", data / "adversary", out)
    elif kind == "frontier_run":
        from ssmdp.frontier import FrontierRun, train_and_evaluate

        f = p.gate.frontier
        train_and_evaluate(t, p, str(data), FrontierRun(f.attack_costs[t][0], f.train_seeds[0]), str(out))
    elif kind == "evaluate":
        from ssmdp.evaluate import evaluate_task

        evaluate_task(t, p, data, out)
    elif kind == "report":
        from ssmdp.report import write_report

        write_report(p, DATA, out, REPO / "references" / "paper_table1.csv")
    print(f"{HWM_MARK} {vm_hwm_kb()}", flush=True)


def check_full_settings() -> None:
    """--quick runs tiny sizes; this at least loads every full-size setting and artefact it would use."""
    grid_params(FULL)
    for kind in FULL.rss_kinds:
        stage_params(kind, quick=False)
    for task in FULL.tasks:
        attack(task)
        victim_ppo(task)
    log(f"full-size settings valid; artefacts of {', '.join(FULL.tasks)} load")


# --------------------------------------------------------------------------------------- the report


def verdict(key: str, value: float | None) -> str:
    """ "met", or by what factor the figure falls short of its target."""
    if value is None:
        return "not measured"
    op, target = TARGETS[key]
    if {">=": value >= target, "<": value < target, "<=": value <= target}[op]:
        return "met"
    return f"short ×{target / value if op == '>=' else value / target:.2f}"


def headline(r: dict) -> list[list[str]]:
    """(figure, measured, target, verdict) rows: every figure with a target."""
    rows = []
    for task, v in r["eval_vs_raw"].items():
        ratio = v["attacked"]["ratio"]
        rows.append(
            [f"eval_vs_raw, attacked, {task}", f"{ratio:.2f}", "≥ 0.9", verdict("eval_vs_raw", ratio)]
        )
    for task, v in r["eval_2core_vs_1core"].items():
        if task != "cold_s":
            ratio = v["ratio"]
            rows.append(
                [
                    f"eval_2core_vs_1core, {task}",
                    f"{ratio:.2f}",
                    "≥ 1.6",
                    verdict("eval_2core_vs_1core", ratio),
                ]
            )
    tr = r["train_vs_sb3_default"]
    rows.append([f"train_vs_sb3_default, {tr['task']}", f"{tr['ratio']:.2f}", "≥ 4",
                 verdict("train_vs_sb3_default", tr["ratio"])])  # fmt: skip
    gr = r["grid_parallel_speedup"]
    rows.append([f"grid_parallel_speedup, {gr['workers']} workers (with Ray's start)",
                 f"{gr['speedup']:.2f} ({gr['speedup_incl_ray_start']:.2f})", "≥ 1.8",
                 verdict("grid_parallel_speedup", gr["speedup"])])  # fmt: skip
    dvc = r["growth"]["dvc_noop"]
    stale = "" if dvc["up_to_date"] else f" (`{dvc['command']}`: the commit is not up to date)"
    measured = f"{dvc['wall_s']:.1f} s{stale}"
    rows.append(["no-op dvc repro, fresh clone", measured, "< 10 s",
                 verdict("dvc_noop_seconds", dvc["wall_s"] if dvc["up_to_date"] else None)])  # fmt: skip
    rss = [v["peak_rss_mb"] for v in r["growth"]["peak_rss"].values() if v.get("returncode") == 0]
    if rss:
        rows.append(
            [
                "peak RSS, largest stage kind",
                f"{max(rss):,.0f} MB",
                "< 2 GB",
                verdict("peak_rss_mb", max(rss)),
            ]
        )
    t1 = r["growth"]["projection_table1"]
    for name, key in (
        ("2 lanes", "two_lanes_h"),
        ("one stage at a time, as dvc runs it", "one_stage_at_a_time_h"),
    ):
        rows.append([f"dvc repro --force, Table 1 chain, {name}", f"{t1[key]:.2f} h", "≤ 2 h",
                     verdict("table1_chain_hours_2_cores", t1[key])])  # fmt: skip
    return rows


def table(header: list[str], rows: list[list]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return "\n".join(lines + ["| " + " | ".join(str(c) for c in row) + " |" for row in rows])


def md_header(r: dict) -> str:
    m = r["machine"]
    quick = " **--quick: tiny sizes; the figures mean nothing.**" if r["sizes"]["quick"] else ""
    return (
        f"Measured by `make bench` on {m['cores']} cores ({m['cpu']}), commit `{m['commit']}`, {m['date']}; "
        f"load average {m['load_average_start']} at the start, {m['load_average_end']} at the end; "
        f"repeats {r['sizes']['repeats']}, interleaved, medians; torch threads {m['torch_threads']}.{quick}"
    )


def md_eval(r: dict) -> str:
    raw, ev = r["raw_env_steps_per_s"], r["eval_vs_raw"]
    rows = []
    for task, e in ev.items():
        c, a = e["clean"], e["attacked"]
        rows.append([
            task,
            f"{raw[task]['mj_step_as_env_steps_per_s']:,.0f}",
            f"{raw[task]['vector_env_steps_per_s']:,.0f}",
            f"{c['env_steps_per_s']:,.0f} ({c['ratio']:.2f})",
            f"{a['env_steps_per_s']:,.0f} ({a['ratio']:.2f})",
            f"{a['mean_length']:.0f}",
            f"{a['slot_use']:.2f}",
            f"{e['make_rollout_envs_s']:.2f}",
        ])  # fmt: skip
    header = ["task", "mj_step (as env steps)", "raw vector env", "clean loop", "attacked loop",
              "attacked mean length", "slot use", "make envs s"]  # fmt: skip
    return "\n".join([
        f"## The evaluation loop against raw stepping ({r['sizes']['episodes']} episodes, one slot each)",
        "",
        "Env steps/s counted as the sum of episode lengths; in brackets, over the raw vector env (random "
        "actions). `mj_step`: MuJoCo alone, divided by the frame skip. Slot use: Σ lengths / (slots × "
        "longest episode), the share of the batched policy inference that counts (a slot whose episode "
        "ended is not stepped, but the policies still see the whole batch until the longest ends). The "
        "rollout's timing includes making and closing its envs (last column).",
        "",
        table(header, rows),
    ])  # fmt: skip


def md_2core(r: dict) -> str:
    two = r["eval_2core_vs_1core"]
    rows = [
        [t, f"{v['wall_1_process_s']:.2f}", f"{v['wall_2_processes_s']:.2f}", f"{v['ratio']:.2f}",
         f"{v['identical_to_halves_in_1_process']}/{v['episodes']}", f"{v['same_lengths']}/{v['episodes']}",
         f"{v['returns_within_1e-6']}/{v['episodes']}", f"{v['max_abs_return_diff']:.3g}",
         f"{v['mean_return_1_process']:.1f} / {v['mean_return_2_processes']:.1f}"]
        for t, v in two.items()
        if t != "cold_s"
    ]  # fmt: skip
    header = ["task", "1 process s", "2 processes s", "ratio", "returns = same halves in 1 process",
              "lengths = 1 process", "returns within 1e-6 of 1 process", "max abs return diff",
              "mean return 1 / 2 processes"]  # fmt: skip
    cold = two["cold_s"]
    return "\n".join([
        "## One evaluation on 2 cores (attacked; 2 forked processes, half of the seeds each)",
        "",
        "Workers started and artefacts loaded before the timing; with the pool started inside it, "
        f"{cold['task']} took {cold['wall_2_processes_incl_start_s']:.1f} s. The 2-process returns are "
        "compared with the same two halves run in 1 process (the same batch layout: identical if the "
        "split is right) and with the one-process run (another layout: equal only up to float summation "
        "order, which MuJoCo amplifies over an episode; see ssmdp.rollout).",
        "",
        table(header, rows),
    ])  # fmt: skip


def md_train(r: dict) -> str:
    tr = r["train_vs_sb3_default"]
    rows = [
        [name, tr[key]["settings"], f"{tr[key]['env_steps_per_s']:,.0f}"]
        for name, key in (("pipeline (victim.ppo)", "pipeline"), ("SB3 default", "sb3_default"))
    ]
    return "\n".join([
        f"## Training throughput ({tr['task']}, {tr['steps']:,} env steps each)",
        "",
        table(["PPO", "settings", "env steps/s"], rows),
        "",
        f"Ratio {tr['ratio']:.2f}; {tr['note']}.",
    ])  # fmt: skip


def md_grid(r: dict) -> str:
    gr, fp = r["grid_parallel_speedup"], r["projection_frontier"]
    pr = gr["per_run"]
    workers = ", ".join(f"{h:.2f} h on {n} Ray workers" for n, h in fp["ray_workers_h"].items())
    rows = [
        [t, v["runs"], f"{v['steps_per_run']:,}", f"{v['scale']:.2f}", f"{v['run_s']:.0f}"]
        for t, v in fp["tasks"].items()
    ]
    return "\n".join([
        f"## Gate grid on Ray ({gr['task']}, {gr['grid']})",
        "",
        f"Sequential {gr['sequential_s']:.1f} s; Ray with {gr['workers']} workers {gr['ray_s']:.1f} s "
        f"({gr['ray_incl_start_s']:.1f} s with Ray's start and stop): speedup {gr['speedup']:.2f} "
        f"({gr['speedup_incl_ray_start']:.2f}). Ray's returns equal the sequential ones within "
        f"{gr['ray_equals_sequential_max_abs_return_diff']:.3g}.",
        "",
        f"Per run {pr['wall_s']:.1f} s = {pr['fixed_s']:.1f} s fixed (loading, set-up, final evaluation) + "
        f"{pr['selection_checks']} selection checks of ≈ {pr['selection_check_s']:.1f} s + training at "
        f"**{pr['train_s_per_100k_steps']:.1f} s per 100 k gate steps** "
        f"({pr['whole_run_s_per_100k_steps']:.1f} s per 100 k steps for the whole run at this size).",
        "",
        f"Projected, the paper-scale frontier grid of params.yaml ({fp['runs']} runs): "
        f"{fp['sequential_h']:.2f} h in sequence, {fp['this_machine_h']:.2f} h on this machine's "
        f"{fp['this_machine_cores']} cores (at the measured speedup), {workers}. Assumes {fp['assumes']}.",
        "",
        table(["task", "runs", "steps per run", f"cost scale vs {ONE_TASK}", "projected s per run"], rows),
    ])  # fmt: skip


def md_growth(r: dict) -> str:
    g, fp = r["growth"], r["projection_frontier"]
    sc, dvc, t1 = g["eval_scaling"], g["dvc_noop"], g["projection_table1"]
    scaling = "; ".join(
        f"{n} episodes {v['wall_s']:.2f} s ({v['env_steps_per_s']:,.0f} env steps/s)"
        for n, v in sc["episodes"].items()
    )
    records = [
        [x["stage"], f"{x['notebook_s']:,.0f}" if x["notebook_s"] is not None else "—",
         ", ".join(f"{k} {v:,.0f}" for k, v in x["metrics"].items()) or "—",
         "—" if x["overlapping_stages"] is None else x["overlapping_stages"]]
        for x in g["stage_records"]
    ]  # fmt: skip
    rss = [
        [k, f"{v['peak_rss_mb']:,.0f}" if "peak_rss_mb" in v else "—",
         f"{v['wall_s']:.0f}" if "wall_s" in v else "—", v.get("skipped") or v.get("error") or ""]
        for k, v in g["peak_rss"].items()
    ]  # fmt: skip
    chains = ", ".join(f"{t} {h:.2f} h" for t, h in t1["chains_h"].items())
    missing = f"; no record of {', '.join(t1['missing_records'])}" if t1["missing_records"] else ""
    workers = ", ".join(f"{h:.2f} h on {n} Ray workers" for n, h in fp["ray_workers_h"].items())
    return "\n".join([
        "## How cost grows",
        "",
        f"Attacked evaluation, {sc['task']}, n_envs = episodes: {scaling}.",
        "",
        f"No-op dvc repro on a fresh clone of the commit: `{dvc['command']}` took {dvc['wall_s']:.1f} s and "
        f"printed: {dvc['printed']}",
        "",
        "Stage wall times as recorded by the stage (papermill's duration of the executed notebook; the "
        "timing keys of its metrics.json), and how many other recorded stages ran at the same time. "
        "Whether other jobs shared the cores is recorded nowhere: these are not idle-machine figures.",
        "",
        table(["stage", "notebook s", "metrics.json", "overlapping stages"], records),
        "",
        f"Peak RSS of each stage kind ({ONE_TASK}): a short version of the stage's core function in a "
        "process of its own (PPO stages cut to a few thousand steps, Robust Sarsa to 500 iterations on "
        "its full data, tentative and evaluate at full size; nothing they hold grows with training "
        "length). A frontier run is what one Ray worker runs; Ray's own processes are not counted.",
        "",
        table(["stage kind", "peak RSS MB", "wall s", "note"], rss),
        "",
        f"`dvc repro --force`, projected from the recorded stage times: Table 1's chain (victim … evaluate "
        f"per task, then the report) {t1['one_stage_at_a_time_h']:.2f} h one stage at a time (as dvc runs "
        f"it), {t1['two_lanes_h']:.2f} h as 2 lanes of per-task chains; per task {chains}{missing}. The "
        f"frontier grid on top: {fp['this_machine_h']:.2f} h on this machine, {workers}.",
    ])  # fmt: skip


def markdown(r: dict) -> str:
    parts = [
        "# Benchmarks",
        md_header(r),
        table(["figure", "measured", "target", ""], headline(r)),
        md_eval(r),
        md_2core(r),
        md_train(r),
        md_grid(r),
        md_growth(r),
    ]
    return "\n\n".join(parts) + "\n"


# ----------------------------------------------------------------------------------------------- main


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="tiny sizes, results to /tmp/ssmdp-bench/")
    ap.add_argument(
        "--one-pass",
        action="store_true",
        help="full sizes, but one repeat of each figure and no peak-RSS children (about a third of the time)",
    )
    ap.add_argument("--stage-child", choices=RSS_KINDS, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.stage_child:
        stage_child(args.stage_child, args.quick)
        return

    import torch

    sizes = QUICK if args.quick else FULL
    if args.one_pass and not args.quick:
        sizes = dataclasses.replace(FULL, repeats=1, grid_repeats=1, rss_kinds=())
    out_dir = SCRATCH if args.quick else REPO / "benchmarks"
    for d in (SCRATCH, out_dir):
        d.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(paper_params().torch_threads)
    t0 = time.perf_counter()
    r: dict = {"machine": machine(), "sizes": dataclasses.asdict(sizes)}
    log(f"{r['machine']['cores']} cores, {r['machine']['cpu']}, commit {r['machine']['commit']}")
    if sizes.quick:
        check_full_settings()
    try:
        r["raw_env_steps_per_s"] = measure_raw(sizes)
        r["eval_vs_raw"] = measure_eval_vs_raw(sizes)
        r["eval_2core_vs_1core"] = measure_2core(sizes)
        r["train_vs_sb3_default"] = measure_train(sizes)
        r["grid_parallel_speedup"] = measure_grid(sizes)
        r["projection_frontier"] = project_frontier(r["grid_parallel_speedup"])
        records = stage_records()
        r["growth"] = {
            "eval_scaling": measure_scaling(sizes),
            "dvc_noop": measure_dvc_noop(sizes.quick),
            "stage_records": records,
            "peak_rss": measure_peak_rss(sizes),
            "projection_table1": project_table1(records),
        }
    except BaseException:
        # Whatever was measured before the failure is kept, beside (never instead of) the results.
        partial = out_dir / "results.partial.json"
        partial.write_text(json.dumps(r, indent=2) + "\n")
        log(f"failed; what was measured is in {partial}")
        raise
    r["machine"]["load_average_end"] = [round(x, 2) for x in os.getloadavg()]
    r["bench_wall_s"] = time.perf_counter() - t0
    r["targets"] = [{"figure": f, "measured": v, "target": t, "verdict": d} for f, v, t, d in headline(r)]
    (out_dir / "results.json").write_text(json.dumps(r, indent=2) + "\n")
    (out_dir / "results.md").write_text(markdown(r))
    log(f"wrote {out_dir}/results.json and results.md in {r['bench_wall_s']:.0f} s")
    print("\n".join(markdown(r).split("\n## ")[0].splitlines()[2:]))


if __name__ == "__main__":
    main()
