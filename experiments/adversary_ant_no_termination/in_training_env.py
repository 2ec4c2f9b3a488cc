"""The no-termination run's best checkpoint in its own training env (healthy_z_range = (−inf, inf),
so every episode lasts 1,000 steps): per-episode return and per-step reward terms, 8 episodes on
seeds.adversary_selection seeds. Run from the repo root:

    python experiments/adversary_ant_no_termination/in_training_env.py MODEL.zip
"""

import sys

import gymnasium as gym
import numpy as np
from stable_baselines3 import PPO

from ssmdp.attacks import OptimalAttack
from ssmdp.victim import SB3Actor, Victim

victim = Victim.load("data/Ant-v5/victim", "Ant-v5")
attack = OptimalAttack(SB3Actor(PPO.load(sys.argv[1], device="cpu").policy), 0.15, victim.obs_dim)
n = 8
envs = gym.vector.SyncVectorEnv(
    [lambda: gym.make("Ant-v5", healthy_z_range=(-np.inf, np.inf)) for _ in range(n)]
)
obs, _ = envs.reset(seed=list(range(200_000, 200_000 + n)))
terms = {k: np.zeros(n) for k in ("reward_forward", "reward_ctrl", "reward_survive")}
ret, flipped = np.zeros(n), np.zeros(n)
for _ in range(1000):
    x = victim.normalize(obs)
    obs, r, _, _, info = envs.step(victim.act(x + attack.perturb(x)))
    ret += r
    for k in terms:
        terms[k] += info[k]
    flipped += np.array([e.unwrapped.data.qpos[2] < 0.35 for e in envs.envs])
print("return over 1,000 steps", ret.round())
print("steps with the torso below 0.35", flipped)
for k, v in terms.items():
    print(k, "per step", (v / 1000).round(2))
