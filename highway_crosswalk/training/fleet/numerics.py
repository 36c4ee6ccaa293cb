"""Float-level helpers of the fleet: subnormal flushing, whether the device has bfloat16
units, and the grouping of members by value that keeps per-member arithmetic bit for bit that
of a member alone."""

from __future__ import annotations

import logging
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import torch as th

logger = logging.getLogger(__name__)


#: The x86 CPU flags (Linux ``/proc/cpuinfo``) of bfloat16 matrix or vector units.
BF16_CPU_FLAGS = ("amx_bf16", "avx512_bf16")


def has_bf16_units(device: str) -> bool:
    """Whether ``device`` computes bfloat16 products in hardware: a CUDA device that torch
    says supports bfloat16, or a CPU with AMX-BF16 or AVX512-BF16 units (read from
    /proc/cpuinfo; elsewhere, whether oneDNN takes bfloat16 on this CPU). Without them torch
    still runs bfloat16, emulated and slower than float32."""
    if str(device).startswith("cuda"):
        return bool(th.cuda.is_available() and th.cuda.is_bf16_supported())
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as handle:
            flags = {word for line in handle if line.startswith("flags") for word in line.split()}
    except OSError:
        return bool(th.ops.mkldnn._is_mkldnn_bf16_supported())
    return any(flag in flags for flag in BF16_CPU_FLAGS)


def resolved_precision(precision: str, device: str) -> str:
    """The precision a fleet asked for ``precision`` runs in on ``device``: 'bf16' falls back
    to 'fp32', with a one-line notice, where the device has no bfloat16 units
    (:func:`has_bf16_units`), since emulated bfloat16 is slower than float32."""
    if precision == "bf16" and not has_bf16_units(device):
        logger.warning("no bfloat16 units on %s: the fleet runs in fp32", device)
        return "fp32"
    return precision


def _flushes_denormals() -> bool:
    """Whether this thread's CPU float unit now flushes subnormal numbers to zero (torch can
    set it, :func:`torch.set_flush_denormal`, but not report it)."""
    return float((th.tensor([1e-39]) * 2.0).item()) == 0.0


@contextmanager
def flushed_denormals(enabled: bool = True) -> Iterator[None]:
    """Flush subnormal floats to zero on this thread's CPU while inside (where the CPU can),
    and leave the setting as it was after.

    Why the fleet wants it: Adam's first moment of a parameter whose gradient is exactly zero
    (a dead ReLU unit) decays by 0.9 per step into subnormal floats within about 800 steps,
    and x86 CPUs compute on subnormals some 20 times slower; in a fleet they made the Adam
    step about 2.5 times slower. Flushing changes only values below 1.2e-38 (to zero), far
    below the float rounding of the weights they would move.
    """
    if not enabled or _flushes_denormals():
        yield
        return
    th.set_flush_denormal(True)
    try:
        yield
    finally:
        th.set_flush_denormal(False)


def equal_runs(
    learns: np.ndarray, steps: np.ndarray, rates: np.ndarray | None = None
) -> list[tuple[int, int]]:
    """Maximal ranges ``[first, stop)`` of consecutive members that all learn and share one
    step count (and learning rate, where ``rates`` are given): the pieces of fused Adam calls."""
    runs: list[tuple[int, int]] = []
    first = None
    for k in range(len(learns) + 1):
        if first is not None and (
            k == len(learns)
            or not learns[k]
            or steps[k] != steps[first]
            or (rates is not None and rates[k] != rates[first])
        ):
            runs.append((first, k))
            first = None
        if k < len(learns) and learns[k] and first is None:
            first = k
    return runs


def value_groups(values: np.ndarray) -> list[tuple[float, np.ndarray]]:
    """The rows of ``values`` [M] by distinct value, in first-seen order: [(value, rows)].

    A per-member hyperparameter is applied group by group, each with the scalar arithmetic of
    a stack where every member has that value, so that a member learns bit for bit as it
    would alone."""
    groups: dict[float, list[int]] = {}
    for row, value in enumerate(values.tolist()):
        groups.setdefault(value, []).append(row)
    return [(value, np.asarray(rows, dtype=np.int64)) for value, rows in groups.items()]


__all__ = ["equal_runs", "flushed_denormals", "value_groups"]
