"""How much the rollout loop costs on top of stepping the simulator.

Baseline, measured in the same run: the same gymnasium vector env stepped with precomputed random
actions (pure simulation). Then ``ssmdp.rollout`` with a victim and no attack. Prints env-steps/s
of both and their ratio (1.0 = the loop is free).

    python benchmarks/rollout_overhead.py [--task Hopper-v5] [--victim data/Hopper-v5/victim] [--episodes 16]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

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
    ap.add_argument("--victim", default=None, help="victim directory (default data/<task>/victim)")
    ap.add_argument("--episodes", type=int, default=16)
    ap.add_argument("--n-envs", type=int, default=16)
    args = ap.parse_args()

    victim = Victim.load(args.victim or f"data/{args.task}/victim", args.task)
    t0 = time.perf_counter()
    res = rollout(victim, args.task, list(range(args.episodes)), n_envs=args.n_envs)
    dt = time.perf_counter() - t0
    loop_rate = res.lengths.sum() / dt
    sim_rate = simulator_only(args.task, args.n_envs, steps=max(200, int(res.lengths.sum() // args.n_envs)))
    print(f"task {args.task}, {args.n_envs} parallel envs, {res.lengths.sum():,} victim steps")
    print(f"simulator only      : {sim_rate:10,.0f} env-steps/s")
    print(f"rollout (no attack) : {loop_rate:10,.0f} env-steps/s")
    print(f"ratio rollout/sim   : {loop_rate / sim_rate:10.2f}")


if __name__ == "__main__":
    main()
