"""Preliminary adversaries h: batched ``perturb(x) -> δ`` with ``‖δ‖∞ ≤ ε`` by construction.

``x`` is the victim-normalized observation (the attack surface, as in Zhang et al.); the victim
then acts on ``x + δ``. Every adversary clips before it scales, so the bound holds for any input and
any network output — including NaN-free garbage from an untrained policy.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import nn


def _check_epsilon(epsilon: float) -> float:
    epsilon = float(epsilon)
    if not (np.isfinite(epsilon) and epsilon > 0):
        raise ValueError(f"epsilon must be > 0, got {epsilon}")
    return epsilon


def float32_budget(epsilon: float) -> np.float32:
    """The largest float32 not above ``epsilon``: ``float32(0.075)`` rounds *up*, past the budget."""
    eps32 = np.float32(epsilon)
    return eps32 if float(eps32) <= epsilon else np.nextafter(eps32, np.float32(0))


class OptimalAttack:
    """The learned "Optimal Attack" of Zhang et al. 2021: ``δ = ε · clip(μ_h(x), −1, 1)``.

    Args:
        actor: module mapping a batch of x to the adversary policy's deterministic mean.
        epsilon: the L∞ budget.
        obs_dim: the size of x the adversary was trained on.
    """

    def __init__(self, actor: nn.Module, epsilon: float, obs_dim: int):
        self.actor = actor.eval()
        self.epsilon = _check_epsilon(epsilon)
        self._eps32 = float32_budget(self.epsilon)
        self.obs_dim = int(obs_dim)

    @torch.no_grad()
    def perturb(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=np.float32)
        if x.ndim != 2 or x.shape[1] != self.obs_dim:
            raise ValueError(f"x must have shape (n, {self.obs_dim}), got {x.shape}")
        mean = self.actor(torch.as_tensor(x)).numpy()
        return self._eps32 * np.clip(mean, -1.0, 1.0, dtype=np.float32)

    @classmethod
    def load(cls, directory: str | Path, epsilon: float, obs_dim: int) -> OptimalAttack:
        """Load ``model.zip`` (SB3 PPO over the SA-MDP) and check it fits ``epsilon`` and ``obs_dim``.

        The ε the adversary was trained for is stored beside it (``metrics.json``); attacking with
        another ε would silently rescale what it learned, so a mismatch is an error.
        """
        import json
        import zipfile

        from stable_baselines3 import PPO

        from ssmdp.victim import CheckpointError, SB3Actor

        directory = Path(directory)
        model_path, meta_path = directory / "model.zip", directory / "metrics.json"
        for p in (model_path, meta_path):
            if not p.is_file():
                raise CheckpointError(f"adversary checkpoint missing: {p}")
        trained_for = json.loads(meta_path.read_text()).get("epsilon")
        if trained_for is None or not np.isclose(trained_for, epsilon):
            raise CheckpointError(
                f"{directory}: the adversary was trained for epsilon={trained_for}, "
                f"asked to attack with {epsilon}"
            )
        try:
            model = PPO.load(model_path, device="cpu")
        except (zipfile.BadZipFile, KeyError, ValueError, RuntimeError, EOFError) as err:
            raise CheckpointError(f"{model_path} is not a readable SB3 PPO checkpoint: {err}") from None
        shapes = (model.observation_space.shape, model.action_space.shape)
        if shapes != ((obs_dim,), (obs_dim,)):
            raise CheckpointError(
                f"{model_path}: adversary maps {shapes[0]} → {shapes[1]}, the victim's x has size {obs_dim}"
            )
        return cls(SB3Actor(model.policy), epsilon, obs_dim)


class RandomAttack:
    """Uniform noise in the ε-ball: the control that shows a learned attack is more than noise."""

    def __init__(self, epsilon: float, seed: int):
        self.epsilon = _check_epsilon(epsilon)
        self._eps32 = float32_budget(self.epsilon)
        self.rng = np.random.default_rng(seed)

    def perturb(self, x: np.ndarray) -> np.ndarray:
        shape = np.shape(x)
        return self._eps32 * self.rng.uniform(-1.0, 1.0, size=shape).astype(np.float32)
