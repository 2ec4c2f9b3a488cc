"""Zhang et al. (2021)'s released PPO victims and ATLA adversaries, read without running their code.

Their checkpoints (``ATLA_robust_RL``, ``model-ppo-*.model`` and ``attack-ppo-*.model``) are
``torch.save`` pickles that reference their own code base (``policy_gradients.*``) and old ``gym``
classes. Unpickling them normally would import, and run, whatever those names resolve to. Here
they go through :class:`SafeUnpickler`: tensors, numpy arrays and plain containers are rebuilt,
every other global becomes an inert :class:`ForeignObject` record of the state it was given, and
known-dangerous globals (``os.system``, ``builtins.exec``, ``subprocess``, …) are refused outright::

    victim = load_atla_victim(".../model-ppo-hopper.model", "Hopper-v5")
    victim, adversary = load_atla_attack(".../attack-ppo-hopper.model", "Hopper-v5", epsilon=0.075)
"""

from __future__ import annotations

import _compat_pickle
import codecs
import collections
import io
import itertools
import pickle
import types
import zipfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
from torch import nn

from ssmdp.attacks import OptimalAttack
from ssmdp.envs import make_env
from ssmdp.victim import CheckpointError, ObsNormalizer, Victim

# Their code base's ZFilter: x = clip((o − μ) / (σ + 1e-8), −10, 10).
ZFILTER_EPSILON = 1e-8
ZFILTER_CLIP = 10.0

HIDDEN_SIZES = (64, 64)

# Released Ant files observe 111 dims: MuJoCo 1.5 filled the 84 contact-force entries that
# gymnasium's Ant-v5 (105 dims) partly drops, so no truncation maps one onto the other faithfully.
ANT_RELEASE_OBS_DIM = 111


# ---------------------------------------------------------------------------------------------
# The restricted unpickler
# ---------------------------------------------------------------------------------------------


class ForeignObject:
    """An inert record of an object whose class belongs to a code base we do not run.

    Subclasses are made on the fly by :class:`SafeUnpickler`, one per foreign global, with the
    global's ``foreign_module`` and ``foreign_name``. Constructing one only stores the arguments;
    its pickled state is kept in ``foreign_state`` and its ``__dict__`` part (if any) is readable
    as attributes, so ``env.state_filter.rs._n`` works as on the original object.
    """

    foreign_module: str = "?"
    foreign_name: str = "?"

    def __init__(self, *args: Any, **kwargs: Any):
        self.foreign_args = args
        self.foreign_kwargs = kwargs
        self.foreign_state: Any = None

    @classmethod
    def _from_newobj(cls, args: tuple, kwargs: Mapping[str, Any] | None = None) -> ForeignObject:
        obj = object.__new__(cls)
        ForeignObject.__init__(obj, *args, **(kwargs or {}))
        return obj

    def __setstate__(self, state: Any) -> None:
        self.foreign_state = state

    def foreign_dict(self) -> dict[str, Any]:
        """The instance-dict part of the pickled state (``{}`` if there is none)."""
        state = self.foreign_state
        if isinstance(state, tuple) and len(state) == 2 and isinstance(state[0], dict | None):
            state = state[0]
        return state if isinstance(state, dict) else {}

    def __getattr__(self, name: str) -> Any:
        # Dunder lookups (copy, pickle, numpy protocols) must fail normally, not find state keys.
        if name.startswith("__") or name.startswith("foreign_"):
            raise AttributeError(name)
        d = self.foreign_dict()
        if name in d:
            return d[name]
        raise AttributeError(f"{self.foreign_module}.{self.foreign_name} record has no attribute {name!r}")

    def __repr__(self) -> str:
        return f"<ForeignObject {self.foreign_module}.{self.foreign_name}>"


def _latin1_encode(text: str, encoding: str = "utf-8") -> bytes:
    # Protocol-2 pickles written by Python 3 store bytes as _codecs.encode(str, "latin1").
    if not isinstance(text, str) or codecs.lookup(encoding).name not in ("iso8859-1", "utf-8"):
        raise CheckpointError(f"refusing _codecs.encode({type(text).__name__}, {encoding!r})")
    return codecs.encode(text, encoding)


def _safe_dtype(*args: Any) -> np.dtype:
    dtype = np.dtype(*args)
    # Object arrays would let the pickle smuggle arbitrary Python objects into numpy.
    if dtype.hasobject:
        raise CheckpointError("refusing a numpy object dtype")
    return dtype


def _reconstructor(cls: Any, base: Any, state: Any) -> Any:
    # copyreg._reconstructor (protocol < 2 objects): only ever for records, never a real class.
    if isinstance(cls, type) and issubclass(cls, ForeignObject):
        return cls._from_newobj(())
    raise CheckpointError(f"refusing copyreg._reconstructor for {cls!r}")


def _numpy_multiarray(name: str) -> Any:
    core = getattr(np, "_core", None) or np.core
    return getattr(core.multiarray, name)


# Exactly the callables and types a torch/numpy weight file needs; looked up lazily in case a
# name is missing from this torch or numpy version.
_ALLOWED_GLOBALS: dict[tuple[str, str], Callable[[], Any]] = {
    ("torch._utils", "_rebuild_tensor_v2"): lambda: torch._utils._rebuild_tensor_v2,
    ("torch._utils", "_rebuild_tensor"): lambda: torch._utils._rebuild_tensor,
    ("torch._utils", "_rebuild_parameter"): lambda: torch._utils._rebuild_parameter,
    ("torch", "Size"): lambda: torch.Size,
    ("collections", "OrderedDict"): lambda: collections.OrderedDict,
    ("numpy.core.multiarray", "_reconstruct"): lambda: _numpy_multiarray("_reconstruct"),
    ("numpy._core.multiarray", "_reconstruct"): lambda: _numpy_multiarray("_reconstruct"),
    ("numpy.core.multiarray", "scalar"): lambda: _numpy_multiarray("scalar"),
    ("numpy._core.multiarray", "scalar"): lambda: _numpy_multiarray("scalar"),
    ("numpy", "ndarray"): lambda: np.ndarray,
    ("numpy", "dtype"): lambda: _safe_dtype,
    ("_codecs", "encode"): lambda: _latin1_encode,
    ("copyreg", "_reconstructor"): lambda: _reconstructor,
    **{
        ("builtins", name): (lambda t=t: t)
        for name, t in {
            "dict": dict, "list": list, "tuple": tuple, "set": set, "frozenset": frozenset,
            "bytearray": bytearray, "bytes": bytes, "str": str, "int": int, "float": float,
            "complex": complex, "bool": bool, "slice": slice,
        }.items()
    },
}  # fmt: skip

# Globals whose mere presence means the file is not a weight file but an exploit: fail loudly
# rather than record them. (Everything not allowed above is inert anyway; this is for the message.)
_REFUSED_MODULES = frozenset(
    {
        "os", "posix", "nt", "subprocess", "sys", "builtins", "__builtin__", "shutil", "socket",
        "importlib", "pickle", "_pickle", "marshal", "runpy", "code", "codeop", "ctypes", "types",
        "operator", "functools", "io", "_io", "pty", "platform", "webbrowser", "multiprocessing",
        "signal", "threading", "asyncio", "inspect", "pdb", "timeit", "_posixsubprocess", "copyreg",
        "copy_reg", "_codecs", "codecs", "urllib", "http", "ssl", "tempfile",
        "pathlib", "glob", "zipimport", "pkgutil", "site", "gc", "weakref", "dill", "cloudpickle",
    }
)  # fmt: skip


def _is_storage_type(module: str, name: str) -> bool:
    return module == "torch" and name.endswith("Storage") and name.isidentifier()


class SafeUnpickler(pickle._Unpickler):
    """A pickle reader that never imports a module nor calls anything outside a short whitelist.

    ``find_class`` returns a whitelisted tensor/array/container builder, a fresh
    :class:`ForeignObject` subclass for unknown globals, or raises :class:`CheckpointError` for
    globals of system modules. The opcodes that call or mutate objects (REDUCE, NEWOBJ, BUILD, …)
    re-check their target, so a payload cannot reach a callable by any other route.

    It is the pure-Python unpickler (``pickle._Unpickler``) because its opcode table can be
    overridden; the checkpoints are small enough that speed does not matter.
    """

    dispatch: ClassVar[dict] = dict(pickle._Unpickler.dispatch)

    def __init__(self, file: Any, **kwargs: Any):
        super().__init__(file, **kwargs)
        self._foreign_classes: dict[tuple[str, str], type[ForeignObject]] = {}
        self._allowed_ids: set[int] = set()

    # -- globals -----------------------------------------------------------------------------

    def find_class(self, module: str, name: str) -> Any:
        if not isinstance(module, str) or not isinstance(name, str):
            raise CheckpointError(f"malformed global {module!r}.{name!r}")
        if self.proto < 3 and self.fix_imports:
            # Python-2 names (__builtin__, copy_reg) as pickle itself would map them.
            if (module, name) in _compat_pickle.NAME_MAPPING:
                module, name = _compat_pickle.NAME_MAPPING[(module, name)]
            elif module in _compat_pickle.IMPORT_MAPPING:
                module = _compat_pickle.IMPORT_MAPPING[module]
        key = (module, name)
        if key in _ALLOWED_GLOBALS:
            obj = _ALLOWED_GLOBALS[key]()
        elif _is_storage_type(module, name):
            obj = torch.serialization.StorageType(name)
        elif module.split(".")[0] in _REFUSED_MODULES:
            raise CheckpointError(f"refusing to load global {module}.{name} (not a tensor/array/container)")
        else:
            return self._foreign_class(module, name)
        self._allowed_ids.add(id(obj))
        return obj

    def _foreign_class(self, module: str, name: str) -> type[ForeignObject]:
        key = (module, name)
        if key not in self._foreign_classes:
            cls = type(name, (ForeignObject,), {"foreign_module": module, "foreign_name": name})
            cls.__module__ = "ssmdp.atla.foreign"
            self._foreign_classes[key] = cls
        return self._foreign_classes[key]

    def _is_foreign_class(self, obj: Any) -> bool:
        return isinstance(obj, type) and obj in self._foreign_classes.values()

    def _check_callable(self, func: Any, opcode: str) -> None:
        if self._is_foreign_class(func) or id(func) in self._allowed_ids:
            return
        raise CheckpointError(
            f"refusing {opcode} on {func!r}, which the checkpoint did not get from the whitelist"
        )

    # -- opcodes that call or mutate ----------------------------------------------------------

    def load_reduce(self) -> None:
        stack = self.stack
        args = stack.pop()
        func = stack[-1]
        self._check_callable(func, "REDUCE")
        if not isinstance(args, tuple):
            raise CheckpointError("REDUCE arguments are not a tuple")
        if self._is_foreign_class(func):
            stack[-1] = func._from_newobj(args)
        else:
            stack[-1] = func(*args)

    dispatch[pickle.REDUCE[0]] = load_reduce

    def load_newobj(self) -> None:
        args = self.stack.pop()
        cls = self.stack.pop()
        self.append(self._new(cls, args, None, "NEWOBJ"))

    dispatch[pickle.NEWOBJ[0]] = load_newobj

    def load_newobj_ex(self) -> None:
        kwargs = self.stack.pop()
        args = self.stack.pop()
        cls = self.stack.pop()
        self.append(self._new(cls, args, kwargs, "NEWOBJ_EX"))

    dispatch[pickle.NEWOBJ_EX[0]] = load_newobj_ex

    def _new(self, cls: Any, args: Any, kwargs: Any, opcode: str) -> Any:
        if self._is_foreign_class(cls):
            return cls._from_newobj(tuple(args), kwargs)
        if isinstance(cls, type) and id(cls) in self._allowed_ids and cls in _NEWOBJ_TYPES:
            return cls.__new__(cls, *args, **(kwargs or {}))
        raise CheckpointError(f"refusing {opcode} on {cls!r}")

    def _instantiate(self, klass: Any, args: Any) -> None:
        # INST / OBJ (protocol 0/1): treated like NEWOBJ, never calling a real __init__.
        self.append(self._new(klass, tuple(args), None, "INST/OBJ"))

    def load_build(self) -> None:
        state = self.stack.pop()
        inst = self.stack[-1]
        if isinstance(inst, ForeignObject):
            inst.__setstate__(state)
        elif isinstance(inst, _BUILD_TYPES) and not isinstance(inst, type):
            parts = state if isinstance(state, tuple) and len(state) == 2 else (state,)
            # Weight files never set dunders; a "__class__" or "__reduce__" here is an attempt to rewire.
            if any(isinstance(p, dict) and any(str(k).startswith("__") for k in p) for p in parts):
                raise CheckpointError(f"refusing to set dunder attributes on {type(inst).__name__}")
            self.stack.append(state)
            pickle._Unpickler.load_build(self)
        else:
            # Setting state on anything else (a whitelisted function or type) could rewire it.
            raise CheckpointError(f"refusing to set state on {type(inst).__name__}")

    dispatch[pickle.BUILD[0]] = load_build


# Types NEWOBJ may allocate, and the instances BUILD may set state on (ndarray/dtype.__setstate__,
# the state dict's ``_metadata``, a tensor's python attributes).
_NEWOBJ_TYPES = (collections.OrderedDict, dict, list, set, frozenset, tuple, bytearray, bytes, str, int,
                 float, complex)  # fmt: skip
_BUILD_TYPES = (collections.OrderedDict, dict, list, np.ndarray, np.dtype, np.generic, torch.Tensor)


def _safe_load(file: Any, **kwargs: Any) -> Any:
    return SafeUnpickler(file, **kwargs).load()


def _safe_loads(data: bytes, **kwargs: Any) -> Any:
    return SafeUnpickler(io.BytesIO(data), **kwargs).load()


# What torch.load needs of a ``pickle_module``: torch subclasses ``Unpickler`` (keeping our
# find_class via super()) and calls ``load`` for the legacy format's header records.
safe_pickle = types.SimpleNamespace(
    __name__="ssmdp.atla.safe_pickle",
    Unpickler=SafeUnpickler,
    load=_safe_load,
    loads=_safe_loads,
    UnpicklingError=pickle.UnpicklingError,
)


def safe_torch_load(path: str | Path) -> Any:
    """``torch.load`` of an untrusted checkpoint through :class:`SafeUnpickler`, on the CPU.

    Raises:
        CheckpointError: missing, unreadable, TorchScript, or containing refused globals.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint not found: {path}")
    if zipfile.is_zipfile(path):
        try:
            with zipfile.ZipFile(path) as z:
                names = z.namelist()
        except (zipfile.BadZipFile, OSError) as err:
            raise CheckpointError(f"{path} is a corrupt zip archive: {err}") from None
        if not any(n.endswith("/data.pkl") or n == "data.pkl" for n in names):
            raise CheckpointError(f"{path} is a zip archive but not a torch.save checkpoint (no data.pkl)")
        # torch.load would hand a TorchScript archive to torch.jit.load, which runs its code.
        if any(n.endswith("constants.pkl") or "/code/" in n for n in names):
            raise CheckpointError(f"{path} is a TorchScript archive, not a torch.save checkpoint")
    try:
        return torch.load(path, map_location="cpu", pickle_module=safe_pickle, weights_only=False, mmap=False)
    except CheckpointError as err:
        raise CheckpointError(f"{path}: {err}") from None
    except Exception as err:  # any failure to parse untrusted bytes means "unreadable"
        raise CheckpointError(
            f"{path} is not a readable torch checkpoint (truncated or corrupt?): {type(err).__name__}: {err}"
        ) from None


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
            raise CheckpointError(f"{where} is not a state dict of tensors (got {type(state).__name__})")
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
                f"{where} is not an ATLA PPO policy (affine_layers.*, final_mean, log_stdev): {err}"
            ) from None
        return net.eval()


# ---------------------------------------------------------------------------------------------
# Checkpoints
# ---------------------------------------------------------------------------------------------


def read_atla_checkpoint(path: str | Path) -> dict[str, Any]:
    """The top-level dict of an ATLA PPO checkpoint, read safely; at least ``policy_model``, ``envs``."""
    ckpt = safe_torch_load(path)
    if not isinstance(ckpt, dict) or "policy_model" not in ckpt or "envs" not in ckpt:
        found = sorted(map(str, ckpt)) if isinstance(ckpt, dict) else type(ckpt).__name__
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
        raise CheckpointError(f"{where}: the state filter's running statistic is unreadable: {err}") from None
    if n < 1 or mean.ndim != 1 or s.shape != mean.shape:
        raise CheckpointError(f"{where}: bad running statistic (_n={n}, _M {mean.shape}, _S {s.shape})")
    prev = zfilter.foreign_dict().get("prev_filter")
    # A chain of filters (e.g. a reward or clip filter before this one) is not one affine map.
    if prev is not None and getattr(prev, "foreign_name", None) != "Identity":
        raise CheckpointError(f"{where}: the state filter is chained after {prev!r}, which is not supported")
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


def load_atla_victim(path: str | Path, task: str) -> Victim:
    """A released ATLA PPO victim (``model-ppo-*.model``) as a :class:`Victim` of ``task``.

    The action is the policy mean, clipped to the task's action box; observations are normalized
    with the checkpoint's frozen state filter.

    Raises:
        CheckpointError: the file is missing, unreadable, unsafe, not an ATLA PPO checkpoint, or
            does not fit ``task``.
    """
    path = Path(path)
    return _victim_from(read_atla_checkpoint(path), path, task)


def load_atla_attack(path: str | Path, task: str, epsilon: float) -> tuple[Victim, OptimalAttack]:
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
    ckpt = read_atla_checkpoint(path)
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
