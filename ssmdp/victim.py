"""The victim π: a frozen observation normalizer and a deterministic policy, behind one interface.

Every attack talks to a :class:`Victim` through two batched calls::

    x = victim.normalize(obs)   # (n, obs_dim) raw observations → normalized x, the attack surface
    a = victim.act(x)           # (n, obs_dim) → (n, act_dim) mean action, clipped to the action box

The project's own victims are SB3 PPO policies with frozen VecNormalize statistics, stored as
:mod:`ssmdp.artefacts` describes (:meth:`Victim.load`); :mod:`ssmdp.atla` builds the same object
from Zhang et al.'s checkpoints.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from ssmdp.artefacts import (
    VICTIM_FILES,
    CheckpointError,
    expect,
    fingerprint_of_manifest,
    load_ppo_policy,
    parse_normalizer,
    read_manifest,
    read_verified,
    save_normalizer,
    write_manifest,
)
from ssmdp.envs import make_env
from ssmdp.io import atomic_save
from ssmdp.layout import MANIFEST_FILE, MODEL_FILE, NORMALIZER_FILE

__all__ = [
    "MODEL_FILE",
    "NORMALIZER_FILE",
    "CheckpointError",
    "ObsNormalizer",
    "SB3Actor",
    "Victim",
    "save_victim",
]


@dataclass(frozen=True)
class ObsNormalizer:
    """``x = clip((o − mean) / scale, −clip, clip)`` with frozen statistics."""

    mean: np.ndarray
    scale: np.ndarray
    clip: float

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return np.clip((obs - self.mean) / self.scale, -self.clip, self.clip).astype(np.float32)

    @classmethod
    def from_stats(cls, mean: np.ndarray, var: np.ndarray, clip_obs: float, epsilon: float) -> ObsNormalizer:
        """VecNormalize's ``clip((o − mean) / sqrt(var + epsilon), −clip_obs, clip_obs)``, copied."""
        return cls(
            mean=np.array(mean, dtype=np.float64),
            scale=np.sqrt(np.array(var, dtype=np.float64) + epsilon),
            clip=float(clip_obs),
        )


class SB3Actor(nn.Module):
    """The deterministic mean action of an SB3 actor-critic policy with Gaussian actions.

    The same tensor as ``policy.get_distribution(x).get_actions(deterministic=True)`` (the mode of
    a diagonal Gaussian is its mean), without building a distribution object at every call, which
    cost as much as the network itself at the rollout's batch sizes.
    """

    def __init__(self, policy: nn.Module):
        super().__init__()
        from stable_baselines3.common.distributions import DiagGaussianDistribution

        if type(policy.action_dist) is not DiagGaussianDistribution:
            raise TypeError(
                f"SB3Actor needs a diagonal Gaussian policy, got {type(policy.action_dist).__name__}"
            )
        self.policy = policy

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        p = self.policy
        features = p.extract_features(x, p.pi_features_extractor)
        return p.action_net(p.mlp_extractor.forward_actor(features))


class Victim:
    """A fixed policy acting on normalized observations.

    Args:
        normalizer: raw observation → x.
        actor: module mapping a batch of x to the policy's mean action.
        action_low, action_high: the action box; actions are clipped to it.
        task: the task it was made for, if known (:meth:`load` sets it).
        fingerprint: :func:`~ssmdp.artefacts.victim_fingerprint` of the artefact it was loaded
            from (:meth:`load` sets it); artefacts made against this victim must name it.
    """

    def __init__(
        self,
        normalizer: ObsNormalizer,
        actor: nn.Module,
        action_low: np.ndarray,
        action_high: np.ndarray,
        task: str | None = None,
        fingerprint: str | None = None,
    ):
        self.normalizer = normalizer
        self.task = task
        self.fingerprint = fingerprint
        self.actor = actor.eval()
        self.action_low = np.asarray(action_low, dtype=np.float32)
        self.action_high = np.asarray(action_high, dtype=np.float32)
        self.obs_dim = int(normalizer.mean.shape[0])
        self.act_dim = int(self.action_low.shape[0])

    def _check(self, a: np.ndarray, what: str) -> np.ndarray:
        a = np.asarray(a, dtype=np.float32)
        if a.ndim != 2 or a.shape[1] != self.obs_dim:
            raise ValueError(f"{what} must have shape (n, {self.obs_dim}), got {a.shape}")
        return a

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        """Batched raw observations ``(n, obs_dim)`` → normalized ``x``."""
        return self.normalizer(self._check(obs, "observation"))

    @torch.no_grad()
    def act(self, x: np.ndarray) -> np.ndarray:
        """Batched ``x`` ``(n, obs_dim)`` → deterministic action ``(n, act_dim)``, clipped to the box."""
        x = self._check(x, "x")
        # Arrays from Ray's object store are read-only; torch would warn that it cannot write them.
        mean = self.actor(torch.as_tensor(x if x.flags.writeable else x.copy())).numpy()
        return np.clip(mean, self.action_low, self.action_high)

    @classmethod
    def from_sb3(cls, model, obs_rms, clip_obs: float, epsilon: float = 1e-8) -> Victim:
        """From an SB3 PPO model and VecNormalize's ``obs_rms`` (copied, so later training can't move it)."""
        normalizer = ObsNormalizer.from_stats(obs_rms.mean, obs_rms.var, clip_obs, epsilon)
        space = model.action_space
        return cls(normalizer, SB3Actor(model.policy), space.low, space.high)

    @classmethod
    def load(cls, directory: str | Path, task: str) -> Victim:
        """Load the victim artefact in ``directory`` (``manifest.json``, ``model.zip``,
        ``normalizer.npz``) and check it was made for ``task``.

        Nothing in the files is executed (:mod:`ssmdp.artefacts`): the policy is rebuilt from its
        weights, the normalizer is plain arrays, and both must be the files the manifest lists.
        The victim returned knows its ``task`` and :func:`~ssmdp.artefacts.victim_fingerprint`,
        which the adversary, Q′ and the gate are checked against when loaded for it.
        """
        directory = Path(directory)
        env = make_env(task)
        obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
        low, high = env.action_space.low, env.action_space.high
        env.close()
        manifest = read_manifest(directory, "victim", task)
        path = directory / MANIFEST_FILE
        expect(path, "obs_dim", manifest["obs_dim"], obs_dim)
        expect(path, "act_dim", manifest["act_dim"], act_dim)
        spec = manifest.get("policy")
        if spec is None:
            raise CheckpointError(f"{path}: a victim's manifest needs a policy section")
        expect(path, "policy observation_shape", spec["observation_shape"], [obs_dim])
        expect(path, "policy action", spec["action"], "box")
        expect(path, "policy action_shape", spec["action_shape"], [act_dim])
        stats = parse_normalizer(
            read_verified(directory, manifest, NORMALIZER_FILE), directory / NORMALIZER_FILE, obs_dim
        )
        policy = load_ppo_policy(directory / MODEL_FILE, manifest, "victim")
        normalizer = ObsNormalizer.from_stats(
            stats["mean"], stats["var"], stats["clip_obs"], stats["epsilon"]
        )
        return cls(
            normalizer, SB3Actor(policy), low, high, task=task, fingerprint=fingerprint_of_manifest(manifest)
        )


def save_victim(
    directory: str | Path,
    task: str,
    model,
    mean: np.ndarray,
    var: np.ndarray,
    clip_obs: float,
    epsilon: float,
) -> dict:
    """Write a victim artefact: ``model.zip`` (SB3's save), ``normalizer.npz`` and, last,
    ``manifest.json`` with their hashes; returns the manifest.

    Each file is renamed into place atomically, and the manifest is the last: a run killed in
    between leaves a directory that :meth:`Victim.load` refuses, never a mismatched pair it accepts.
    """
    directory = Path(directory)
    mean = np.asarray(mean, dtype=np.float64)
    atomic_save(directory / MODEL_FILE, model.save)
    save_normalizer(directory / NORMALIZER_FILE, mean, var, clip_obs, epsilon)
    return write_manifest(
        directory,
        "victim",
        task,
        mean.shape[0],
        model.action_space.shape[0],
        VICTIM_FILES,
        policy=model.policy,
    )
