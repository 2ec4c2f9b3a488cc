"""Zhang et al. (2021)'s released PPO victims and ATLA adversaries, read without running their code.

Their checkpoints (``ATLA_robust_RL``, ``model-ppo-*.model`` and ``attack-ppo-*.model``) are
``torch.save`` pickles that reference their own code base (``policy_gradients.*``) and old ``gym``
classes. Unpickling them normally would import, and run, whatever those names resolve to; here
they are read by :mod:`ssmdp.untrusted_pickle`, which rebuilds tensors, arrays and containers,
turns every other global into an inert :class:`~ssmdp.untrusted_pickle.ForeignObject` record and
caps the hostile input (its ``MAX_*`` constants). This module turns the records into the project's
objects::

    victim = load_atla_victim(".../model-ppo-hopper.model", "Hopper-v5")
    victim, adversary = load_atla_attack(".../attack-ppo-hopper.model", "Hopper-v5", epsilon=0.075)

A released file is also checked against the checksums in ``references/atla_release.sha256``
(:func:`verify_release_file`).
"""

from __future__ import annotations

import functools
import hashlib
import itertools
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from ssmdp.attacks import OptimalAttack
from ssmdp.envs import make_env
from ssmdp.untrusted_pickle import (
    ForeignObject,
    clip_text,
    describe_error,
    load_checkpoint_bytes,
    read_checkpoint_bytes,
    short_repr,
)
from ssmdp.victim import CheckpointError, ObsNormalizer, Victim

# Their code base's ZFilter: x = clip((o − μ) / (σ + 1e-8), −10, 10).
ZFILTER_EPSILON = 1e-8
ZFILTER_CLIP = 10.0

HIDDEN_SIZES = (64, 64)

# Released Ant files observe 111 dims: MuJoCo 1.5 filled the 84 contact-force entries that
# gymnasium's Ant-v5 (105 dims) partly drops, so no truncation maps one onto the other faithfully.
ANT_RELEASE_OBS_DIM = 111

#: ``sha256sum`` list of the released files, by ``<PPO|SAPPO>/<file name>``.
RELEASE_CHECKSUMS = Path(__file__).resolve().parents[1] / "references" / "atla_release.sha256"


@functools.cache
def _release_checksums() -> dict[str, str]:
    try:
        lines = RELEASE_CHECKSUMS.read_text().splitlines()
    except OSError as err:
        raise CheckpointError(f"the released files' checksums are missing: {describe_error(err)}") from None
    sums = {}
    for number, line in enumerate(lines, 1):
        digest, _, name = line.partition(" ")
        name = name[1:] if name[:1] in (" ", "*") else name  # sha256sum's text or binary mode
        if len(digest) != 64 or not name:
            raise CheckpointError(f"{RELEASE_CHECKSUMS}:{number} is not a sha256sum line")
        sums[name] = digest.lower()
    return sums


def _check_release(path: Path, data: bytes, allow_unlisted: bool) -> str:
    digest = hashlib.sha256(data).hexdigest()
    absolute = Path(os.path.abspath(path))
    name = f"{absolute.parent.name}/{absolute.name}"
    expected = _release_checksums().get(name)
    if expected is None:
        if not allow_unlisted:
            raise CheckpointError(
                f"{path} is not a released ATLA file ({name} is not in {RELEASE_CHECKSUMS})"
            )
    elif digest != expected:
        raise CheckpointError(
            f"{path} is not the released {name}: its sha256 is {digest}, the release's is {expected} "
            f"({RELEASE_CHECKSUMS.name}); the copy is corrupt or was modified"
        )
    return digest


def verify_release_file(path: str | Path, *, allow_unlisted: bool = False) -> str:
    """The sha256 of ``path``, checked against ``references/atla_release.sha256``.

    A file is *listed* when its last two path components (``<PPO|SAPPO>/<file name>``, e.g.
    ``PPO/attack-ppo-hopper.model``, taken from the path as given, made absolute) name an entry of
    the list: then its hash must match. Any other file is refused unless ``allow_unlisted``.

    Raises:
        CheckpointError: the file is missing, too large, listed with another hash, or unlisted
            without ``allow_unlisted``; the message names the file, the expected and the actual hash.
    """
    path = Path(path)
    return _check_release(path, read_checkpoint_bytes(path), allow_unlisted)


# ---------------------------------------------------------------------------------------------
# Networks
# ---------------------------------------------------------------------------------------------


class AtlaMLP(nn.Module):
    """Their PPO policy network's mean: ``affine_layers`` with tanh, then the linear ``final_mean``.

    ``log_stdev`` is kept so their state dict loads strictly, but unused: victims act on the mean,
    and the adversary's perturbation is a function of its mean only. tanh is their default
    activation and is not recorded in the checkpoint.
    """

    def __init__(self, in_dim: int, out_dim: int, hidden: tuple[int, ...] = HIDDEN_SIZES):
        super().__init__()
        sizes = (in_dim, *hidden)
        self.affine_layers = nn.ModuleList(nn.Linear(a, b) for a, b in itertools.pairwise(sizes))
        self.final_mean = nn.Linear(sizes[-1], out_dim)
        self.log_stdev = nn.Parameter(torch.zeros(out_dim))
        self.in_dim, self.out_dim = in_dim, out_dim

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for layer in self.affine_layers:
            x = torch.tanh(layer(x))
        return self.final_mean(x)

    @classmethod
    def from_state_dict(cls, state: Any, where: str) -> AtlaMLP:
        """Build from one of their policy state dicts; ``where`` names it in errors."""
        if not isinstance(state, Mapping) or not all(isinstance(v, torch.Tensor) for v in state.values()):
            raise CheckpointError(
                f"{where} is not a state dict of tensors (got {clip_text(type(state).__name__)})"
            )
        hidden: list[int] = []
        in_dim = None
        try:
            while f"affine_layers.{len(hidden)}.weight" in state:
                w = state[f"affine_layers.{len(hidden)}.weight"]
                if in_dim is None:
                    in_dim = int(w.shape[1])
                hidden.append(int(w.shape[0]))
            if in_dim is None:
                raise KeyError("affine_layers.0.weight")
            out_dim = int(state["final_mean.weight"].shape[0])
            net = cls(in_dim, out_dim, tuple(hidden))
            net.load_state_dict({k: v.float() for k, v in state.items()}, strict=True)
        except (KeyError, IndexError, RuntimeError) as err:
            raise CheckpointError(
                f"{where} is not an ATLA PPO policy (affine_layers.*, final_mean, log_stdev): "
                + describe_error(err)
            ) from None
        return net.eval()


# ---------------------------------------------------------------------------------------------
# Checkpoints
# ---------------------------------------------------------------------------------------------


def read_atla_checkpoint(path: str | Path, *, allow_unlisted: bool = True) -> dict[str, Any]:
    """The top-level dict of an ATLA PPO checkpoint, read safely; at least ``policy_model``, ``envs``.

    The bytes read are first checked as by :func:`verify_release_file`: a file named like a
    released one (``.../PPO/attack-ppo-hopper.model``) must be that file byte for byte; any other
    (a synthetic checkpoint, another run of their code) is read unless ``allow_unlisted=False``.
    """
    path = Path(path)
    data = read_checkpoint_bytes(path)
    _check_release(path, data, allow_unlisted)
    ckpt = load_checkpoint_bytes(data, path)
    if not isinstance(ckpt, dict) or "policy_model" not in ckpt or "envs" not in ckpt:
        if isinstance(ckpt, dict):
            keys = sorted(map(short_repr, ckpt))
            found = "[" + ", ".join(keys[:20]) + (f", … ({len(keys)} keys)]" if len(keys) > 20 else "]")
        else:
            found = clip_text(type(ckpt).__name__)
        raise CheckpointError(
            f"{path} is not an ATLA PPO checkpoint (needs policy_model and envs, found {found})"
        )
    return ckpt


def atla_normalizer(envs: Any, where: str) -> ObsNormalizer:
    """The observation normalizer of their ``envs`` entry: the (first) env's ``state_filter``.

    Their ``ZFilter`` computes ``clip((o − μ) / (σ + 1e-8), −clip, clip)`` from a ``RunningStat``
    with ``μ = _M`` and ``σ² = _S / (_n − 1)`` (``_M²`` if ``_n = 1``, as their code has it).
    """
    env = envs[0] if isinstance(envs, list | tuple) and envs else envs
    zfilter = getattr(env, "state_filter", None) if isinstance(env, ForeignObject) else None
    rs = getattr(zfilter, "rs", None) if isinstance(zfilter, ForeignObject) else None
    if not isinstance(rs, ForeignObject):
        raise CheckpointError(f"{where}: envs holds no state_filter with a running statistic (rs)")
    try:
        n, mean, s = int(rs._n), np.asarray(rs._M, dtype=np.float64), np.asarray(rs._S, dtype=np.float64)
    except (AttributeError, TypeError, ValueError) as err:
        raise CheckpointError(
            f"{where}: the state filter's running statistic is unreadable: {describe_error(err)}"
        ) from None
    if n < 1 or mean.ndim != 1 or s.shape != mean.shape:
        raise CheckpointError(f"{where}: bad running statistic (_n={n}, _M {mean.shape}, _S {s.shape})")
    prev = zfilter.foreign_dict().get("prev_filter")
    # A chain of filters (e.g. a reward or clip filter before this one) is not one affine map.
    if prev is not None and getattr(prev, "foreign_name", None) != "Identity":
        raise CheckpointError(
            f"{where}: the state filter is chained after {short_repr(prev)}, which is not supported"
        )
    d = zfilter.foreign_dict()
    if not (d.get("center", True) and d.get("scale", True)):
        raise CheckpointError(f"{where}: only centring and scaling state filters are supported")
    clip = d.get("clip")
    std = np.sqrt(s / (n - 1)) if n > 1 else np.abs(mean)
    return ObsNormalizer(mean=mean, scale=std + ZFILTER_EPSILON, clip=float(clip) if clip else float("inf"))


def _check_fits(dim: int, task: str, obs_dim: int, where: str) -> None:
    if dim == obs_dim:
        return
    if task.startswith("Ant") and dim == ANT_RELEASE_OBS_DIM:
        raise CheckpointError(
            f"{where}: the released Ant checkpoints have {ANT_RELEASE_OBS_DIM}-dim observations "
            f"(contact forces from MuJoCo 1.5), but {task} has {obs_dim}; they cannot be evaluated on it"
        )
    raise CheckpointError(
        f"{where}: the checkpoint expects observations of size {dim}, {task} gives {obs_dim}"
    )


def _victim_from(ckpt: dict[str, Any], path: Path, task: str) -> Victim:
    env = make_env(task)
    try:
        obs_dim, space = int(env.observation_space.shape[0]), env.action_space
    finally:
        env.close()
    actor = AtlaMLP.from_state_dict(ckpt["policy_model"], f"{path}: policy_model")
    normalizer = atla_normalizer(ckpt["envs"], str(path))
    if normalizer.mean.shape[0] != actor.in_dim:
        raise CheckpointError(
            f"{path}: the normalizer has size {normalizer.mean.shape[0]}, the policy input {actor.in_dim}"
        )
    _check_fits(actor.in_dim, task, obs_dim, str(path))
    if actor.out_dim != space.shape[0]:
        raise CheckpointError(
            f"{path}: the policy outputs {actor.out_dim} actions, {task} takes {space.shape[0]}"
        )
    return Victim(normalizer, actor, space.low, space.high)


def load_atla_victim(path: str | Path, task: str, *, allow_unlisted: bool = True) -> Victim:
    """A released ATLA PPO victim (``model-ppo-*.model``) as a :class:`Victim` of ``task``.

    The action is the policy mean, clipped to the task's action box; observations are normalized
    with the checkpoint's frozen state filter. A released file is checked against its sha256,
    and an unlisted one refused if ``allow_unlisted`` is false (:func:`read_atla_checkpoint`).

    Raises:
        CheckpointError: the file is missing, unreadable, unsafe, over a
            :mod:`ssmdp.untrusted_pickle` ``MAX_*`` limit, not the
            released file its name says, not an ATLA PPO checkpoint, or does not fit ``task``.
    """
    path = Path(path)
    return _victim_from(read_atla_checkpoint(path, allow_unlisted=allow_unlisted), path, task)


def load_atla_attack(
    path: str | Path, task: str, epsilon: float, *, allow_unlisted: bool = True
) -> tuple[Victim, OptimalAttack]:
    """A released ATLA attack (``attack-ppo-*.model``): the victim it was trained against, and it.

    The victim is the one embedded in the attack file (its ``policy_model`` and ``envs``), which
    need not be the separately released ``model-ppo-*`` victim.

    Raises:
        CheckpointError: as :func:`load_atla_victim`; also if the file has no
            ``adversary_policy_model`` or ``epsilon`` is not positive.
    """
    path = Path(path)
    if not np.isfinite(epsilon) or epsilon <= 0:
        raise CheckpointError(f"{path}: epsilon must be a positive number, got {epsilon}")
    ckpt = read_atla_checkpoint(path, allow_unlisted=allow_unlisted)
    if "adversary_policy_model" not in ckpt:
        raise CheckpointError(
            f"{path} is a victim checkpoint, not an ATLA attack (no adversary_policy_model)"
        )
    victim = _victim_from(ckpt, path, task)
    network = AtlaMLP.from_state_dict(ckpt["adversary_policy_model"], f"{path}: adversary_policy_model")
    if (network.in_dim, network.out_dim) != (victim.obs_dim, victim.obs_dim):
        raise CheckpointError(
            f"{path}: the adversary maps {network.in_dim} → {network.out_dim}, "
            f"the victim observes {victim.obs_dim}"
        )
    # Their attack is δ = ε · hardtanh(mean): exactly the project's OptimalAttack over their network.
    return victim, OptimalAttack(network, epsilon, network.in_dim)
