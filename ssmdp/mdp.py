"""The attacker's MDPs as SB3 vector envs PPO trains in, with the victim frozen inside and run
batched (one forward pass per step for all parallel environments).

SA-MDP (Zhang et al. 2021), for training the Optimal Attack h:
    observation x = victim.normalize(o), action a ∈ [−1, 1]^d,
    the victim acts on x + ε·clip(a, −1, 1), reward −r.

The SS-MDP of the paper's Lemma 1 (:mod:`ssmdp.ss_mdp`) is built on the same plumbing,
:class:`VictimInTheLoop`. Both wrap an SB3 VecEnv of the raw task (SB3's auto-reset and Monitor;
a finished episode's last observation is mapped to x as well, so PPO bootstraps truncated episodes
on the right input).
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from ssmdp.victim import Victim


class VictimInTheLoop(VecEnvWrapper):
    """Shared plumbing: raw observations → x, the attacker's action → the victim's action, reward −r."""

    def __init__(
        self, venv: VecEnv, victim: Victim, observation_space: spaces.Space, action_space: spaces.Space
    ):
        if venv.observation_space.shape != (victim.obs_dim,):
            raise ValueError(
                f"the task gives observations of shape {venv.observation_space.shape}, "
                f"the victim expects ({victim.obs_dim},)"
            )
        super().__init__(venv, observation_space=observation_space, action_space=action_space)
        self.victim = victim
        self._x: np.ndarray | None = None
        self._cost = np.zeros(venv.num_envs)

    # --- what differs between the two MDPs -----------------------------------------------------
    def _observe(self, x: np.ndarray) -> np.ndarray:
        return x

    def _victim_input(self, x: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The attacker's actions → (what the victim sees, the attack cost per env)."""
        raise NotImplementedError

    # --- VecEnv -------------------------------------------------------------------------------
    def reset(self) -> np.ndarray:
        self._x = self.victim.normalize(self.venv.reset())
        return self._observe(self._x)

    def step_async(self, actions: np.ndarray) -> None:
        seen, self._cost = self._victim_input(self._x, np.asarray(actions))
        self.venv.step_async(self.victim.act(seen))

    def step_wait(self):
        obs, reward, done, infos = self.venv.step_wait()
        self._x = self.victim.normalize(obs)
        for info in infos:
            if "terminal_observation" in info:
                x_end = self.victim.normalize(info["terminal_observation"][None])
                info["terminal_observation"] = self._observe(x_end)[0]
        return self._observe(self._x), (-reward - self._cost).astype(np.float32), done, infos


class SAMDP(VictimInTheLoop):
    """The state-adversarial MDP: the attacker picks ``a``, the victim sees ``x + ε·clip(a, −1, 1)``."""

    def __init__(self, venv: VecEnv, victim: Victim, epsilon: float):
        if not epsilon > 0:
            raise ValueError(f"epsilon must be > 0, got {epsilon}")
        clip = float(victim.normalizer.clip)
        d = victim.obs_dim
        super().__init__(
            venv,
            victim,
            observation_space=spaces.Box(-clip, clip, (d,), np.float32),
            action_space=spaces.Box(-1.0, 1.0, (d,), np.float32),
        )
        self.epsilon = float(epsilon)

    def _victim_input(self, x, actions):
        return x + self.epsilon * np.clip(actions, -1.0, 1.0).astype(np.float32), np.zeros(len(x))


class TerminationPenalty(VecEnvWrapper):
    """Takes ``penalty`` from the reward of every step that ends an episode by termination.

    Steps that end at the time limit (SB3's ``TimeLimit.truncated``) are not penalized. On a task
    whose episodes end when the body falls, an attacker trained with a penalty must do its damage
    while keeping the victim up rather than by ending the episode early.
    """

    def __init__(self, venv: VecEnv, penalty: float):
        if not penalty >= 0:
            raise ValueError(f"the termination penalty must be >= 0, got {penalty}")
        super().__init__(venv)
        self.penalty = float(penalty)

    def reset(self) -> np.ndarray:
        return self.venv.reset()

    def step_wait(self):
        obs, reward, done, infos = self.venv.step_wait()
        terminated = np.array(
            [d and not info.get("TimeLimit.truncated", False) for d, info in zip(done, infos, strict=True)]
        )
        return obs, (reward - self.penalty * terminated).astype(np.float32), done, infos
