"""How much control cost can an observation attack force on the Ant victim, upright and flipped?

For states of one clean episode (upright) and of the second half of one episode under a given
adversary checkpoint in which the ant lies on its back, the victim's effort Σ clip(π(x + δ))²
(MuJoCo charges 0.5 × that per step) clean, under the checkpoint, and under EffortPGD (10 and 50
ascent steps, ε = 0.15). Run from the repo root:

    python experiments/adversary_ant_termination_penalty/effort_probe.py MODEL.zip SEED
"""

import sys

import gymnasium as gym
import numpy as np
from stable_baselines3 import PPO

from ssmdp.attacks import OptimalAttack
from ssmdp.victim import SB3Actor, Victim
from ssmdp.warm_start import EffortPGD

EPS = 0.15
victim = Victim.load("data/Ant-v5/victim", "Ant-v5")
attack = OptimalAttack(SB3Actor(PPO.load(sys.argv[1], device="cpu").policy), EPS, victim.obs_dim)


def states(seed: int, adversary) -> tuple[np.ndarray, np.ndarray]:
    env = gym.make("Ant-v5")
    obs, _ = env.reset(seed=seed)
    xs, zs = [], []
    while True:
        x = victim.normalize(obs[None])
        xs.append(x[0])
        zs.append(env.unwrapped.data.qpos[2])
        seen = x + adversary.perturb(x) if adversary else x
        obs, _, terminated, truncated, _ = env.step(victim.act(seen)[0])
        if terminated or truncated:
            return np.array(xs, np.float32), np.array(zs)


def effort(x: np.ndarray) -> float:
    return float((np.clip(victim.act(x), -1, 1) ** 2).sum(1).mean())


upright, _ = states(123, None)
attacked, z = states(int(sys.argv[2]), attack)
flipped = attacked[len(attacked) // 2 :]
print(
    f"attacked episode: {len(attacked)} steps, torso height in its second half {z[len(z) // 2 :].mean():.2f}"
)
for name, x in (("upright (clean episode)", upright[:300]), ("flipped (second half)", flipped)):
    pgd = {s: effort(x + EffortPGD(victim, EPS, s, seed=0).perturb(x)) for s in (10, 50)}
    print(
        f"{name}: clean {effort(x):.2f}, checkpoint {effort(x + attack.perturb(x)):.2f}, "
        f"EffortPGD-10 {pgd[10]:.2f}, EffortPGD-50 {pgd[50]:.2f}  (of 8; cost per step = half)"
    )
