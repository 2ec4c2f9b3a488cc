"""Section 5, the gate grid: a small grid on Ray against the same grid in a loop, the per-run cost
split from it, and the paper-scale frontier grid projected from that cost."""

from __future__ import annotations

import json
import math
import os
import shutil
import time
from pathlib import Path

import numpy as np
from common import interleaved, log, median, paper_params, with_updates
from settings import DATA, ONE_TASK, QUICK_GATE_PPO, RAY_WORKERS, SCRATCH, Sizes

from ssmdp import layout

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
        curve = pd.read_csv(out_dir / run.name / layout.CURVE_FILE)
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
        path = layout.TaskDirs.of(task, DATA).gate / layout.METRICS_FILE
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
