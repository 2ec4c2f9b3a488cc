"""The Optimal Frame Attack's rate–damage frontier: gates trained at several attack costs λ and seeds.

Each run is :func:`ssmdp.gate_training.train_gate` with ``gate.attack_cost = λ``, its own PPO seed
and ``gate.frontier.timesteps``, started from Table 1's gate or from the untrained gate
(``gate.frontier.start``) and kept at its best on ``gate.frontier.selection_episodes`` of the
``seeds.gate_selection`` episodes, as the Table 1 gate is; then it is evaluated on the evaluation
episodes. Runs are independent and
seeded, so they execute as Ray tasks — every local core by default, an existing cluster when
``RAY_ADDRESS`` is set — and give the same numbers wherever they ran.

For every λ, the point is the mean return and attack rate over seeds × episodes with rliable's
CI. Its timing gain pairs every run, episode by episode, with random timing at *that run's* attack
rate: seeds of one λ may settle at different rates, and the random-timing curve is far from linear
in the rate, so a control at the seeds' mean rate would credit or blame the gate for the curve's
bend rather than for its timing.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ssmdp.config import Params
from ssmdp.layout import GATES_DIR, frontier_run
from ssmdp.ray_tasks import gather, ray_session

#: Offset of the random-timing controls' RNG seeds within ``seeds.timing_control``, one per run in
#: grid order (the evaluate stage's controls use the offsets below it, Robust Sarsa's from 1,000).
CONTROL_GATE_SEED = 200


@dataclass(frozen=True)
class FrontierRun:
    """One gate of the grid."""

    attack_cost: float
    seed: int

    @property
    def name(self) -> str:
        return frontier_run(self.attack_cost, self.seed)


def grid(task: str, params: Params) -> list[FrontierRun]:
    """The λ × seed grid of ``gate.frontier`` for ``task``."""
    f = params.gate.frontier
    return [FrontierRun(float(c), int(s)) for c in f.attack_costs[task] for s in f.train_seeds]


def run_params(params: Params, task: str, run: FrontierRun):
    """``params`` as one frontier run sees them: its λ, its seed, the frontier's timesteps and
    selection episodes."""
    f = params.gate.frontier
    gate = params.gate.model_copy(
        update={
            "attack_cost": run.attack_cost,
            "timesteps": {task: f.timesteps[task]},
            "selection_episodes": f.selection_episodes,
        }
    )
    seeds = params.seeds.model_copy(update={"train": run.seed})
    return params.model_copy(update={"gate": gate, "seeds": seeds})


def train_and_evaluate(task: str, params: Params, data_dir: str, run: FrontierRun, out_dir: str) -> dict:
    """Train one frontier gate into ``out_dir`` and evaluate it; returns its per-episode results."""
    import torch

    from ssmdp.attacks import OptimalAttack
    from ssmdp.gate_training import train_gate
    from ssmdp.gates import LearnedGate
    from ssmdp.layout import TaskDirs
    from ssmdp.rollout import rollout
    from ssmdp.seeds import episode_seeds
    from ssmdp.victim import Victim

    torch.set_num_threads(params.torch_threads)
    p = run_params(params, task, run)
    dirs = TaskDirs(Path(data_dir))
    start = dirs.gate if params.gate.frontier.start == "table1_gate" else None
    metrics = train_gate(task, p, dirs.victim, dirs.adversary, out_dir, start_from=start)
    victim = Victim.load(dirs.victim, task)
    adversary = OptimalAttack.load(dirs.adversary, params.epsilon[task], victim)
    gate = LearnedGate.load(Path(out_dir), victim, params.gate.show_delta, adversary)
    seeds = episode_seeds(params.seeds.evaluation, params.evaluate.episodes)
    res = rollout(victim, task, seeds, adversary=adversary, gate=gate, n_envs=params.rollout_envs)
    return {
        "attack_cost": run.attack_cost,
        "seed": run.seed,
        "returns": res.returns.tolist(),
        "attack_rates": res.attack_rates.tolist(),
        "episode_seeds": list(seeds),
        "best_timesteps": metrics["best_timesteps"],
        "selection_return": metrics["selection"]["mean"],
        "wall_seconds": metrics["wall_seconds"],
    }


def run_grid(task: str, params: Params, data_dir: str | Path, out_dir: str | Path) -> list[dict]:
    """Every run of the grid as a Ray task (one CPU each); their results in grid order."""
    runs = grid(task, params)
    out_dir = Path(out_dir)
    with ray_session(out_dir) as remote:
        refs = [
            remote(train_and_evaluate)(
                task, params, str(Path(data_dir).resolve()), r, str((out_dir / r.name).resolve())
            )
            for r in runs
        ]
        results = gather(refs, f"frontier@{task} runs")
    return results


def summarize(
    task: str, params, results: list[dict], data_dir: str | Path
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Per λ: the point (mean over seeds × episodes, CI) and its timing gain against random timing
    at each run's own rate on the same episodes. Returns (points, per-episode rows, with each
    episode's control return beside the gate's)."""
    from ssmdp.attacks import OptimalAttack
    from ssmdp.gates import RandomGate
    from ssmdp.layout import TaskDirs
    from ssmdp.rollout import rollout
    from ssmdp.stats import interval, paired_gain
    from ssmdp.victim import Victim

    dirs = TaskDirs(Path(data_dir))
    victim = Victim.load(dirs.victim, task)
    adversary = OptimalAttack.load(dirs.adversary, params.epsilon[task], victim)
    reps, control_seed = params.evaluate.bootstrap_reps, params.seeds.timing_control
    rows = []
    for k, r in enumerate(results):
        gate = RandomGate(float(np.mean(r["attack_rates"])), seed=control_seed + CONTROL_GATE_SEED + k)
        control = rollout(victim, task, r["episode_seeds"], adversary=adversary, gate=gate,
                          n_envs=params.rollout_envs)  # fmt: skip
        rows += [
            {
                "attack_cost": r["attack_cost"],
                "seed": r["seed"],
                "episode_seed": s,
                "return": ret,
                "attack_rate": a,
                "random_return": c,
                "random_attack_rate": ca,
            }
            for s, ret, a, c, ca in zip(
                r["episode_seeds"],
                r["returns"],
                r["attack_rates"],
                control.returns,
                control.attack_rates,
                strict=True,
            )
        ]
    episodes = pd.DataFrame(rows)
    points = []
    for cost, group in episodes.groupby("attack_cost", sort=True):
        table = group.pivot(index="seed", columns="episode_seed", values="return").to_numpy()
        controls = group.pivot(index="seed", columns="episode_seed", values="random_return").to_numpy()
        est = interval(table, reps, control_seed)
        gain = paired_gain(table, controls, reps, control_seed)
        points.append(
            {
                "attack_cost": cost,
                "seeds": len(table),
                "attack_rate": float(group["attack_rate"].mean()),
                "return_mean": est["mean"],
                "ci_low": est["ci_low"],
                "ci_high": est["ci_high"],
                "random_return_mean": float(controls.mean()),
                "gain_mean": gain["mean"],
                "gain_ci_low": gain["ci_low"],
                "gain_ci_high": gain["ci_high"],
                "p_better": gain["p_better"],
            }
        )
        print(
            f"[frontier] λ={cost:g}: return {est['mean']:.1f} [{est['ci_low']:.1f}, {est['ci_high']:.1f}] "
            f"@ {points[-1]['attack_rate']:.3f}; random at each run's rate {controls.mean():.1f}; "
            f"gain {gain['mean']:+.1f} [{gain['ci_low']:+.1f}, {gain['ci_high']:+.1f}]",
            flush=True,
        )
    return pd.DataFrame(points), episodes


def frontier_task(task: str, params: Params, data_dir: str | Path, out_dir: str | Path) -> pd.DataFrame:
    """The ``frontier`` stage: train the grid, summarize, write ``points.csv``, ``episodes.csv`` and
    ``runs.csv`` (one row a run) to ``out_dir``; each run's gate is in ``out_dir/gates/<run>/``,
    and ``gates/`` holds no other run's."""
    from ssmdp.io import atomic_save
    from ssmdp.layout import EPISODES_FILE, POINTS_FILE, RUNS_FILE

    out_dir = Path(out_dir)
    results = run_grid(task, params, data_dir, out_dir / GATES_DIR)
    points, episodes = summarize(task, params, results, data_dir)
    controls = episodes.groupby(["attack_cost", "seed"], sort=False)["random_return"].mean()
    runs = pd.DataFrame(
        [
            {
                "attack_cost": r["attack_cost"],
                "seed": r["seed"],
                "attack_rate": float(np.mean(r["attack_rates"])),
                "return_mean": float(np.mean(r["returns"])),
                "random_return_mean": float(controls[r["attack_cost"], r["seed"]]),
                "selection_return": r["selection_return"],
                "best_timesteps": r["best_timesteps"],
                "wall_seconds": r["wall_seconds"],
            }
            for r in results
        ]
    )
    atomic_save(out_dir / RUNS_FILE, lambda p: runs.to_csv(p, index=False))
    atomic_save(out_dir / EPISODES_FILE, lambda p: episodes.to_csv(p, index=False))
    atomic_save(out_dir / POINTS_FILE, lambda p: points.to_csv(p, index=False))
    # Gates of an earlier grid (other costs or seeds) are no part of this frontier.
    current = {r.name for r in grid(task, params)}
    for stale in (out_dir / GATES_DIR).iterdir():
        if stale.is_dir() and stale.name not in current:
            shutil.rmtree(stale)
    return points
