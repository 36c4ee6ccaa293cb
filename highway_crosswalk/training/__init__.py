"""Producing models: the SB3 trainer (:mod:`~highway_crosswalk.training.sb3`, one run at a
time) and the fleet (:mod:`~highway_crosswalk.training.fleet`, many runs batched in one
process). Both write the run directory of :mod:`highway_crosswalk.common.rundir`."""

from __future__ import annotations

from highway_crosswalk.training.sb3 import TrainingResult, train

__all__ = ["TrainingResult", "train"]
