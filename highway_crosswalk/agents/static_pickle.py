"""Reading the data in a pickle without unpickling it: a static walk over its opcodes.

:func:`scan` turns a pickle into a tree of plain values (numbers, strings, bytes, tuples, lists,
dicts), :class:`Ref` s for the globals it names and :class:`Call` s for the calls it asks for.
It imports nothing and calls nothing: a global is two strings. :func:`rebuild` then turns the
few trees the project knows (numpy dtypes, arrays and scalars, numpy random generators, a
``collections.deque``, and whatever the caller adds) into objects made by the project's own
code, and raises :class:`UnsafePickleError` for every other call.

This is what lets :mod:`highway_crosswalk.agents.safe_load` restore a CrosswalkDQN zip's
exploration generator, SB3's ``TrainFreq`` and the like exactly, without running the file.
"""

from __future__ import annotations

import collections
import math
import pickletools
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np


class UnsafePickleError(ValueError):
    """The pickle holds something :func:`scan` or :func:`rebuild` does not accept."""


@dataclass(frozen=True)
class Ref:
    """A global the pickle names (``module.name``), never imported."""

    module: str
    name: str

    def __str__(self) -> str:
        return f"{self.module}.{self.name}"


_NO_STATE = object()


@dataclass(eq=False)
class Call:
    """A call the pickle asks for (REDUCE or NEWOBJ), never made.

    ``state`` is what a BUILD would pass to ``__setstate__`` (:data:`_NO_STATE` if none), and
    ``items`` what APPEND / APPENDS would add to the result.
    """

    func: Any
    args: tuple[Any, ...]
    state: Any = _NO_STATE
    items: list[Any] = field(default_factory=list)

    def __str__(self) -> str:
        return f"a call of {self.func}"


#: Opcodes that push their argument as it is.
_LITERAL_OPS = frozenset(
    {
        "INT",
        "BININT",
        "BININT1",
        "BININT2",
        "LONG",
        "LONG1",
        "LONG4",
        "FLOAT",
        "BINFLOAT",
        "UNICODE",
        "SHORT_BINUNICODE",
        "BINUNICODE",
        "BINUNICODE8",
        "SHORT_BINBYTES",
        "BINBYTES",
        "BINBYTES8",
    }
)
#: Opcodes that push a constant.
_CONSTANT_OPS: dict[str, Callable[[], Any]] = {
    "NONE": lambda: None,
    "NEWTRUE": lambda: True,
    "NEWFALSE": lambda: False,
    "EMPTY_TUPLE": tuple,
    "EMPTY_LIST": list,
    "EMPTY_DICT": dict,
}
_MEMO_PUT_OPS = frozenset({"PUT", "BINPUT", "LONG_BINPUT"})
_MEMO_GET_OPS = frozenset({"GET", "BINGET", "LONG_BINGET"})
_TUPLE_OPS = {"TUPLE1": 1, "TUPLE2": 2, "TUPLE3": 3}


class _Machine:
    """The pickle machine's stack, marks and memo while :func:`scan` walks the opcodes."""

    def __init__(self) -> None:
        self.stack: list[Any] = []
        self.marks: list[int] = []
        self.memo: dict[int, Any] = {}

    def push(self, value: Any) -> None:
        self.stack.append(value)

    def pop(self) -> Any:
        if len(self.stack) <= (self.marks[-1] if self.marks else 0):
            raise UnsafePickleError("malformed pickle (empty stack)")
        return self.stack.pop()

    def pop_mark(self) -> list[Any]:
        if not self.marks:
            raise UnsafePickleError("malformed pickle (no MARK)")
        start = self.marks.pop()
        items = self.stack[start:]
        del self.stack[start:]
        return items

    def top(self) -> Any:
        if not self.stack:
            raise UnsafePickleError("malformed pickle (empty stack)")
        return self.stack[-1]

    def stop(self) -> Any:
        if len(self.stack) != 1 or self.marks:
            raise UnsafePickleError("malformed pickle (STOP)")
        return self.stack[0]


#: Runs one opcode, given its name and argument, on the machine.
_Handler = Callable[[_Machine, str, Any], None]


def _skip(machine: _Machine, name: str, arg: Any) -> None:
    pass


def _push_literal(machine: _Machine, name: str, arg: Any) -> None:
    machine.push(arg)


def _push_bytearray(machine: _Machine, name: str, arg: Any) -> None:
    machine.push(bytes(arg))


def _push_constant(machine: _Machine, name: str, arg: Any) -> None:
    machine.push(_CONSTANT_OPS[name]())


def _memoize(machine: _Machine, name: str, arg: Any) -> None:
    machine.memo[len(machine.memo)] = machine.top()


def _memo_put(machine: _Machine, name: str, arg: Any) -> None:
    machine.memo[int(arg)] = machine.top()


def _memo_get(machine: _Machine, name: str, arg: Any) -> None:
    if arg not in machine.memo:
        raise UnsafePickleError("malformed pickle (unknown memo)")
    machine.push(machine.memo[arg])


def _mark(machine: _Machine, name: str, arg: Any) -> None:
    machine.marks.append(len(machine.stack))


def _pop(machine: _Machine, name: str, arg: Any) -> None:
    machine.pop()


def _pop_mark(machine: _Machine, name: str, arg: Any) -> None:
    machine.pop_mark()


def _dup(machine: _Machine, name: str, arg: Any) -> None:
    machine.push(machine.top())


def _small_tuple(machine: _Machine, name: str, arg: Any) -> None:
    items = [machine.pop() for _ in range(_TUPLE_OPS[name])][::-1]
    machine.push(tuple(items))


def _tuple(machine: _Machine, name: str, arg: Any) -> None:
    machine.push(tuple(machine.pop_mark()))


def _list(machine: _Machine, name: str, arg: Any) -> None:
    machine.push(machine.pop_mark())


def _append(machine: _Machine, name: str, arg: Any) -> None:
    items = [machine.pop()] if name == "APPEND" else machine.pop_mark()
    target = machine.top()
    if isinstance(target, list):
        target.extend(items)
    elif isinstance(target, Call):
        target.items.extend(items)
    else:
        raise UnsafePickleError("malformed pickle (APPEND to a non-list)")


def _set_items(machine: _Machine, name: str, arg: Any) -> None:
    items = machine.pop_mark() if name != "SETITEM" else [machine.pop(), machine.pop()][::-1]
    if len(items) % 2:
        raise UnsafePickleError("malformed pickle (odd dict items)")
    target = {} if name == "DICT" else machine.top()
    if not isinstance(target, dict):
        raise UnsafePickleError("malformed pickle (SETITEM on a non-dict)")
    for key, value in zip(items[::2], items[1::2], strict=True):
        # Plain keys only: a Call as a key would need hashing the object it makes.
        if not isinstance(key, (str, int, float, bytes, bool, type(None))):
            raise UnsafePickleError(f"a dict key of type {type(key).__name__}")
        target[key] = value
    if name == "DICT":
        machine.push(target)


def _global(machine: _Machine, name: str, arg: Any) -> None:
    module, _, attribute = str(arg).partition(" ")
    machine.push(Ref(module, attribute))


def _stack_global(machine: _Machine, name: str, arg: Any) -> None:
    attribute, module = machine.pop(), machine.pop()
    if not isinstance(module, str) or not isinstance(attribute, str):
        raise UnsafePickleError("malformed pickle (STACK_GLOBAL)")
    machine.push(Ref(module, attribute))


def _call(machine: _Machine, name: str, arg: Any) -> None:
    args = machine.pop()
    func = machine.pop()
    if not isinstance(args, tuple):
        raise UnsafePickleError(f"malformed pickle ({name} without a tuple)")
    machine.push(Call(func, args))


def _build(machine: _Machine, name: str, arg: Any) -> None:
    state = machine.pop()
    target = machine.top()
    if not isinstance(target, Call) or target.state is not _NO_STATE:
        raise UnsafePickleError("malformed pickle (BUILD)")
    target.state = state


#: What :func:`scan` does for each opcode it accepts (STOP aside); any other is refused.
_HANDLERS: dict[str, _Handler] = {
    "PROTO": _skip,
    "FRAME": _skip,
    **dict.fromkeys(_LITERAL_OPS, _push_literal),
    "BYTEARRAY8": _push_bytearray,
    **dict.fromkeys(_CONSTANT_OPS, _push_constant),
    "MEMOIZE": _memoize,
    **dict.fromkeys(_MEMO_PUT_OPS, _memo_put),
    **dict.fromkeys(_MEMO_GET_OPS, _memo_get),
    "MARK": _mark,
    "POP": _pop,
    "POP_MARK": _pop_mark,
    "DUP": _dup,
    **dict.fromkeys(_TUPLE_OPS, _small_tuple),
    "TUPLE": _tuple,
    "LIST": _list,
    "APPEND": _append,
    "APPENDS": _append,
    "DICT": _set_items,
    "SETITEM": _set_items,
    "SETITEMS": _set_items,
    "GLOBAL": _global,
    "STACK_GLOBAL": _stack_global,
    "REDUCE": _call,
    "NEWOBJ": _call,
    "BUILD": _build,
}


def scan(data: bytes) -> Any:
    """The tree of values, :class:`Ref` s and :class:`Call` s that the pickle ``data`` describes.

    :param data: a pickle (any protocol).
    :raises UnsafePickleError: for a malformed pickle, or an opcode outside plain data, globals,
        REDUCE, NEWOBJ and BUILD (e.g. persistent ids, extension codes, out-of-band buffers).
    """
    machine = _Machine()
    try:
        for opcode, arg, _ in pickletools.genops(data):
            if opcode.name == "STOP":
                return machine.stop()
            handler = _HANDLERS.get(opcode.name)
            if handler is None:
                raise UnsafePickleError(f"the pickle opcode {opcode.name}")
            handler(machine, opcode.name, arg)
    except (ValueError, TypeError) as error:
        if isinstance(error, UnsafePickleError):
            raise
        raise UnsafePickleError(f"malformed pickle ({error})") from None
    raise UnsafePickleError("malformed pickle (no STOP)")


#: Builds an object from a :class:`Call` whose arguments, state and items are rebuilt.
Builder = Callable[[tuple[Any, ...], Any, list[Any]], Any]


def rebuild(node: Any, builders: Mapping[tuple[str, str], Builder] | None = None) -> Any:
    """The object that the tree ``node`` (from :func:`scan`) describes, made by the project.

    Plain values are copied; a :class:`Ref` stays a :class:`Ref` (for the caller to check
    against its own classes); a :class:`Call` of a global in :data:`BUILDERS` or ``builders``
    is made by that builder; any other call is refused.

    :param node: what :func:`scan` returned, or part of it.
    :param builders: further builders by (module, name) of the called global.
    :raises UnsafePickleError: naming the first call that no builder makes.
    """
    known = {**BUILDERS, **(builders or {})}
    active: set[int] = set()

    def walk(item: Any) -> Any:
        if isinstance(item, (str, int, float, bytes, bool, type(None), Ref)):
            return item
        if id(item) in active:
            raise UnsafePickleError("a self-referencing object")
        active.add(id(item))
        try:
            if isinstance(item, tuple):
                return tuple(walk(x) for x in item)
            if isinstance(item, list):
                return [walk(x) for x in item]
            if isinstance(item, dict):
                return {key: walk(value) for key, value in item.items()}
            if isinstance(item, Call):
                func = item.func
                builder = known.get((func.module, func.name)) if isinstance(func, Ref) else None
                if builder is None:
                    raise UnsafePickleError(str(item))
                state = _NO_STATE if item.state is _NO_STATE else walk(item.state)
                return builder(walk(item.args), state, [walk(x) for x in item.items])
            raise UnsafePickleError(f"a {type(item).__name__}")
        finally:
            active.discard(id(item))

    try:
        return walk(node)
    except RecursionError:
        raise UnsafePickleError("too deeply nested") from None
    except (ValueError, TypeError, KeyError, OverflowError) as error:
        if isinstance(error, UnsafePickleError):
            raise
        raise UnsafePickleError(f"{type(error).__name__}: {error}") from None


def has_state(state: Any) -> bool:
    """Whether a builder's ``state`` came from a BUILD."""
    return state is not _NO_STATE


def _expect(condition: bool, what: str) -> None:
    if not condition:
        raise UnsafePickleError(what)


# ----------------------------------------------------------------- numpy

#: Plain numeric dtype codes (bool, integers, floats, complex): never object or structured.
_DTYPE_CODE = re.compile(r"(b1|[iu][1248]|f[248]|c(8|16))")


def _dtype(args: tuple[Any, ...], state: Any, items: list[Any]) -> np.dtype:
    _expect(len(args) == 3 and isinstance(args[0], str), "a numpy dtype call")
    _expect(bool(_DTYPE_CODE.fullmatch(args[0])) and not items, f"the numpy dtype {args[0]!r}")
    dtype = np.dtype(args[0])
    if has_state(state):
        # (version, byte order, subarray, names, fields, itemsize, alignment, flags)
        plain = isinstance(state, tuple) and len(state) == 8 and state[2:5] == (None,) * 3
        _expect(plain and state[1] in ("<", ">", "|", "="), "a numpy dtype with fields")
        if state[1] in ("<", ">"):
            dtype = dtype.newbyteorder(state[1])
    return dtype


def _frombuffer(args: tuple[Any, ...], state: Any, items: list[Any]) -> np.ndarray:
    # numpy's own reconstruction of a protocol-5 pickled array: frombuffer + reshape.
    _expect(len(args) == 4 and not has_state(state) and not items, "a numpy array call")
    buffer, dtype, shape, order = args
    shape_ok = isinstance(shape, tuple) and all(
        isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in shape
    )
    _expect(isinstance(buffer, bytes) and isinstance(dtype, np.dtype), "a numpy array's data")
    _expect(shape_ok and order in ("C", "F"), "a numpy array's shape")
    _expect(len(buffer) == math.prod(shape) * dtype.itemsize, "a numpy array of the wrong size")
    array = np.frombuffer(buffer, dtype=dtype).reshape(shape, order=order)
    return array.copy(order="K")  # writable, as unpickling gives it


def _scalar(args: tuple[Any, ...], state: Any, items: list[Any]) -> np.generic:
    _expect(len(args) == 2 and not has_state(state) and not items, "a numpy scalar call")
    dtype, data = args
    _expect(isinstance(dtype, np.dtype) and isinstance(data, bytes), "a numpy scalar's data")
    _expect(len(data) == dtype.itemsize, "a numpy scalar of the wrong size")
    return np.frombuffer(data, dtype=dtype)[0]


#: numpy's bit generators, by the global a pickle names and by their name.
_BIT_GENERATORS: dict[str, type[np.random.BitGenerator]] = {
    "PCG64": np.random.PCG64,
    "PCG64DXSM": np.random.PCG64DXSM,
    "MT19937": np.random.MT19937,
    "Philox": np.random.Philox,
    "SFC64": np.random.SFC64,
}
_BIT_GENERATOR_MODULES = {
    "PCG64": "numpy.random._pcg64",
    "PCG64DXSM": "numpy.random._pcg64",
    "MT19937": "numpy.random._mt19937",
    "Philox": "numpy.random._philox",
    "SFC64": "numpy.random._sfc64",
}


def _bit_generator_class(spec: Any) -> type[np.random.BitGenerator]:
    if isinstance(spec, Ref) and _BIT_GENERATOR_MODULES.get(spec.name) == spec.module:
        return _BIT_GENERATORS[spec.name]
    if isinstance(spec, str) and spec in _BIT_GENERATORS:
        return _BIT_GENERATORS[spec]
    raise UnsafePickleError(f"the bit generator {spec}")


def _bit_generator(args: tuple[Any, ...], state: Any, items: list[Any]) -> np.random.BitGenerator:
    _expect(len(args) == 1 and not items, "a numpy bit generator call")
    cls = _bit_generator_class(args[0])
    seed_seq = None
    if isinstance(state, tuple):  # numpy 2: (state, seed sequence)
        _expect(len(state) == 2, "a numpy bit generator's state")
        state, seed_seq = state
        _expect(isinstance(seed_seq, np.random.SeedSequence), "a numpy seed sequence")
    _expect(isinstance(state, dict), "a numpy bit generator's state")
    bit_generator = cls(seed_seq)
    bit_generator.state = state  # numpy checks the state's keys and values
    return bit_generator


def _generator(args: tuple[Any, ...], state: Any, items: list[Any]) -> np.random.Generator:
    _expect(len(args) in (1, 2) and not items, "a numpy generator call")
    if isinstance(args[0], np.random.BitGenerator):  # numpy 2
        _expect(len(args) == 1, "a numpy generator call")
        generator = np.random.Generator(args[0])
    else:  # numpy 1: the bit generator's name, its state in the BUILD
        generator = np.random.Generator(_bit_generator_class(args[0])())
    if has_state(state) and state is not None:
        _expect(isinstance(state, dict), "a numpy generator's state")
        generator.bit_generator.state = state
    return generator


def _int_list(value: Any) -> bool:
    return isinstance(value, (list, tuple)) and all(
        isinstance(x, int) and not isinstance(x, bool) for x in value
    )


def _seed_sequence(args: tuple[Any, ...], state: Any, items: list[Any]) -> np.random.SeedSequence:
    # Cython's pickle of SeedSequence: (class, checksum, None) and its fields in a BUILD.
    expected = Ref("numpy.random.bit_generator", "SeedSequence")
    _expect(len(args) == 3 and args[0] == expected and not items, "a numpy seed sequence call")
    _expect(isinstance(state, tuple) and len(state) == 5, "a numpy seed sequence's state")
    entropy, n_children_spawned, pool, pool_size, spawn_key = state
    entropy_ok = _int_list(entropy) or (isinstance(entropy, int) and not isinstance(entropy, bool))
    _expect(entropy_ok and _int_list(spawn_key), "a numpy seed sequence's entropy")
    _expect(isinstance(pool_size, int) and isinstance(n_children_spawned, int), "its counts")
    sequence = np.random.SeedSequence(
        entropy,
        spawn_key=tuple(spawn_key),
        pool_size=pool_size,
        n_children_spawned=n_children_spawned,
    )
    # The pool follows from the other fields: a different one is not numpy's own pickle.
    _expect(isinstance(pool, np.ndarray) and np.array_equal(pool, sequence.pool), "its pool")
    return sequence


def _deque(args: tuple[Any, ...], state: Any, items: list[Any]) -> collections.deque:
    _expect(len(args) <= 2 and not has_state(state), "a deque call")
    initial = args[0] if args else ()
    maxlen = args[1] if len(args) == 2 else None
    _expect(isinstance(initial, (list, tuple)), "a deque's items")
    _expect(maxlen is None or (isinstance(maxlen, int) and maxlen >= 0), "a deque's maxlen")
    return collections.deque([*initial, *items], maxlen)


#: What :func:`rebuild` makes without being told, by (module, name) of the called global.
BUILDERS: dict[tuple[str, str], Builder] = {
    ("numpy", "dtype"): _dtype,
    ("numpy._core.numeric", "_frombuffer"): _frombuffer,
    ("numpy.core.numeric", "_frombuffer"): _frombuffer,
    ("numpy._core.multiarray", "scalar"): _scalar,
    ("numpy.core.multiarray", "scalar"): _scalar,
    ("numpy.random._pickle", "__bit_generator_ctor"): _bit_generator,
    ("numpy.random._pickle", "__generator_ctor"): _generator,
    ("numpy.random.bit_generator", "__pyx_unpickle_SeedSequence"): _seed_sequence,
    ("collections", "deque"): _deque,
}
