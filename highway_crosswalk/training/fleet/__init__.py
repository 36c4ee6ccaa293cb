"""The fleet: many level-2 learners trained in lock-step, their networks stacked.

:mod:`~highway_crosswalk.training.fleet.trainer` runs the fleet (its runs, the joint step, the
run directories), :mod:`~highway_crosswalk.training.fleet.learners` one agent kind's members,
:mod:`~highway_crosswalk.training.fleet.networks` their batched networks and update,
:mod:`~highway_crosswalk.training.fleet.buffer` their replay buffers,
:mod:`~highway_crosswalk.training.fleet.slots` which run holds which members (``slots``: a
pending run taking the members of one that has finished) and
:mod:`~highway_crosswalk.training.fleet.checkpoint` the fleet's checkpoint.
"""

from __future__ import annotations

from highway_crosswalk.training.fleet.checkpoint import CheckpointMismatch
from highway_crosswalk.training.fleet.trainer import FleetRun, FleetTrainer, train_fleet

__all__ = ["CheckpointMismatch", "FleetRun", "FleetTrainer", "train_fleet"]
