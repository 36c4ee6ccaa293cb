"""Producing models: the SB3 trainer (:mod:`~highway_crosswalk.training.sb3`, one run at a
time) and the fleet (:mod:`~highway_crosswalk.training.fleet`, many runs batched in one
process). Both write the run directory of :mod:`highway_crosswalk.common.rundir`.

torch and stable-baselines3 are imported on first use of ``train`` / ``TrainingResult``.
"""

from __future__ import annotations

import importlib
from typing import Any

#: Names served on first use, by the module that defines them.
_LAZY = {
    "train": "highway_crosswalk.training.sb3",
    "TrainingResult": "highway_crosswalk.training.common",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["TrainingResult", "train"]
