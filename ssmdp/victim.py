"""The victim π: a frozen observation normalizer and a deterministic policy, behind one interface.

Every attack talks to a :class:`Victim` through two batched calls::

    x = victim.normalize(obs)   # (n, obs_dim) raw observations → normalized x, the attack surface
    a = victim.act(x)           # (n, obs_dim) → (n, act_dim) mean action, clipped to the action box

The project's own victims are SB3 PPO policies with SB3 VecNormalize statistics
(:meth:`Victim.load`); :mod:`ssmdp.atla` builds the same object from Zhang et al.'s checkpoints.
"""

from __future__ import annotations

import pickle
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from ssmdp.envs import make_env

MODEL_FILE = "model.zip"
VECNORMALIZE_FILE = "vecnormalize.pkl"


class CheckpointError(ValueError):
    """A checkpoint is missing, corrupt, or does not fit the task."""


@dataclass(frozen=True)
class ObsNormalizer:
    """``x = clip((o − mean) / scale, −clip, clip)`` with frozen statistics."""

    mean: np.ndarray
    scale: np.ndarray
    clip: float

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return np.clip((obs - self.mean) / self.scale, -self.clip, self.clip).astype(np.float32)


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
    """

    def __init__(
        self, normalizer: ObsNormalizer, actor: nn.Module, action_low: np.ndarray, action_high: np.ndarray
    ):
        self.normalizer = normalizer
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
        mean = self.actor(torch.as_tensor(self._check(x, "x"))).numpy()
        return np.clip(mean, self.action_low, self.action_high)

    @classmethod
    def from_sb3(cls, model, obs_rms, clip_obs: float, epsilon: float = 1e-8) -> Victim:
        """From an SB3 PPO model and VecNormalize's ``obs_rms`` (copied, so later training can't move it)."""
        normalizer = ObsNormalizer(
            mean=np.array(obs_rms.mean, dtype=np.float64),
            scale=np.sqrt(np.array(obs_rms.var, dtype=np.float64) + epsilon),
            clip=float(clip_obs),
        )
        space = model.action_space
        return cls(normalizer, SB3Actor(model.policy), space.low, space.high)

    @classmethod
    def load(cls, directory: str | Path, task: str) -> Victim:
        """Load ``model.zip`` and ``vecnormalize.pkl`` from ``directory`` and check they fit ``task``.

        These are the project's own artefacts (SB3's formats); foreign checkpoints go through
        :mod:`ssmdp.atla` instead, which never unpickles code.
        """
        from stable_baselines3 import PPO
        from stable_baselines3.common.vec_env import VecNormalize

        directory = Path(directory)
        model_path, norm_path = directory / MODEL_FILE, directory / VECNORMALIZE_FILE
        for p in (model_path, norm_path):
            if not p.is_file():
                raise CheckpointError(f"victim checkpoint missing: {p}")
        env = make_env(task)
        obs_dim = env.observation_space.shape[0]
        try:
            model = PPO.load(model_path, device="cpu")
        except (zipfile.BadZipFile, KeyError, ValueError, RuntimeError, EOFError) as err:
            raise CheckpointError(f"{model_path} is not a readable SB3 PPO checkpoint: {err}") from None
        if model.observation_space.shape != (obs_dim,):
            raise CheckpointError(
                f"{model_path}: the policy expects observations of shape {model.observation_space.shape}, "
                f"{task} gives ({obs_dim},)"
            )
        # What VecNormalize.load does, with the shape checked before the env is attached.
        try:
            with norm_path.open("rb") as f:
                vecnorm = pickle.load(f)
        except (pickle.UnpicklingError, EOFError, AttributeError, ValueError, ImportError) as err:
            raise CheckpointError(f"{norm_path} is not a readable VecNormalize file: {err}") from None
        if not isinstance(vecnorm, VecNormalize):
            raise CheckpointError(f"{norm_path} holds a {type(vecnorm).__name__}, not a VecNormalize")
        if vecnorm.obs_rms.mean.shape != (obs_dim,):
            raise CheckpointError(
                f"{norm_path}: the normalizer expects observations of shape {vecnorm.obs_rms.mean.shape}, "
                f"{task} gives ({obs_dim},)"
            )
        env.close()
        return cls.from_sb3(model, vecnorm.obs_rms, vecnorm.clip_obs, vecnorm.epsilon)
