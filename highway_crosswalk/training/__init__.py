"""Producing models: one training loop, the fleet (:mod:`~highway_crosswalk.training.fleet`,
many runs batched in one process), of which :func:`~highway_crosswalk.training.single.train`
trains one run; the options of a run (:mod:`~highway_crosswalk.training.options`, without
torch). Both write the run directory of :mod:`highway_crosswalk.common.rundir`.

``highway_crosswalk.train`` and ``highway_crosswalk.train_fleet`` are the two entry points;
this package itself imports nothing, so that its light modules (``training.options``,
``training.common``) load without torch.
"""
