"""Preliminary adversaries h: batched ``perturb(x) -> δ`` with ``‖δ‖∞ ≤ ε`` by construction.

``x`` is the victim-normalized observation (the attack surface, as in Zhang et al.); the victim
then acts on ``x + δ``. Every adversary clips before it scales, so the bound holds for any input and
any network output — including NaN-free garbage from an untrained policy.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch
from torch import nn

if TYPE_CHECKING:
    from ssmdp.config import Params
    from ssmdp.victim import Victim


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
        #: The sha256 of the ``model.zip`` it was loaded from (:meth:`load` sets it).
        self.sha256: str | None = None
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
    def load(cls, directory: str | Path, epsilon: float, victim: Victim) -> OptimalAttack:
        """Load the adversary artefact in ``directory`` for ``victim``, to attack with ``epsilon``.

        The manifest must name ``victim``'s task and :func:`~ssmdp.artefacts.victim_fingerprint`
        (h learned to attack that victim) and the ε it was trained for (attacking with another ε
        would silently rescale what it learned); any mismatch is a
        :class:`~ssmdp.artefacts.CheckpointError` naming both values. Nothing in the files is
        executed. The attack returned knows the ``sha256`` of its ``model.zip``, which a gate
        trained with it names.

        Args:
            victim: the victim it will attack, as :meth:`Victim.load` returns it.
        """
        from ssmdp.artefacts import CheckpointError, expect, load_ppo_policy, read_manifest, victim_identity
        from ssmdp.layout import MANIFEST_FILE, MODEL_FILE
        from ssmdp.victim import SB3Actor

        directory = Path(directory)
        task, fingerprint = victim_identity(victim, "adversary")
        epsilon = _check_epsilon(epsilon)
        manifest = read_manifest(directory, "adversary", task)
        path = directory / MANIFEST_FILE
        expect(path, "victim_sha256", manifest.get("victim_sha256"), fingerprint)
        trained_for = manifest.get("epsilon")
        if not isinstance(trained_for, int | float) or isinstance(trained_for, bool):
            raise CheckpointError(
                f"{path}: the adversary's epsilon is missing or not a number: {trained_for!r}"
            )
        expect(path, "epsilon", float(trained_for), epsilon)
        spec = manifest.get("policy")
        if spec is None:
            raise CheckpointError(f"{path}: an adversary's manifest needs a policy section")
        obs_dim = victim.obs_dim
        expect(path, "obs_dim", manifest["obs_dim"], obs_dim)
        expect(path, "policy observation_shape", spec["observation_shape"], [obs_dim])
        expect(path, "policy action", spec["action"], "box")
        expect(path, "policy action_shape", spec["action_shape"], [obs_dim])
        policy = load_ppo_policy(directory / MODEL_FILE, manifest, "adversary")
        attack = cls(SB3Actor(policy), epsilon, obs_dim)
        attack.sha256 = manifest["files"][MODEL_FILE]
        return attack


def write_adversary_manifest(
    directory: str | Path, task: str, victim: Victim, epsilon: float, policy: nn.Module | dict
) -> dict:
    """Write the adversary's ``manifest.json`` once its ``model.zip`` is in ``directory``.

    Args:
        victim: the victim it was trained against (loaded with :meth:`Victim.load`).
        policy: the SB3 policy in that ``model.zip``, or its :func:`~ssmdp.artefacts.policy_spec`.
    """
    from ssmdp.artefacts import victim_identity, write_manifest
    from ssmdp.layout import MODEL_FILE

    victim_task, fingerprint = victim_identity(victim, "adversary")
    if task != victim_task:
        raise ValueError(f"an adversary for {task} cannot be made against a victim of {victim_task}")
    return write_manifest(
        directory,
        "adversary",
        task,
        victim.obs_dim,
        victim.act_dim,
        [MODEL_FILE],
        policy=policy,
        victim_sha256=fingerprint,
        epsilon=float(epsilon),
    )


class RandomAttack:
    """Uniform noise in the ε-ball: the control that shows a learned attack is more than noise."""

    def __init__(self, epsilon: float, seed: int):
        self.epsilon = _check_epsilon(epsilon)
        self._eps32 = float32_budget(self.epsilon)
        self.rng = np.random.default_rng(seed)

    def perturb(self, x: np.ndarray) -> np.ndarray:
        shape = np.shape(x)
        return self._eps32 * self.rng.uniform(-1.0, 1.0, size=shape).astype(np.float32)


def evaluate_adversary(task: str, params: Params, victim: Victim, out_dir: Path, record: dict) -> dict:
    """Reload the adversary in ``out_dir`` (``model.zip`` and its ``manifest.json``) as any later
    stage will, measure the victim on the ``seeds.evaluation`` episodes clean, under
    :class:`RandomAttack` and under it, and write ``metrics.json``: those results, then ``record``
    (how the adversary was made). Returns it."""
    from ssmdp.io import write_json
    from ssmdp.layout import METRICS_FILE
    from ssmdp.rollout import rollout
    from ssmdp.seeds import episode_seeds

    eps = params.epsilon[task]
    attack = OptimalAttack.load(out_dir, eps, victim)
    metrics = {"task": task, "epsilon": eps}
    episodes = params.adversary.final_episodes
    seeds = episode_seeds(params.seeds.evaluation, episodes)
    n = params.rollout_envs
    clean = rollout(victim, task, seeds, n_envs=n).summary()
    noise = rollout(
        victim, task, seeds, adversary=RandomAttack(eps, seed=params.seeds.train), n_envs=n
    ).summary()
    optimal = rollout(victim, task, seeds, adversary=attack, n_envs=n).summary()
    metrics.update(
        {
            "episodes": episodes,
            "episode_seeds": "seeds.evaluation",
            "none": clean,
            "random_attack": noise,
            "optimal_attack": optimal,
            **record,
        }
    )
    write_json(out_dir / METRICS_FILE, metrics)
    return metrics
