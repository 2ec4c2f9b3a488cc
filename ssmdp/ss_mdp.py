"""The SS-MDP of the paper's Lemma 1, for training the Optimal Frame Attack's gate.

Observation x (optionally with δ(x) appended), action g ∈ {0, 1} (1 = attack), the victim acts on
x + g·δ(x), reward −r − λ·g. The victim π and the preliminary adversary h are fixed and run batched.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv

from ssmdp.mdp import VictimInTheLoop
from ssmdp.rollout import Adversary
from ssmdp.victim import Victim


class SSMDP(VictimInTheLoop):
    """The strategically-timed MDP of Lemma 1: the attacker picks ``g``, the victim sees ``x + g·δ(x)``.

    Args:
        venv: SB3 VecEnv of the raw task.
        victim: the fixed victim π.
        adversary: the fixed preliminary adversary h.
        attack_cost: λ ≥ 0, charged per attacked step (the paper's setting is 0).
        show_delta: append δ(x) to the gate's observation.
    """

    def __init__(
        self,
        venv: VecEnv,
        victim: Victim,
        adversary: Adversary,
        attack_cost: float = 0.0,
        show_delta: bool = False,
    ):
        if attack_cost < 0:
            raise ValueError(f"attack_cost must be >= 0, got {attack_cost}")
        clip = float(victim.normalizer.clip)
        d = victim.obs_dim * (2 if show_delta else 1)
        super().__init__(
            venv,
            victim,
            observation_space=spaces.Box(-clip, clip, (d,), np.float32),
            action_space=spaces.Discrete(2),
        )
        self.adversary = adversary
        self.attack_cost = float(attack_cost)
        self.show_delta = show_delta

    def _observe(self, x):
        return np.concatenate([x, self.adversary.perturb(x)], axis=1) if self.show_delta else x

    def _victim_input(self, x, actions):
        g = actions.reshape(-1).astype(np.float32)
        return x + g[:, None] * self.adversary.perturb(x), self.attack_cost * g
