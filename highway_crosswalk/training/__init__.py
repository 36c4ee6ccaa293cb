"""Producing models: the SB3 trainer (:mod:`~highway_crosswalk.training.sb3`, one run at a
time) and the fleet (:mod:`~highway_crosswalk.training.fleet`, many runs batched in one
process). Both write the run directory of :mod:`highway_crosswalk.common.rundir`.

``highway_crosswalk.train`` and ``highway_crosswalk.train_fleet`` are the two entry points;
this package itself imports nothing, so that its light modules (``training.common``) load
without torch.
"""
