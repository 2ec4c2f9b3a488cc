"""How much the rollout loop costs on top of stepping the simulator.

Baseline, measured in the same run: the same gymnasium vector env stepped with precomputed random
actions (pure simulation). Then ``ssmdp.rollout`` with the victim and no attack, and with the
victim under the committed Optimal Attack. Prints env-steps/s and the ratios to the baseline
(1.0 = the loop is free).

    python benchmarks/rollout_overhead.py [--task Hopper-v5] [--episodes 16]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from ssmdp.attacks import OptimalAttack
from ssmdp.config import load_params
from ssmdp.envs import make_rollout_envs
from ssmdp.rollout import rollout
from ssmdp.victim import Victim


def simulator_only(task: str, n_envs: int, steps: int) -> float:
    envs = make_rollout_envs(task, n_envs)
    envs.reset(seed=list(range(n_envs)))
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(steps, *envs.action_space.shape)).astype(np.float32)
    t0 = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = envs.step(a)
        done = term | trunc
        if done.any():
            envs.reset(seed=[0] * n_envs, options={"reset_mask": done})
    dt = time.perf_counter() - t0
    envs.close()
    return steps * n_envs / dt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--task", default="Hopper-v5")
    ap.add_argument("--data", default=None, help="the task's artefacts (default data/<task>)")
    ap.add_argument("--episodes", type=int, default=16)
    ap.add_argument("--n-envs", type=int, default=16)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()

    data = Path(args.data or f"data/{args.task}")
    victim = Victim.load(data / "victim", args.task)
    attack = OptimalAttack.load(data / "adversary", load_params().epsilon[args.task], victim)
    seeds = list(range(args.episodes))
    cases = {"simulator only": None, "rollout, no attack": None, "rollout, Optimal Attack": attack}
    rates: dict[str, list[float]] = {name: [] for name in cases}
    # Interleaved repeats, reported as medians: a 2-core machine's speed drifts between runs.
    for _ in range(args.repeats):
        for name, adversary in cases.items():
            if name == "simulator only":
                rates[name].append(simulator_only(args.task, args.n_envs, steps=1000))
                continue
            t0 = time.perf_counter()
            res = rollout(victim, args.task, seeds, adversary=adversary, n_envs=args.n_envs)
            rates[name].append(res.lengths.sum() / (time.perf_counter() - t0))
    base = float(np.median(rates["simulator only"]))
    print(
        f"task {args.task}, {args.n_envs} parallel envs, {args.episodes} episodes, median of {args.repeats}"
    )
    for name, values in rates.items():
        rate = float(np.median(values))
        print(f"{name:24s}: {rate:10,.0f} env-steps/s   ratio to simulator {rate / base:5.2f}")


if __name__ == "__main__":
    main()
