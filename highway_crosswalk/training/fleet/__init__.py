"""The fleet: many level-2 learners trained in lock-step, their networks stacked."""

from __future__ import annotations

from highway_crosswalk.training.fleet.trainer import CheckpointMismatch, FleetRun, FleetTrainer, train_fleet

__all__ = ["CheckpointMismatch", "FleetRun", "FleetTrainer", "train_fleet"]
