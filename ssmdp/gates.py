"""Gates: when to apply the preliminary adversary. Batched ``decide(x, δ) -> g ∈ {0, 1}``, ``g = 1``
meaning attack (the victim sees ``x + δ``). All run through :func:`ssmdp.rollout.rollout`.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from ssmdp.artefacts import expect, load_ppo_policy, model_path, read_manifest, victim_identity
from ssmdp.layout import MANIFEST_FILE
from ssmdp.victim import CheckpointError, Victim

if TYPE_CHECKING:
    from ssmdp.attacks import OptimalAttack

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
    def load(
        cls, path: str | Path, victim: Victim, show_delta: bool, adversary: OptimalAttack
    ) -> LearnedGate:
        """Load the gate artefact at ``path`` (its ``model.zip``, or the directory holding it) for
        ``victim`` and ``adversary``, to be shown ``[x, δ]`` if ``show_delta`` else ``x``.

        The manifest must name the victim's task and fingerprint, the ``sha256`` of the
        adversary's ``model.zip``, its ε and ``show_delta``: the gate learned *when* to apply that
        adversary to that victim. Any mismatch is a :class:`CheckpointError` naming both values;
        nothing in the files is executed.
        """
        path = model_path(path)
        task, fingerprint = victim_identity(victim, "gate")
        if getattr(adversary, "sha256", None) is None:
            raise CheckpointError(
                "the gate must be loaded for an adversary loaded from its artefact (OptimalAttack.load), "
                f"whose model.zip it is checked against; got {type(adversary).__name__} without a sha256"
            )
        manifest = read_manifest(path.parent, "gate", task)
        where = path.parent / MANIFEST_FILE
        expect(where, "victim_sha256", manifest.get("victim_sha256"), fingerprint)
        expect(where, "adversary_sha256", manifest.get("adversary_sha256"), adversary.sha256)
        trained_for = manifest.get("epsilon")
        if not isinstance(trained_for, int | float) or isinstance(trained_for, bool):
            raise CheckpointError(f"{where}: the gate's epsilon is missing or not a number: {trained_for!r}")
        expect(where, "epsilon", float(trained_for), float(adversary.epsilon))
        expect(where, "show_delta", manifest.get("show_delta"), bool(show_delta))
        spec = manifest.get("policy")
        if spec is None:
            raise CheckpointError(f"{where}: a gate's manifest needs a policy section")
        expected = [victim.obs_dim * (2 if show_delta else 1)]
        expect(where, "policy observation_shape", spec["observation_shape"], expected)
        expect(where, "policy action", spec["action"], "discrete2")
        return cls(load_ppo_policy(path, manifest, "gate"), bool(show_delta))
