"""Reading pickles and torch checkpoints from foreign files without executing any code from them.

``torch.save`` files and plain pickles written by another code base name that code base's classes
(and may name ``os.system``). Unpickling them normally would import, and run, whatever those names
resolve to. Here they go through :class:`SafeUnpickler`: tensors, numpy arrays and plain
containers are rebuilt, every other global becomes an inert :class:`ForeignObject` record of the
state it was given, and globals of the standard library (``os.system``, ``builtins.exec``,
``subprocess``, …) are refused outright::

    checkpoint = safe_torch_load("their.model")

The input is treated as hostile throughout: the file, its zip members, the pickle's length, nesting
and containers, and every piece of it quoted in an error message are capped (the ``MAX_*``
constants), so a crafted file fails with :class:`~ssmdp.victim.CheckpointError` instead of
exhausting memory or the stack. :mod:`ssmdp.atla` reads Zhang et al.'s released checkpoints with it.
"""

from __future__ import annotations

import _compat_pickle
import codecs
import collections
import io
import itertools
import math
import pickle
import reprlib
import sys
import types
import zipfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
from torch import nn

from ssmdp.victim import CheckpointError

# ---------------------------------------------------------------------------------------------
# Limits on untrusted input, set by the files this reader was written for: the sixteen of Zhang
# et al.'s ATLA release (ssmdp.atla) are 142–668 kB; six are legacy (non-zip) pickles, ten zip
# archives of ≤ 80 members, ≤ 22 kB each and ≤ 297 kB in all. Their pickles run ≤ 4,145
# opcodes, nest 11 deep, hold containers of ≤ 14 items, dict keys that are str or int, and
# strings of ≤ 23 characters. Each cap is one to four orders of magnitude above that, and low
# enough that the worst a capped file can make the reader allocate stays far below 1 GB (the
# largest term: ≤ ~150 bytes of Python objects per pickle opcode).
# ---------------------------------------------------------------------------------------------

#: Bytes of a checkpoint file (read with a bounded read, not trusting the file's reported size).
MAX_FILE_BYTES = 16 << 20
#: Members of a zip checkpoint (Python's zipfile holds a few hundred bytes per member).
MAX_ZIP_MEMBERS = 10_000
#: Uncompressed bytes of one zip member, as its header declares and as actually decompressed.
MAX_ZIP_MEMBER_BYTES = 16 << 20
#: Uncompressed bytes of all zip members together (a zip bomb's sum, overlapping members included).
MAX_ZIP_TOTAL_BYTES = 64 << 20
#: Bytes of one tensor, storage or numpy array, whatever shape and strides the pickle claims.
MAX_TENSOR_BYTES = 16 << 20
#: Opcodes of one pickle: bounds the objects unpickling can allocate.
MAX_PICKLE_OPS = 1_000_000
#: Nesting depth of the unpickled object graph (Python's repr, copy and == recurse on it).
MAX_DEPTH = 100
#: Items of one list, tuple, dict or set.
MAX_CONTAINER_ITEMS = 100_000
#: Objects plus characters of the unpickled graph with every shared part counted at each use: a
#: pickle's memo lets ~5 bytes double a structure, so 400 bytes can stand for 2⁶⁴ objects that
#: repr, == or json would walk one by one.
MAX_EXPANDED_SIZE = 1 << 24
#: Parts of one dict key or set item, which is hashed and compared recursively.
MAX_KEY_ITEMS = 64
#: Characters of any one piece of the file (a name, key, repr, error text) quoted in an error.
MAX_MESSAGE_CHARS = 300


def clip_text(text: str, limit: int = MAX_MESSAGE_CHARS) -> str:
    """``text`` cut to ``limit`` characters, saying how long it was, for quoting it in an error.

    Args:
        text: a piece of the file (a name, key, repr) or an error text.
        limit: the most characters of ``text`` to keep.

    Returns:
        ``text`` itself if short enough, else its first ``limit`` characters and its length.
    """
    return text if len(text) <= limit else f"{text[:limit]}… ({len(text)} characters)"


class _BoundedRepr(reprlib.Repr):
    """reprlib's size-limited repr, also for container subclasses and huge ints.

    reprlib dispatches on the type's *name* and falls back to the full ``repr()`` (truncated only
    afterwards) for anything it does not know, such as an ``OrderedDict`` or a foreign record
    named ``int``; here dispatch goes by ``isinstance``.
    """

    _KINDS = (str, bytes, bytearray, int, dict, list, tuple, set, frozenset)

    def __init__(self) -> None:
        super().__init__()
        self.maxlevel = 3
        self.maxstring = self.maxother = 80
        self.maxdict = self.maxlist = self.maxtuple = self.maxset = self.maxfrozenset = 10

    def repr1(self, x: Any, level: int) -> str:
        for kind in self._KINDS:
            if isinstance(x, kind):
                return getattr(self, f"repr_{kind.__name__}")(x, level)
        return self.repr_instance(x, level)

    def repr_int(self, x: int, level: int) -> str:
        # repr() of an int over 4,300 digits raises ValueError; a pickle's LONG4 can hold one.
        return super().repr_int(x, level) if x.bit_length() <= 256 else f"<int of {x.bit_length()} bits>"

    def repr_bytes(self, x: bytes | bytearray, level: int) -> str:
        return repr(bytes(x[: self.maxstring])) + ("…" if len(x) > self.maxstring else "")

    repr_bytearray = repr_bytes

    def repr_instance(self, x: Any, level: int) -> str:
        # A storage's repr lists every element; a tensor's or array's is summarised but still
        # walks all of it.
        if isinstance(x, torch.Tensor | np.ndarray):
            return f"<{type(x).__name__} {tuple(x.shape)} {x.dtype}>"
        if isinstance(x, torch.storage.TypedStorage | torch.UntypedStorage):
            return f"<{type(x).__name__}>"
        return super().repr_instance(x, level)


_REPR = _BoundedRepr()


def short_repr(obj: Any) -> str:
    """``repr(obj)`` for an error message, bounded whatever ``obj`` is (deep, huge, shared).

    Returns:
        At most :data:`MAX_MESSAGE_CHARS` characters of its size-limited repr (and its length).
    """
    return clip_text(_REPR.repr(obj))


def describe_error(err: BaseException) -> str:
    """``type: message`` of an exception, without ``str()`` of arguments it was raised with.

    The arguments may be objects of the file (a huge key, a memo-shared structure), whose
    ``str()`` could be as expensive as their full repr.
    """
    args = err.args
    if len(args) == 1:
        text = args[0] if isinstance(args[0], str) else short_repr(args[0])
    else:
        text = short_repr(args) if args else ""
    return f"{type(err).__name__}: {clip_text(text)}"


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
        raise AttributeError(f"{self!r} has no attribute {name!r}")

    def __repr__(self) -> str:
        return f"<ForeignObject {clip_text(self.foreign_module, 100)}.{clip_text(self.foreign_name, 100)}>"


# The callables a torch/numpy weight file calls (REDUCE), each checking its arguments before it
# builds anything: a pickle may call them with whatever it likes.


def _refuse_args(what: str, args: tuple) -> CheckpointError:
    return CheckpointError(f"refusing {what} with arguments {short_repr(args)}")


def _ints(value: Any, limit: int = 64) -> bool:
    return isinstance(value, tuple) and len(value) <= limit and all(type(i) is int for i in value)


def _check_dtype(dtype: Any) -> np.dtype:
    # Only plain numbers: object arrays would let the pickle smuggle arbitrary Python objects (and
    # pointers) into numpy; structured and sub-array dtypes (kind "V") are in no weight file.
    if not (isinstance(dtype, np.dtype) and dtype.kind in "biufc" and dtype.fields is None):
        raise CheckpointError(f"refusing numpy dtype {short_repr(dtype)} (only plain numeric dtypes)")
    return dtype


def _check_array(array: np.ndarray) -> None:
    _check_dtype(array.dtype)
    if array.nbytes > MAX_TENSOR_BYTES:
        raise CheckpointError(f"refusing a numpy array of {array.nbytes} bytes (limit {MAX_TENSOR_BYTES})")


def _safe_dtype(*args: Any) -> np.dtype:
    # numpy pickles a dtype as np.dtype("f8", False, True), then BUILD with its state.
    if not (1 <= len(args) <= 3 and type(args[0]) is str and len(args[0]) <= 16):
        raise _refuse_args("numpy.dtype", args)
    if not all(type(a) in (bool, int) for a in args[1:]):  # align, copy (0/1 in older pickles)
        raise _refuse_args("numpy.dtype", args)
    return _check_dtype(np.dtype(*args))


def _numpy_multiarray() -> Any:
    return getattr(np, "_core", None) or np.core


def _np_reconstruct(*args: Any) -> np.ndarray:
    # numpy pickles an array as _reconstruct(ndarray, (0,), b"b"), then BUILD with its data.
    if not (len(args) == 3 and args[0] is np.ndarray and args[1] == (0,) and args[2] in (b"b", "b")):
        raise _refuse_args("numpy _reconstruct", args)
    return _numpy_multiarray().multiarray._reconstruct(np.ndarray, (0,), args[2])


def _np_scalar(*args: Any) -> np.generic:
    if not (len(args) == 2 and isinstance(args[0], np.dtype) and type(args[1]) is bytes):
        raise _refuse_args("numpy scalar", args)
    if len(args[1]) != _check_dtype(args[0]).itemsize:
        raise _refuse_args("numpy scalar", args)
    return _numpy_multiarray().multiarray.scalar(*args)


def _latin1_encode(text: str, encoding: str = "utf-8") -> bytes:
    # Protocol-2 pickles written by Python 3 store bytes as _codecs.encode(str, "latin1").
    if not isinstance(text, str) or not isinstance(encoding, str) or len(encoding) > 32:
        raise _refuse_args("_codecs.encode", (text, encoding))
    if codecs.lookup(encoding).name not in ("iso8859-1", "utf-8"):
        raise _refuse_args("_codecs.encode", (text, encoding))
    return codecs.encode(text, encoding)


def _check_tensor(storage: Any, offset: Any, size: Any, stride: Any, requires_grad: Any, hooks: Any) -> None:
    if not (isinstance(storage, torch.storage.TypedStorage) and type(offset) is int and offset >= 0):
        raise _refuse_args("a tensor", (storage, offset))
    if not (_ints(size) and _ints(stride) and len(size) == len(stride) and type(requires_grad) is bool):
        raise _refuse_args("a tensor", (size, stride, requires_grad))
    # Stride 0 would let a few bytes of storage pose as a tensor of any size, which the first
    # .float() or copy materialises.
    if math.prod(size) * torch._utils._element_size(storage.dtype) > MAX_TENSOR_BYTES:
        raise CheckpointError(
            f"refusing a tensor of shape {short_repr(size)} (limit {MAX_TENSOR_BYTES} bytes)"
        )
    # torch.save never writes hooks (torch's Note [Don't serialize hooks]); records are not callable.
    if not (isinstance(hooks, dict) and not hooks):
        raise _refuse_args("tensor backward hooks", (hooks,))


def _rebuild_tensor_v2(
    storage: Any, offset: Any, size: Any, stride: Any, requires_grad: Any, hooks: Any, metadata: Any = None
) -> torch.Tensor:
    _check_tensor(storage, offset, size, stride, requires_grad, hooks)
    if metadata is not None and not (isinstance(metadata, dict) and len(metadata) <= 8):
        raise _refuse_args("tensor metadata", (metadata,))
    return torch._utils._rebuild_tensor_v2(storage, offset, size, stride, requires_grad, hooks, metadata)


def _rebuild_parameter(data: Any, requires_grad: Any, hooks: Any) -> nn.Parameter:
    if not (isinstance(data, torch.Tensor) and type(requires_grad) is bool and isinstance(hooks, dict)):
        raise _refuse_args("torch._utils._rebuild_parameter", (data, requires_grad, hooks))
    if hooks:
        raise _refuse_args("tensor backward hooks", (hooks,))
    return torch._utils._rebuild_parameter(data, requires_grad, hooks)


def _torch_size(*args: Any) -> torch.Size:
    dims = args[0] if len(args) == 1 else None
    if not (type(dims) in (list, tuple) and _ints(tuple(dims[:65]))):
        raise _refuse_args("torch.Size", args)
    return torch.Size(dims)


def _ordered_dict(*args: Any) -> collections.OrderedDict:
    # Pickled as OrderedDict() followed by SETITEMS, which check their keys.
    if args:
        raise _refuse_args("collections.OrderedDict", args)
    return collections.OrderedDict()


def _hashable_items(what: str, args: tuple) -> tuple | list:
    if not args:
        return ()
    if len(args) != 1 or type(args[0]) not in (list, tuple):
        raise _refuse_args(what, args)
    for item in args[0]:
        _check_key(item)
    return args[0]


def _set(*args: Any) -> set:
    return set(_hashable_items("builtins.set", args))


def _frozenset(*args: Any) -> frozenset:
    return frozenset(_hashable_items("builtins.frozenset", args))


def _bytes(*args: Any) -> bytes:
    # bytes(n) and bytearray(n) would allocate n bytes from a 5-byte pickle.
    if args and not (len(args) == 1 and type(args[0]) in (bytes, bytearray)):
        raise _refuse_args("builtins.bytes", args)
    return bytes(*args)


def _bytearray(*args: Any) -> bytearray:
    if args and not (len(args) == 1 and type(args[0]) in (bytes, bytearray)):
        raise _refuse_args("builtins.bytearray", args)
    return bytearray(*args)


def _complex(*args: Any) -> complex:
    if not (len(args) <= 2 and all(type(a) in (int, float) for a in args)):
        raise _refuse_args("builtins.complex", args)
    return complex(*args)


def _slice(*args: Any) -> slice:
    if not (1 <= len(args) <= 3 and all(a is None or type(a) is int for a in args)):
        raise _refuse_args("builtins.slice", args)
    return slice(*args)


#: Globals a weight file may call (REDUCE), by pickled name.
_CALLABLE_GLOBALS: dict[tuple[str, str], Callable[..., Any]] = {
    ("torch._utils", "_rebuild_tensor_v2"): _rebuild_tensor_v2,
    ("torch._utils", "_rebuild_parameter"): _rebuild_parameter,
    ("torch", "Size"): _torch_size,
    ("collections", "OrderedDict"): _ordered_dict,
    ("numpy.core.multiarray", "_reconstruct"): _np_reconstruct,
    ("numpy._core.multiarray", "_reconstruct"): _np_reconstruct,
    ("numpy.core.multiarray", "scalar"): _np_scalar,
    ("numpy._core.multiarray", "scalar"): _np_scalar,
    ("numpy", "dtype"): _safe_dtype,
    ("_codecs", "encode"): _latin1_encode,
    ("builtins", "set"): _set,
    ("builtins", "frozenset"): _frozenset,
    ("builtins", "bytes"): _bytes,
    ("builtins", "bytearray"): _bytearray,
    ("builtins", "complex"): _complex,
    ("builtins", "slice"): _slice,
}
_CALLABLE_IDS = frozenset(map(id, _CALLABLE_GLOBALS.values()))
#: Globals a weight file only passes as arguments (``_reconstruct``'s first), never calls.
_VALUE_GLOBALS: dict[tuple[str, str], Any] = {("numpy", "ndarray"): np.ndarray}

# Instances BUILD may set state on (ndarray/dtype.__setstate__, the state dict's ``_metadata``).
_BUILD_TYPES = (collections.OrderedDict, np.ndarray, np.dtype)


def _check_key(key: Any) -> None:
    """Refuse a dict key or set item whose hash (recursive over tuples) would be expensive."""
    pending, parts = [key], 0
    while pending:
        item = pending.pop()
        if isinstance(item, tuple | frozenset):
            parts += len(item)
            if parts > MAX_KEY_ITEMS:
                raise CheckpointError(f"refusing a dict key or set item of more than {MAX_KEY_ITEMS} parts")
            pending.extend(item)


def _children(obj: Any) -> Any:
    if isinstance(obj, dict):
        attrs = getattr(obj, "__dict__", None)  # an OrderedDict's pickled attributes (_metadata)
        return itertools.chain(obj.keys(), obj.values(), (attrs,) if attrs else ())
    if isinstance(obj, list | tuple | set | frozenset):
        return obj
    if isinstance(obj, ForeignObject):
        return (obj.foreign_args, obj.foreign_kwargs, obj.foreign_state)
    return None


def _check_structure(root: Any) -> None:
    """Refuse an unpickled object graph nested deeper than :data:`MAX_DEPTH`, with a container
    of more than :data:`MAX_CONTAINER_ITEMS` items, or of more than :data:`MAX_EXPANDED_SIZE`
    objects and characters when shared parts are counted at each use.

    Iterative, and linear in the distinct objects: each one's height and expanded size are
    memoised by ``id`` (the graph keeps the objects alive). A reference back into the current
    path (a cycle) is counted once.
    """
    done: dict[int, tuple[int, int]] = {}  # id → (height, expanded size)
    path: list[list] = []  # [object, iterator over its children, height, expanded size]
    on_path: set[int] = set()

    def enter(obj: Any, children: Any) -> None:
        if not isinstance(obj, ForeignObject) and len(obj) > MAX_CONTAINER_ITEMS:
            raise CheckpointError(
                f"refusing a {type(obj).__name__} of {len(obj)} items (limit {MAX_CONTAINER_ITEMS})"
            )
        if len(path) >= MAX_DEPTH:
            raise CheckpointError(f"refusing objects nested more than {MAX_DEPTH} deep")
        path.append([obj, iter(children), 0, 1])
        on_path.add(id(obj))

    children = _children(root)
    if children is None:
        return
    enter(root, children)
    while path:
        top = path[-1]
        for child in top[1]:
            known = done.get(id(child))
            if known is None and id(child) not in on_path:
                grandchildren = _children(child)
                if grandchildren is not None:
                    enter(child, grandchildren)
                    break
                known = (0, 1 + len(child) if isinstance(child, str | bytes | bytearray) else 1)
            if known is not None:
                if len(path) + known[0] > MAX_DEPTH:
                    raise CheckpointError(f"refusing objects nested more than {MAX_DEPTH} deep")
                top[2], top[3] = max(top[2], known[0] + 1), top[3] + known[1]
        else:
            path.pop()
            on_path.discard(id(top[0]))
            if top[3] > MAX_EXPANDED_SIZE:
                raise CheckpointError(
                    f"refusing objects that expand to more than {MAX_EXPANDED_SIZE} parts "
                    "(shared parts counted at each use)"
                )
            done[id(top[0])] = (top[2], top[3])
            if path:
                path[-1][2] = max(path[-1][2], top[2] + 1)
                path[-1][3] += top[3]


class SafeUnpickler(pickle._Unpickler):
    """A pickle reader that never imports a module nor calls anything outside a short whitelist.

    ``find_class`` returns a whitelisted tensor/array/container builder (each checking its
    arguments), a fresh :class:`ForeignObject` subclass for unknown globals, or raises
    :class:`CheckpointError` for other globals of the standard library. The opcodes that call or
    mutate objects (REDUCE, NEWOBJ, BUILD, APPENDS, SETITEMS, …) re-check their target, so a
    payload cannot reach a callable by any other route; dict keys and set items are checked
    before they are hashed, persistent ids (torch's storages) before torch allocates them, and
    the result against the depth, size and expansion limits before it is returned. A pickle
    longer than :data:`MAX_PICKLE_OPS` opcodes is refused.

    It is the pure-Python unpickler (``pickle._Unpickler``) because its opcode table can be
    overridden; the checkpoints are small enough that speed does not matter.

    Not ``torch.load(weights_only=True)`` with ``torch.serialization.safe_globals`` stand-ins:
    torch's restricted unpickler admits a global only by its exact name, so each foreign class of
    the release (a dozen from ``policy_gradients``, old ``gym`` and numpy's RandomState) would
    need a hand-written stand-in, and any other aborts the load instead of becoming an inert
    record (which ``test_unknown_globals_are_recorded_never_called`` asks for); its refusals
    format the offending object whole (``f"... but got {cls}"``), the exponential repr of a
    memo-shared structure this module guards against; and it caps neither nesting nor sizes, so
    every limit here would be needed on top of it.
    """

    dispatch: ClassVar[dict] = dict(pickle._Unpickler.dispatch)

    def __init__(self, file: Any, **kwargs: Any):
        super().__init__(file, **kwargs)
        self._foreign_classes: dict[tuple[str, str], type[ForeignObject]] = {}
        self._ops = 0
        self._storage_keys: set[str] = set()
        self._storage_bytes = 0

    def load(self) -> Any:
        result = super().load()
        _check_structure(result)
        return result

    # -- globals -----------------------------------------------------------------------------

    def find_class(self, module: str, name: str) -> Any:
        if type(module) is not str or type(name) is not str:
            raise CheckpointError(f"malformed global {short_repr(module)}.{short_repr(name)}")
        if self.proto < 3 and self.fix_imports:
            # Python-2 names (__builtin__, copy_reg) as pickle itself would map them.
            if (module, name) in _compat_pickle.NAME_MAPPING:
                module, name = _compat_pickle.NAME_MAPPING[(module, name)]
            elif module in _compat_pickle.IMPORT_MAPPING:
                module = _compat_pickle.IMPORT_MAPPING[module]
        key = (module, name)
        if key in _CALLABLE_GLOBALS:
            return _CALLABLE_GLOBALS[key]
        if key in _VALUE_GLOBALS:
            return _VALUE_GLOBALS[key]
        # Everything else would be an inert record anyway; a standard-library global (os.system,
        # builtins.getattr, subprocess.call, …) is refused so that an exploit fails loudly.
        if module.partition(".")[0] in sys.stdlib_module_names:
            raise CheckpointError(
                f"refusing to load global {clip_text(module)}.{clip_text(name)} "
                "(not a tensor/array/container)"
            )
        return self._foreign_class(module, name)

    def _foreign_class(self, module: str, name: str) -> type[ForeignObject]:
        key = (module, name)
        if key not in self._foreign_classes:
            cls = type(name, (ForeignObject,), {"foreign_module": module, "foreign_name": name})
            # The name predates this module; kept so that error messages quoting a record's class
            # stay as they were.
            cls.__module__ = "ssmdp.atla.foreign"
            self._foreign_classes[key] = cls
        return self._foreign_classes[key]

    @staticmethod
    def _is_foreign_class(obj: Any) -> bool:
        return isinstance(obj, type) and issubclass(obj, ForeignObject)

    # -- opcodes that call or mutate ----------------------------------------------------------

    def load_reduce(self) -> None:
        stack = self.stack
        args = stack.pop()
        func = stack[-1]
        if not isinstance(args, tuple):
            raise CheckpointError("REDUCE arguments are not a tuple")
        if self._is_foreign_class(func):
            stack[-1] = func._from_newobj(args)
        elif id(func) in _CALLABLE_IDS:
            stack[-1] = func(*args)
        else:
            raise CheckpointError(
                f"refusing REDUCE on {short_repr(func)}, which the checkpoint did not get from the whitelist"
            )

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
        # Only records are allocated: weight files pickle no instance of a real class this way.
        if not self._is_foreign_class(cls):
            raise CheckpointError(f"refusing {opcode} on {short_repr(cls)}")
        if type(args) not in (tuple, list) or not (kwargs is None or type(kwargs) is dict):
            raise CheckpointError(f"refusing {opcode} arguments {short_repr((args, kwargs))}")
        return cls._from_newobj(tuple(args), kwargs)

    def _instantiate(self, klass: Any, args: Any) -> None:
        # INST / OBJ (protocol 0/1): treated like NEWOBJ, never calling a real __init__.
        self.append(self._new(klass, args, None, "INST/OBJ"))

    def load_build(self) -> None:
        state = self.stack.pop()
        inst = self.stack[-1]
        if isinstance(inst, ForeignObject):
            inst.__setstate__(state)
            return
        if not isinstance(inst, _BUILD_TYPES):
            # Setting state on anything else (a whitelisted function or type) could rewire it.
            raise CheckpointError(f"refusing to set state on {clip_text(type(inst).__name__)}")
        parts = state if isinstance(state, tuple) and len(state) == 2 else (state,)
        # Weight files set only attributes of their own (a state dict's _metadata); a "__class__",
        # or an "items" that our code would then call, is an attempt to rewire.
        for attribute in itertools.chain.from_iterable(p for p in parts if isinstance(p, dict)):
            if not isinstance(attribute, str) or hasattr(type(inst), attribute):
                raise CheckpointError(
                    f"refusing to set {short_repr(attribute)} on {type(inst).__name__}, "
                    "a dunder or method of its type"
                )
        self.stack.append(state)
        pickle._Unpickler.load_build(self)
        if isinstance(inst, np.ndarray):
            _check_array(inst)
        elif isinstance(inst, np.dtype):
            _check_dtype(inst)

    dispatch[pickle.BUILD[0]] = load_build

    # Containers: only real lists, dicts and sets grow (pickle's own versions call whatever
    # ``append``/``extend``/``__setitem__`` the target has, a record's state included), and every
    # key is checked before it is hashed.

    def _target(self, kind: type | tuple[type, ...], opcode: str) -> Any:
        target = self.stack[-1]
        if not isinstance(target, kind) or isinstance(target, type):
            raise CheckpointError(f"refusing {opcode} on {clip_text(type(target).__name__)}")
        return target

    def load_append(self) -> None:
        value = self.stack.pop()
        self._target(list, "APPEND").append(value)

    dispatch[pickle.APPEND[0]] = load_append

    def load_appends(self) -> None:
        items = self.pop_mark()
        self._target(list, "APPENDS").extend(items)

    dispatch[pickle.APPENDS[0]] = load_appends

    def load_setitem(self) -> None:
        value = self.stack.pop()
        key = self.stack.pop()
        _check_key(key)
        self._target(dict, "SETITEM")[key] = value

    dispatch[pickle.SETITEM[0]] = load_setitem

    def load_setitems(self) -> None:
        items = self.pop_mark()
        target = self._target(dict, "SETITEMS")
        for i in range(0, len(items), 2):
            _check_key(items[i])
            target[items[i]] = items[i + 1]

    dispatch[pickle.SETITEMS[0]] = load_setitems

    def load_dict(self) -> None:
        items = self.pop_mark()
        for key in items[::2]:
            _check_key(key)
        self.append({items[i]: items[i + 1] for i in range(0, len(items), 2)})

    dispatch[pickle.DICT[0]] = load_dict

    def load_additems(self) -> None:
        items = self.pop_mark()
        for item in items:
            _check_key(item)
        self._target(set, "ADDITEMS").update(items)

    dispatch[pickle.ADDITEMS[0]] = load_additems

    def load_frozenset(self) -> None:
        items = self.pop_mark()
        for item in items:
            _check_key(item)
        self.append(frozenset(items))

    dispatch[pickle.FROZENSET[0]] = load_frozenset

    # -- persistent ids: torch's storages -----------------------------------------------------

    def load_persid(self) -> None:
        raise CheckpointError("refusing a protocol-0 persistent id (torch.save writes binary ones)")

    dispatch[pickle.PERSID[0]] = load_persid

    def load_binpersid(self) -> None:
        self._check_storage_id(self.stack[-1])
        pickle._Unpickler.load_binpersid(self)

    dispatch[pickle.BINPERSID[0]] = load_binpersid

    def _check_storage_id(self, pid: Any) -> None:
        # ("storage", FloatStorage, key, location, numel) in a zip checkpoint, with a sixth entry
        # (None or a view's (key, offset, size)) in a legacy one, whose reader allocates numel
        # elements before it reads them. torch's other ids (legacy "module" records) make it
        # inspect source code and may write a patch file: refused.
        if not (type(pid) is tuple and len(pid) in (5, 6) and type(pid[0]) in (str, bytes)):
            raise CheckpointError(f"refusing persistent id {short_repr(pid)}")
        kind, storage_type, key, location, numel = pid[:5]
        if not (
            kind in ("storage", b"storage")
            and isinstance(storage_type, torch.serialization.StorageType)
            and type(key) is str
            and len(key) <= 64
            and type(location) in (str, bytes)
            and len(location) <= 64
            and type(numel) is int
            and numel >= 0
        ):
            raise CheckpointError(f"refusing persistent id {short_repr(pid)}")
        view = pid[5] if len(pid) == 6 else None
        if view is not None and not (
            type(view) is tuple
            and len(view) == 3
            and type(view[0]) is str
            and _ints(view[1:])
            and 0 <= view[1] <= view[1] + view[2] <= numel
        ):
            raise CheckpointError(f"refusing persistent id {short_repr(pid)}")
        nbytes = numel * torch._utils._element_size(storage_type.dtype)
        if nbytes > MAX_TENSOR_BYTES:
            raise CheckpointError(f"refusing a storage of {nbytes} bytes (limit {MAX_TENSOR_BYTES})")
        if key not in self._storage_keys:
            self._storage_keys.add(key)
            self._storage_bytes += nbytes
            if self._storage_bytes > MAX_ZIP_TOTAL_BYTES:
                raise CheckpointError(f"refusing storages of more than {MAX_ZIP_TOTAL_BYTES} bytes in all")


def _budgeted(op: Callable[[SafeUnpickler], None]) -> Callable[[SafeUnpickler], None]:
    def counted(self: SafeUnpickler) -> None:
        self._ops += 1
        if self._ops > MAX_PICKLE_OPS:
            raise CheckpointError(f"refusing a pickle of more than {MAX_PICKLE_OPS} opcodes")
        op(self)

    return counted


SafeUnpickler.dispatch = {code: _budgeted(op) for code, op in SafeUnpickler.dispatch.items()}


def _safe_load(file: Any, **kwargs: Any) -> Any:
    return SafeUnpickler(file, **kwargs).load()


def _safe_loads(data: bytes, **kwargs: Any) -> Any:
    return SafeUnpickler(io.BytesIO(data), **kwargs).load()


# What torch.load needs of a ``pickle_module``: torch subclasses ``Unpickler`` (keeping our
# find_class via super()) and calls ``load`` for the legacy format's header records.
safe_pickle = types.SimpleNamespace(
    __name__="ssmdp.untrusted_pickle.safe_pickle",
    Unpickler=SafeUnpickler,
    load=_safe_load,
    loads=_safe_loads,
    UnpicklingError=pickle.UnpicklingError,
)


# ---------------------------------------------------------------------------------------------
# Files
# ---------------------------------------------------------------------------------------------


def read_checkpoint_bytes(path: Path) -> bytes:
    """The bytes of the checkpoint at ``path``, read with a bounded read.

    Raises:
        CheckpointError: the file is missing, unreadable or larger than :data:`MAX_FILE_BYTES`.
    """
    if not path.is_file():
        raise CheckpointError(f"checkpoint not found: {path}")
    too_big = f"{path} is larger than {MAX_FILE_BYTES} bytes, far more than any released checkpoint"
    try:
        if path.stat().st_size > MAX_FILE_BYTES:
            raise CheckpointError(too_big)
        with path.open("rb") as f:
            data = f.read(MAX_FILE_BYTES + 1)  # the file may have grown since stat
    except OSError as err:
        raise CheckpointError(f"{path} is unreadable: {describe_error(err)}") from None
    if len(data) > MAX_FILE_BYTES:
        raise CheckpointError(too_big)
    return data


def _repacked_zip(data: bytes, path: Path) -> io.BytesIO:
    """A torch.save zip archive's members, checked against the size limits and re-packed stored
    (uncompressed): torch's own C++ zip reader then sees exactly the bytes checked here."""
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as archive:
            members = archive.infolist()
            if len(members) > MAX_ZIP_MEMBERS:
                raise CheckpointError(f"{path} has {len(members)} zip members (limit {MAX_ZIP_MEMBERS})")
            names = [m.filename for m in members]
            if len(set(names)) != len(names):
                raise CheckpointError(f"{path} has zip members of the same name")
            for m in members:
                if m.file_size > MAX_ZIP_MEMBER_BYTES:
                    raise CheckpointError(
                        f"{path}: zip member {short_repr(m.filename)} declares {m.file_size} "
                        f"uncompressed bytes (limit {MAX_ZIP_MEMBER_BYTES})"
                    )
            total = sum(m.file_size for m in members)
            if total > MAX_ZIP_TOTAL_BYTES:
                raise CheckpointError(
                    f"{path}: its zip members declare {total} uncompressed bytes in all "
                    f"(limit {MAX_ZIP_TOTAL_BYTES})"
                )
            if not any(n.endswith("/data.pkl") or n == "data.pkl" for n in names):
                raise CheckpointError(
                    f"{path} is a zip archive but not a torch.save checkpoint (no data.pkl)"
                )
            # torch.load would hand a TorchScript archive to torch.jit.load, which runs its code.
            if any(n.endswith("constants.pkl") or "/code/" in n for n in names):
                raise CheckpointError(f"{path} is a TorchScript archive, not a torch.save checkpoint")
            repacked = io.BytesIO()
            with zipfile.ZipFile(repacked, "w", zipfile.ZIP_STORED) as out:
                for m in members:
                    # A bounded read: zipfile cuts a member at its declared size (then checks the
                    # CRC), but only after inflating as much as was asked for, all of it by default.
                    with archive.open(m) as member:
                        content = member.read(m.file_size + 1)
                    if len(content) != m.file_size:
                        raise CheckpointError(
                            f"{path}: zip member {short_repr(m.filename)} decompresses to other than the "
                            f"{m.file_size} bytes its header declares"
                        )
                    out.writestr(m.filename, content)
    except CheckpointError:
        raise
    except Exception as err:  # BadZipFile, a bad CRC, zlib.error, an unknown method or encryption
        raise CheckpointError(f"{path} is a corrupt zip archive: {describe_error(err)}") from None
    repacked.seek(0)
    return repacked


def load_checkpoint_bytes(data: bytes, path: Path) -> Any:
    """``torch.load`` of a checkpoint's bytes through :class:`SafeUnpickler`, on the CPU.

    Given the bytes rather than the file, so that a caller can check them (e.g. their hash) and
    load exactly what it checked.

    Args:
        data: the file's content, as :func:`read_checkpoint_bytes` returns it.
        path: where it was read from, to name it in errors.

    Raises:
        CheckpointError: a corrupt or TorchScript archive, refused globals, or over one of the
            ``MAX_*`` limits.
    """
    # torch.load takes a file as a zip archive iff it starts with a local file header; so do we.
    buffer = _repacked_zip(data, path) if data[:4] == b"PK\x03\x04" else io.BytesIO(data)
    try:
        # A buffer, not the path: torch reads exactly what was checked, and never takes its
        # tar-archive route (only tried for real files), which allocates sizes read from the file.
        return torch.load(buffer, map_location="cpu", pickle_module=safe_pickle, weights_only=False)
    except CheckpointError as err:
        raise CheckpointError(f"{path}: {err}") from None
    except Exception as err:  # any failure to parse untrusted bytes means "unreadable"
        raise CheckpointError(
            f"{path} is not a readable torch checkpoint (truncated or corrupt?): {describe_error(err)}"
        ) from None


def safe_torch_load(path: str | Path) -> Any:
    """``torch.load`` of an untrusted checkpoint through :class:`SafeUnpickler`, on the CPU.

    Raises:
        CheckpointError: missing, unreadable, TorchScript, containing refused globals, or over
            one of the ``MAX_*`` limits.
    """
    path = Path(path)
    return load_checkpoint_bytes(read_checkpoint_bytes(path), path)
