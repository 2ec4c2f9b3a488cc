"""Paired one-step branches: at states visited under the Optimal Attack, the discounted return of
π(x) and of π(x + δ(x)) taken once from the same MuJoCo state, then the clean victim.

    python branches.py <task> <first seed> <episodes> <states> <out.npz> [batch]

Saves x, δ, both first actions and both branches' per-step rewards (states × H, zero after a fall;
H = sarsa.diagnostic.horizon), so that the gap can be formed for any horizon up to H. ``batch``
bare envs are stepped together; which env ran which branch before changes MuJoCo's solver warm
start, so two batch sizes give two computations of the same gaps (their noise floor).
"""

import sys
import time

import numpy as np
import torch

from ssmdp.attacks import OptimalAttack
from ssmdp.config import load_params
from ssmdp.envs import make_env
from ssmdp.victim import Victim

torch.set_num_threads(1)
task, first, episodes, states, out = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
BATCH = int(sys.argv[6]) if len(sys.argv) > 6 else 64
P = load_params("params.yaml")
d = P.sarsa.diagnostic
v = Victim.load(f"data/{task}/victim", task)
h = OptimalAttack.load(f"data/{task}/adversary", P.epsilon[task], v)

t0 = time.time()
env = make_env(task)
visited = []
for seed in range(first, first + episodes):
    obs, _ = env.reset(seed=seed)
    done = False
    while not done:
        base = env.unwrapped
        x = v.normalize(obs[None])
        delta = h.perturb(x)
        visited.append((base.data.qpos.copy(), base.data.qvel.copy(), x[0], delta[0]))
        obs, _, terminated, truncated, _ = env.step(v.act(x + delta)[0])
        done = terminated or truncated
rng = np.random.default_rng(first)
chosen = rng.choice(len(visited), size=min(states, len(visited)), replace=False)
qpos = np.stack([visited[i][0] for i in chosen])
qvel = np.stack([visited[i][1] for i in chosen])
xs = np.stack([visited[i][2] for i in chosen])
deltas = np.stack([visited[i][3] for i in chosen])
a1, a2 = v.act(xs), v.act(xs + deltas)
print(f"{len(visited)} visited, {len(chosen)} chosen, {time.time() - t0:.0f} s", flush=True)


def branch_rewards(first_actions: np.ndarray, batch: int = BATCH) -> np.ndarray:
    """Per-step rewards of ``a`` then the clean victim from every chosen state (one forward per step)."""
    envs = [make_env(task).unwrapped for _ in range(batch)]
    for e in envs:
        e.reset(seed=0)
    result = np.zeros((len(first_actions), d.horizon))
    for lo in range(0, len(first_actions), batch):
        idx = np.arange(lo, min(lo + batch, len(first_actions)))
        live = np.ones(len(idx), bool)
        for j, i in enumerate(idx):
            envs[j].set_state(qpos[i], qvel[i])
        action = first_actions[idx]
        for k in range(d.horizon):
            obs = np.zeros((len(idx), xs.shape[1]))
            for j in np.flatnonzero(live):
                o, r, term, _, _ = envs[j].step(action[j])
                result[idx[j], k] = r
                obs[j] = o
                if term:
                    live[j] = False
            if not live.any():
                break
            action = v.act(v.normalize(obs))
    return result


rewards1, rewards2 = branch_rewards(a1), branch_rewards(a2)
discounts = d.gamma ** np.arange(d.horizon)
print(f"gap std at H = {d.horizon}: {np.std((rewards1 - rewards2) @ discounts):.3f}, {time.time() - t0:.0f} s")
np.savez(out, x=xs, delta=deltas, a1=a1, a2=a2, rewards1=rewards1, rewards2=rewards2, gamma=d.gamma)
