"""Gates: when to apply the preliminary adversary. Batched ``decide(x, δ) -> g ∈ {0, 1}``, ``g = 1``
meaning attack (the victim sees ``x + δ``). All run through :func:`ssmdp.rollout.rollout`.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from ssmdp.victim import CheckpointError, Victim

QFunction = Callable[[np.ndarray, np.ndarray], np.ndarray]


class Always:
    """Attack every step: the full-time attack."""

    def decide(self, x: np.ndarray, delta: np.ndarray) -> np.ndarray:
        return np.ones(len(x), dtype=np.int64)


class Never:
    """Never attack: the clean victim, through the attacked loop."""

    def decide(self, x: np.ndarray, delta: np.ndarray) -> np.ndarray:
        return np.zeros(len(x), dtype=np.int64)


class RandomGate:
    """Attack each step independently with probability ``p`` (seeded)."""

    def __init__(self, p: float, seed: int):
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"p must be in [0, 1], got {p}")
        self.p = float(p)
        self.rng = np.random.default_rng(seed)

    def decide(self, x: np.ndarray, delta: np.ndarray) -> np.ndarray:
        return (self.rng.random(len(x)) < self.p).astype(np.int64)


class Tentative:
    """The Tentative Frame Attack: attack when ``t(x) = Q′(x, π(x)) − Q′(x, π(x + δ)) > β``.

    ``t`` is how much worse, by the victim's own (Robust Sarsa) value estimate, the action the
    attack would cause is than the action the victim would take.

    Args:
        q: batched Q′(x, a) → values, e.g. ``functools.partial(ssmdp.sarsa.q_values, network)``.
        victim: the victim π whose actions are compared.
        beta: the threshold; ``+inf`` never attacks, ``-inf`` always does.
    """

    def __init__(self, q: QFunction, victim: Victim, beta: float):
        if np.isnan(beta):
            raise ValueError("beta must be a number, got nan")
        self.q, self.victim, self.beta = q, victim, float(beta)

    def tentative(self, x: np.ndarray, delta: np.ndarray) -> np.ndarray:
        """``t(x)`` for a batch."""
        return self.q(x, self.victim.act(x)) - self.q(x, self.victim.act(x + delta))

    def decide(self, x: np.ndarray, delta: np.ndarray) -> np.ndarray:
        return (self.tentative(x, delta) > self.beta).astype(np.int64)


class LearnedGate:
    """The Optimal Frame Attack's gate: an SB3 PPO policy over Discrete(2), acting deterministically.

    Args:
        policy: SB3 actor-critic policy of the gate.
        show_delta: the gate observes ``[x, δ(x)]`` rather than ``x`` (as it was trained).
    """

    def __init__(self, policy: torch.nn.Module, show_delta: bool):
        self.policy = policy.eval()
        self.show_delta = show_delta

    @torch.no_grad()
    def decide(self, x: np.ndarray, delta: np.ndarray) -> np.ndarray:
        obs = np.concatenate([x, delta], axis=1) if self.show_delta else x
        return self.policy.get_distribution(torch.as_tensor(obs)).get_actions(deterministic=True).numpy()

    @classmethod
    def load(cls, path: str | Path, obs_dim: int, show_delta: bool) -> LearnedGate:
        """Load an SB3 PPO gate and check it observes what the rollout will show it."""
        import zipfile

        from stable_baselines3 import PPO

        path = Path(path)
        if not path.is_file():
            raise CheckpointError(f"gate checkpoint missing: {path}")
        try:
            model = PPO.load(path, device="cpu")
        except (zipfile.BadZipFile, KeyError, ValueError, RuntimeError, EOFError) as err:
            raise CheckpointError(f"{path} is not a readable SB3 PPO checkpoint: {err}") from None
        expected = (obs_dim * (2 if show_delta else 1),)
        if model.observation_space.shape != expected or getattr(model.action_space, "n", None) != 2:
            raise CheckpointError(
                f"{path}: gate observes {model.observation_space.shape} with action space "
                f"{model.action_space}, expected observation {expected} and Discrete(2)"
            )
        return cls(model.policy, show_delta)
