"""The behaviour data Robust Sarsa fits Q′ on: the clean victim, its stochastic policy, and episodes
attacked by h at random timing.

The Tentative Frame Attack compares Q′(x, π(x)) with Q′(x, π(x + δ)): two *different* actions, at
states where attacks happen. Transitions of the deterministic, unattacked victim have a = π(x)
always, which leaves Q′'s dependence on a unconstrained. So the behaviour also samples actions
from the victim's own Gaussian and lets h perturb it at random steps over a grid of rates, which
both varies the action and visits the states an attack leads to. The target stays
``r + γ·Q′(x′, π(x′))``, π(x′) being the *clean* victim's deterministic action (recorded in
``Transitions.action_next``): Q′ evaluates the clean victim off-policy. The transitions themselves
are recorded by :func:`ssmdp.sarsa.collect_transitions`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ssmdp.sarsa import Transitions
from ssmdp.victim import Victim


class GaussianBehaviour:
    """The victim acting by its stochastic policy: ``clip(μ(x) + σ·ξ)``, ``ξ ~ N(0, I)``, seeded.

    Presents the :class:`~ssmdp.victim.Victim` interface the rollout loop uses.
    """

    def __init__(self, victim: Victim, std: np.ndarray, seed: int):
        self.victim = victim
        self.std = np.asarray(std, dtype=np.float32)
        if self.std.shape != (victim.act_dim,) or not np.isfinite(self.std).all() or (self.std < 0).any():
            raise ValueError(f"std must be {victim.act_dim} finite non-negative numbers, got {std}")
        self.rng = np.random.default_rng(seed)
        self.obs_dim, self.act_dim = victim.obs_dim, victim.act_dim

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        return self.victim.normalize(obs)

    def act(self, x: np.ndarray) -> np.ndarray:
        mean = self.victim.act(x)
        noisy = mean + self.std * self.rng.standard_normal(mean.shape).astype(np.float32)
        return np.clip(noisy, self.victim.action_low, self.victim.action_high)


def policy_std(victim: Victim) -> np.ndarray:
    """σ of the victim's Gaussian policy (SB3's state-independent ``log_std``)."""
    log_std = getattr(getattr(victim.actor, "policy", None), "log_std", None)
    if log_std is None:
        raise TypeError("the victim's actor has no Gaussian log_std to sample actions with")
    return np.exp(log_std.detach().numpy()).astype(np.float32)


def concatenate(parts: Sequence[Transitions]) -> Transitions:
    """Several collections as one, their episode indices made distinct and increasing."""
    offset, episodes = 0, []
    for p in parts:
        episodes.append(p.episode + offset)
        offset += int(p.episode.max()) + 1 if len(p) else 0
    cat = {
        name: np.concatenate([getattr(p, name) for p in parts])
        for name in ("x", "action", "reward", "x_next", "action_next", "terminal")
    }
    return Transitions(**cat, episode=np.concatenate(episodes))
