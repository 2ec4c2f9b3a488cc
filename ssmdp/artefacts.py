"""The layout of an artefact directory, and reading it without executing anything from it.

Every stage's artefact directory (``data/<task>/{victim,adversary,sarsa,gate}/``) holds its files
and a ``manifest.json``, written last by the stage that made it::

    {
      "kind": "victim" | "adversary" | "sarsa" | "gate",
      "format": 1,
      "task": "Hopper-v5",
      "obs_dim": 11, "act_dim": 3,          # the task's (the victim's) sizes, for every kind
      "files": {"model.zip": "<sha256>", "normalizer.npz": "<sha256>"},
      "policy": {                            # SB3 policies (victim, adversary, gate) only
        "net_arch": {"pi": [64, 64], "vf": [64, 64]}, "activation": "tanh", "log_std_init": 0.0,
        "observation_shape": [11], "action": "box" | "discrete2", "action_shape": [3] | []
      },
      "victim_sha256": "...",               # adversary, sarsa, gate: victim_fingerprint() of their victim
      "adversary_sha256": "...",            # gate: the sha256 of its adversary's model.zip
      "epsilon": 0.075,                     # adversary, gate
      "show_delta": true                    # gate
    }

Loaders read the manifest first, then every file's bytes once, and parse only bytes whose sha256
is the one the manifest lists: a directory caught between two writes (a stage killed after
renaming ``model.zip`` but before the manifest), a file from another run, or a tampered file is
refused, never silently paired with the rest.

Nothing is unpickled: the normalizer is an ``.npz`` of plain arrays read with
``allow_pickle=False``; SB3's ``model.zip`` is written by SB3's own ``save`` (training resumes from
it), but only its ``policy.pth`` (a state dict, read with ``torch.load(weights_only=True)``) is
read back, into a policy built here from the manifest — SB3's cloudpickled ``data`` entry is never
touched.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import zipfile
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ssmdp.io import atomic_save, write_json
from ssmdp.layout import MANIFEST_FILE, MODEL_FILE, NORMALIZER_FILE

#: The entry of SB3's ``model.zip`` holding the policy's state dict (``BaseAlgorithm.save``).
POLICY_ENTRY = "policy.pth"

FORMAT = 1
KINDS = ("victim", "adversary", "sarsa", "gate")
#: The victim's files whose content is its identity (:func:`victim_fingerprint`).
VICTIM_FILES = (MODEL_FILE, NORMALIZER_FILE)
NORMALIZER_KEYS = ("mean", "var", "clip_obs", "epsilon")
#: A fixed timestamp for the entries of normalizer.npz, so equal statistics give equal bytes.
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)
#: A bound on the unpacked size of ``policy.pth`` (ours are well under a MB): no zip bomb.
MAX_POLICY_BYTES = 1 << 30
#: The activations a manifest may name (``policy.activation``), and the torch modules they are.
ACTIVATIONS: dict[str, type[torch.nn.Module]] = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}


class CheckpointError(ValueError):
    """A checkpoint is missing, corrupt, or does not fit the task."""


# --- hashes ---------------------------------------------------------------------------------------


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def sha256_file(path: str | Path) -> str:
    """The sha256 of a file's content (hex)."""
    path = Path(path)
    try:
        return sha256_bytes(path.read_bytes())
    except OSError as err:
        raise CheckpointError(f"cannot read {path}: {err}") from None


def _combine_victim_hashes(hashes: Mapping[str, str]) -> str:
    h = hashlib.sha256()
    for name in VICTIM_FILES:
        h.update(f"{name} {hashes[name]}\n".encode())
    return h.hexdigest()


def victim_fingerprint(victim_dir: str | Path) -> str:
    """The victim's identity: a sha256 over the content of its ``model.zip`` and ``normalizer.npz``.

    The manifest is left out, so the fingerprint names the policy and its normalizer, whatever was
    written about them.
    """
    victim_dir = Path(victim_dir)
    for name in VICTIM_FILES:
        if not (victim_dir / name).is_file():
            raise CheckpointError(f"victim checkpoint missing: {victim_dir / name}")
    return _combine_victim_hashes({name: sha256_file(victim_dir / name) for name in VICTIM_FILES})


def fingerprint_of_manifest(manifest: Mapping[str, Any]) -> str:
    """:func:`victim_fingerprint` from a (verified) victim manifest's ``files``."""
    return _combine_victim_hashes(manifest["files"])


def victim_identity(victim: Any, what: str) -> tuple[str, str]:
    """``victim``'s task and fingerprint (set by ``Victim.load``), which an artefact made against it names."""
    if not hasattr(victim, "obs_dim") or isinstance(victim, int):
        raise TypeError(f"the {what} is loaded for a Victim (not its obs_dim), got {victim!r}")
    task, fingerprint = getattr(victim, "task", None), getattr(victim, "fingerprint", None)
    if not isinstance(task, str) or not isinstance(fingerprint, str):
        raise CheckpointError(
            f"the {what} must be loaded for a victim loaded from its artefact (Victim.load), whose task and "
            f"fingerprint it is checked against; got {type(victim).__name__} with task={task!r}, "
            f"fingerprint={fingerprint!r}"
        )
    return task, fingerprint


# --- manifests ------------------------------------------------------------------------------------


def policy_spec(policy: torch.nn.Module) -> dict:
    """What :func:`load_ppo_policy` needs to rebuild an SB3 ``ActorCriticPolicy``, read off it."""
    from gymnasium import spaces

    names = {cls: name for name, cls in ACTIVATIONS.items()}
    if policy.activation_fn not in names:
        raise ValueError(f"activation {policy.activation_fn} has no name in ssmdp.artefacts.ACTIVATIONS")
    if getattr(policy, "use_sde", False) or getattr(policy, "squash_output", False):
        raise ValueError("policies with gSDE or squashed outputs are not part of the artefact format")
    if not getattr(policy, "share_features_extractor", True):
        raise ValueError("the artefact format assumes SB3's shared features extractor")
    arch = policy.net_arch
    if isinstance(arch, list):
        arch = {"pi": arch, "vf": arch}
    space = policy.action_space
    if isinstance(space, spaces.Box) and len(space.shape) == 1:
        action, action_shape = "box", [int(space.shape[0])]
    elif isinstance(space, spaces.Discrete) and int(space.n) == 2:
        action, action_shape = "discrete2", []
    else:
        raise ValueError(f"action space {space} is not part of the artefact format")
    return {
        "net_arch": {"pi": [int(h) for h in arch["pi"]], "vf": [int(h) for h in arch["vf"]]},
        "activation": names[policy.activation_fn],
        "log_std_init": float(policy.log_std_init),
        "observation_shape": [int(d) for d in policy.observation_space.shape],
        "action": action,
        "action_shape": action_shape,
    }


def write_manifest(
    directory: str | Path,
    kind: str,
    task: str,
    obs_dim: int,
    act_dim: int,
    files: Iterable[str],
    policy: torch.nn.Module | Mapping[str, Any] | None = None,
    **fields: Any,
) -> dict:
    """Write ``directory/manifest.json`` atomically, listing the sha256 of ``files`` (in ``directory``).

    Call it *after* the files are in place: until then, the old manifest (if any) no longer matches
    them and every loader refuses the directory.

    Args:
        policy: an SB3 policy (its :func:`policy_spec` is stored) or an already made spec.
        fields: the kind's provenance (``victim_sha256``, ``adversary_sha256``, ``epsilon``,
            ``show_delta``).
    """
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    directory = Path(directory)
    manifest: dict[str, Any] = {
        "kind": kind,
        "format": FORMAT,
        "task": task,
        "obs_dim": int(obs_dim),
        "act_dim": int(act_dim),
        "files": {name: sha256_file(directory / name) for name in files},
    }
    if policy is not None:
        manifest["policy"] = dict(policy) if isinstance(policy, Mapping) else policy_spec(policy)
    manifest.update(fields)
    write_json(directory / MANIFEST_FILE, manifest)
    return manifest


def save_sb3_artefact(model: Any, directory: str | Path, kind: str, victim: Any, **fields: Any) -> dict:
    """Write an SB3 model's artefact: ``model.zip`` (SB3's save), then its ``manifest.json`` naming
    ``victim``'s task and fingerprint and ``fields`` (:func:`write_manifest`). Returns the manifest."""
    task, fingerprint = victim_identity(victim, kind)
    directory = Path(directory)
    atomic_save(directory / MODEL_FILE, model.save)
    return write_manifest(
        directory,
        kind,
        task,
        victim.obs_dim,
        victim.act_dim,
        [MODEL_FILE],
        policy=model.policy,
        victim_sha256=fingerprint,
        **fields,
    )


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _int_list(v: Any) -> bool:
    return isinstance(v, list) and all(_is_int(i) and i > 0 for i in v)


def _check_policy_section(path: Path, spec: Any) -> None:
    ok = (
        isinstance(spec, dict)
        and isinstance(spec.get("net_arch"), dict)
        and set(spec["net_arch"]) == {"pi", "vf"}
        and all(_int_list(spec["net_arch"][k]) for k in ("pi", "vf"))
        and spec.get("activation") in ACTIVATIONS
        and isinstance(spec.get("log_std_init"), int | float)
        and not isinstance(spec.get("log_std_init"), bool)
        and _int_list(spec.get("observation_shape"))
        and len(spec["observation_shape"]) == 1
        and (
            (
                spec.get("action") == "box"
                and _int_list(spec.get("action_shape"))
                and len(spec["action_shape"]) == 1
            )
            or (spec.get("action") == "discrete2" and spec.get("action_shape") == [])
        )
    )
    if not ok:
        raise CheckpointError(f"{path}: its policy section is malformed: {spec!r}")


def read_manifest(directory: str | Path, kind: str, task: str | None = None) -> dict:
    """Read and check ``directory/manifest.json``: its kind, format and (if given) task.

    The files it lists are checked as they are read (:func:`read_verified`).
    """
    path = Path(directory) / MANIFEST_FILE
    if not path.is_file():
        old = (
            " (the directory predates manifests: it holds a vecnormalize.pkl)"
            if (path.parent / "vecnormalize.pkl").is_file()
            else " (not written, or the stage that writes it did not finish)"
        )
        raise CheckpointError(f"{kind} checkpoint missing: {path}{old}")
    try:
        manifest = json.loads(path.read_bytes())
    except (OSError, ValueError) as err:
        raise CheckpointError(f"{path} is not a readable manifest: {err}") from None
    if not isinstance(manifest, dict):
        raise CheckpointError(f"{path} is not a manifest: it holds a {type(manifest).__name__}")
    expect(path, "kind", manifest.get("kind"), kind)
    expect(path, "format", manifest.get("format"), FORMAT)
    if task is not None:
        expect(path, "task", manifest.get("task"), task)
    files = manifest.get("files")
    shape_ok = (
        isinstance(manifest.get("task"), str)
        and _is_int(manifest.get("obs_dim"))
        and _is_int(manifest.get("act_dim"))
        and isinstance(files, dict)
        and all(isinstance(k, str) and isinstance(v, str) for k, v in files.items())
    )
    if not shape_ok:
        raise CheckpointError(f"{path}: task, obs_dim, act_dim and files are missing or of the wrong type")
    if "policy" in manifest:
        _check_policy_section(path, manifest["policy"])
    return manifest


def expect(path: str | Path, field: str, found: Any, wanted: Any) -> None:
    """Refuse an artefact whose ``field`` is ``found`` where the caller needs ``wanted``."""
    if isinstance(wanted, float) and isinstance(found, int | float) and not isinstance(found, bool):
        same = math.isclose(found, wanted, rel_tol=1e-9, abs_tol=0.0)
    else:
        same = type(found) is type(wanted) and found == wanted
    if not same:
        raise CheckpointError(f"{path}: {field} is {found!r}, expected {wanted!r}")


def read_file(path: Path, missing: str) -> bytes:
    """The bytes of ``path``; a :class:`CheckpointError` saying ``missing`` if it is no file, or why it
    cannot be read."""
    if not path.is_file():
        raise CheckpointError(missing)
    try:
        return path.read_bytes()
    except OSError as err:
        raise CheckpointError(f"cannot read {path}: {err}") from None


def read_verified(directory: str | Path, manifest: Mapping[str, Any], name: str) -> bytes:
    """The bytes of ``directory/name``, if their sha256 is the one the manifest lists."""
    directory = Path(directory)
    path = directory / name
    listed = manifest["files"].get(name)
    if listed is None:
        raise CheckpointError(f"{directory / MANIFEST_FILE} does not list {name}")
    data = read_file(path, f"{manifest['kind']} checkpoint missing: {path}")
    if sha256_bytes(data) != listed:
        raise CheckpointError(
            f"{path}: incomplete or mismatched artefact: its sha256 is not the one "
            f"{directory / MANIFEST_FILE} lists (a run was interrupted, or the file was replaced)"
        )
    return data


# --- the normalizer -------------------------------------------------------------------------------


def save_normalizer(
    path: str | Path, mean: np.ndarray, var: np.ndarray, clip_obs: float, epsilon: float
) -> Path:
    """Write the frozen normalizer as an ``.npz`` of plain arrays, atomically and byte-reproducibly."""
    arrays = {
        "mean": np.array(mean, dtype=np.float64),
        "var": np.array(var, dtype=np.float64),
        "clip_obs": np.array(float(clip_obs), dtype=np.float64),
        "epsilon": np.array(float(epsilon), dtype=np.float64),
    }
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_STORED) as archive:
        for name, array in arrays.items():
            with archive.open(zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_DATE), "w") as f:
                np.lib.format.write_array(f, array, allow_pickle=False)
    return atomic_save(path, lambda p: p.write_bytes(buffer.getvalue()))


def parse_normalizer(data: bytes, path: str | Path, obs_dim: int) -> dict[str, Any]:
    """``mean``, ``var`` (``(obs_dim,)`` float64 arrays), ``clip_obs`` and ``epsilon`` (floats)."""
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            if sorted(npz.files) != sorted(NORMALIZER_KEYS):
                raise CheckpointError(
                    f"{path}: a normalizer holds {', '.join(NORMALIZER_KEYS)}, found {', '.join(npz.files)}"
                )
            arrays = {k: npz[k] for k in NORMALIZER_KEYS}
    except CheckpointError:
        raise
    except Exception as err:  # whatever a damaged file makes numpy raise
        raise CheckpointError(f"{path} is not a readable normalizer: {type(err).__name__}: {err}") from None
    if any(a.dtype.kind != "f" for a in arrays.values()):
        raise CheckpointError(f"{path}: the normalizer's arrays must be floating point")
    mean, var = arrays["mean"].astype(np.float64), arrays["var"].astype(np.float64)
    if mean.shape != (obs_dim,) or var.shape != (obs_dim,):
        raise CheckpointError(
            f"{path}: the normalizer's mean and var have shapes {mean.shape}, {var.shape}, "
            f"expected ({obs_dim},)"
        )
    if arrays["clip_obs"].shape != () or arrays["epsilon"].shape != ():
        raise CheckpointError(f"{path}: clip_obs and epsilon must be scalars")
    clip_obs, epsilon = float(arrays["clip_obs"]), float(arrays["epsilon"])
    if not (np.isfinite(mean).all() and np.isfinite(var).all() and (var >= 0).all()):
        raise CheckpointError(f"{path}: the normalizer's mean and var must be finite, var ≥ 0")
    if not (math.isfinite(clip_obs) and clip_obs > 0 and math.isfinite(epsilon) and epsilon >= 0):
        raise CheckpointError(f"{path}: clip_obs must be > 0 and epsilon ≥ 0, got {clip_obs}, {epsilon}")
    if not (var + epsilon > 0).all():
        raise CheckpointError(f"{path}: var + epsilon must be > 0 for every coordinate")
    return {"mean": mean, "var": var, "clip_obs": clip_obs, "epsilon": epsilon}


# --- SB3 policies ---------------------------------------------------------------------------------


def load_ppo_policy(path: str | Path, manifest: Mapping[str, Any], what: str) -> torch.nn.Module:
    """The SB3 ``ActorCriticPolicy`` in ``path`` (an SB3 ``model.zip``), without deserializing code.

    Only the zip's ``policy.pth`` is read — with ``torch.load(weights_only=True)``, from bytes whose
    sha256 the (already read) ``manifest`` lists — into a policy built from the manifest's ``policy``
    section, ``strict``: every weight present, none extra, every shape right.

    Args:
        path: the ``model.zip``; its directory holds ``manifest``.
        manifest: from :func:`read_manifest`.
        what: what the policy is ("victim", "adversary", "gate"), for the messages.
    """
    from gymnasium import spaces
    from stable_baselines3.common.policies import ActorCriticPolicy

    path = Path(path)
    spec = manifest.get("policy")
    if spec is None:
        raise CheckpointError(
            f"{path.parent / MANIFEST_FILE}: no policy section for the {what}'s {path.name}"
        )
    data = read_verified(path.parent, manifest, path.name)
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as archive:
            size = archive.getinfo(POLICY_ENTRY).file_size
            if size > MAX_POLICY_BYTES:
                raise ValueError(f"{POLICY_ENTRY} claims {size} bytes, more than {MAX_POLICY_BYTES}")
            weights = archive.read(POLICY_ENTRY)
        state = torch.load(io.BytesIO(weights), map_location="cpu", weights_only=True)
    except Exception as err:  # BadZipFile, KeyError, zlib.error, UnpicklingError, EOFError, ...
        raise CheckpointError(
            f"{path} is not a readable SB3 PPO checkpoint ({what}): {type(err).__name__}: {err}"
        ) from None
    if not isinstance(state, dict) or not all(
        isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in state.items()
    ):
        raise CheckpointError(f"{path}: its {POLICY_ENTRY} is not a state dict of tensors")

    obs_space = spaces.Box(-np.inf, np.inf, shape=tuple(spec["observation_shape"]), dtype=np.float32)
    if spec["action"] == "box":
        act_space: spaces.Space = spaces.Box(-1.0, 1.0, shape=tuple(spec["action_shape"]), dtype=np.float32)
    else:
        act_space = spaces.Discrete(2)
    # Building the policy draws initial weights; fork the RNG so that loading leaves it untouched.
    with torch.random.fork_rng(devices=[]):
        policy = ActorCriticPolicy(
            obs_space,
            act_space,
            lr_schedule=lambda _: 0.0,
            net_arch=dict(pi=list(spec["net_arch"]["pi"]), vf=list(spec["net_arch"]["vf"])),
            activation_fn=ACTIVATIONS[spec["activation"]],
            log_std_init=float(spec["log_std_init"]),
            ortho_init=False,
        )
    try:
        policy.load_state_dict(state, strict=True)
    except (RuntimeError, ValueError, TypeError) as err:
        raise CheckpointError(
            f"{path}: the {what}'s weights do not fit the policy its manifest describes: {err}"
        ) from None
    return policy.eval()


def model_path(path: str | Path) -> Path:
    """``path`` itself if it names a file, else ``path/model.zip``."""
    path = Path(path)
    return path / MODEL_FILE if path.is_dir() else path
