"""The building blocks of the configuration surface: a key's record and the checks of values.

Each check returns ``None`` for a valid value, else a description of what is allowed, which
:func:`~highway_crosswalk.envs.config.validate_config` puts into its ``ValueError``.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class ConfigKey:
    """One configuration key: its default, unit, meaning and the check its values must pass."""

    name: str
    default: Any
    unit: str
    doc: str
    check: Callable[[Any], str | None]
    """Returns ``None`` for a valid value, else a description of what is allowed."""


def is_number(value: Any) -> bool:
    """A finite real number, numpy scalars included (``np.float32(0.2)``)."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)


def is_sequence(value: Any, length: int | None = None) -> bool:
    """A sequence other than a string: of ``length`` items, or (None) of at least one."""
    if not isinstance(value, Sequence) or isinstance(value, str):
        return False
    return len(value) == length if length is not None else len(value) > 0


def number(low: float = -math.inf, high: float = math.inf, *, low_open: bool = False):
    def check(value: Any) -> str | None:
        ok = is_number(value) and (value > low if low_open else value >= low) and value <= high
        if ok:
            return None
        bracket = "(" if low_open else "["
        return f"a finite number in {bracket}{low}, {high}]"

    return check


def int_in(low: int, high: int):
    """An integer in [low, high] (numpy integers included)."""

    def check(value: Any) -> str | None:
        if isinstance(value, numbers.Integral) and not isinstance(value, bool):
            if low <= int(value) <= high:
                return None
        return f"an integer in [{low}, {high}]"

    return check


def number_range(low: float, high: float = math.inf):
    def check(value: Any) -> str | None:
        if is_sequence(value, 2) and all(is_number(v) for v in value):
            if low <= value[0] <= value[1] <= high:
                return None
        return f"a pair (low, high) with {low} <= low <= high <= {high}"

    return check


def numbers_in(low: float, high: float, *, low_open: bool = False):
    """A non-empty sequence of numbers, each in [low, high] (or (low, high])."""

    def check(value: Any) -> str | None:
        if is_sequence(value) and all(
            is_number(v) and (v > low if low_open else v >= low) and v <= high for v in value
        ):
            return None
        bracket = "(" if low_open else "["
        return f"a non-empty sequence of numbers, each in {bracket}{low}, {high}]"

    return check


def choice(choices: Sequence[str]):
    def check(value: Any) -> str | None:
        return None if value in choices else f"one of {tuple(choices)}"

    return check


def boolean(value: Any) -> str | None:
    return None if isinstance(value, bool) else "True or False"


def optional_bool(value: Any) -> str | None:
    return None if value is None or isinstance(value, bool) else "None, True or False"


def pair_of_numbers(value: Any) -> str | None:
    if is_sequence(value, 2) and all(is_number(v) for v in value):
        return None
    return "a pair of numbers"


def sub_keys(value: Any, allowed: Mapping[str, Any], checks: Mapping[str, Any]) -> str | None:
    """What is wrong with a dict-valued key: not a mapping, an unknown sub-key, or a value
    its check refuses (named)."""
    if not isinstance(value, Mapping):
        return f"a dict with keys from {sorted(allowed)}"
    unknown = sorted(set(value) - set(allowed))
    if unknown:
        return f"a dict with keys from {sorted(allowed)} (unknown: {unknown})"
    for name, sub in value.items():
        problem = checks[name](sub)
        if problem is not None:
            return f"{name!r} to be {problem} (got {sub!r})"
    return None
