"""Who sees whom: sight lines between the AV's driver and each pedestrian, blocked by parked cars.

The model: a pedestrian is seen by the AV, and sees the AV, while the straight segment from the
driver's eye (:data:`DRIVER_EYE`, in the AV's frame) to the pedestrian's centre touches no
occluder footprint (a parked car's rectangle, boundary included). Visibility is mutual and
two-dimensional: a car hides what stands behind it whatever its height, a pedestrian hides
nothing, and the AV hides nothing from its own driver. The geometry is shapely's (GEOS), one
vectorised call for every sight line of a step, so that the reference env (one street) and a
batch of streets ask the same predicate of the same numbers.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import shapely

#: The driver's eye relative to the AV's centre [m]: 0.5 m ahead of it (a 5 m car's driver
#: sits about 2 m behind its front) and 0.4 m to its left (a left-hand drive car).
DRIVER_EYE = (0.5, -0.4)


#: Below this many (line, blocker) pairs :func:`sight_clear` asks GEOS about every pair;
#: above it (a batch of streets) it first drops the pairs whose bounding boxes do not meet.
PREFILTER_PAIRS = 64


def driver_eye(av_position: np.ndarray) -> np.ndarray:
    """Where the AV's driver looks from [m], for one AV (shape (2,)) or a batch (n, 2)."""
    return np.asarray(av_position, dtype=np.float64) + np.asarray(DRIVER_EYE)


def occluders(boxes: Sequence[Sequence[float]]) -> np.ndarray:
    """Prepared shapely rectangles of footprints (x_min, y_min, x_max, y_max) [m]: an array
    of geometries, ready for many :func:`sight_clear` calls."""
    if len(boxes) == 0:
        return np.empty(0, dtype=object)
    corners = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    geometries = shapely.box(corners[:, 0], corners[:, 1], corners[:, 2], corners[:, 3])
    shapely.prepare(geometries)
    return geometries


def sight_clear(
    eyes: np.ndarray,
    targets: np.ndarray,
    blockers: np.ndarray,
    bounds: np.ndarray | None = None,
) -> np.ndarray:
    """Whether each sight line from ``eyes[i]`` to ``targets[i]`` ([m]; ``targets`` of shape
    (n, 2), ``eyes`` the same or one eye (2,) for all) touches none of ``blockers``: shapely
    geometries, one set for all lines (shape (c,)) or one set per line (shape (n, c), None
    where a line has fewer). Returns a bool array (n,). ``bounds``: the blockers' bounding
    boxes (x_min, y_min, x_max, y_max) [m], NaN for a missing one, where the caller keeps
    them (else shapely's ``bounds`` of them).
    """
    targets = np.asarray(targets, dtype=np.float64).reshape(-1, 2)
    clear = np.ones(len(targets), dtype=bool)
    if blockers.size == 0:
        return clear
    ends = np.empty((len(targets), 2, 2))
    ends[:, 0] = eyes  # one eye broadcasts to every line
    ends[:, 1] = targets
    grid = blockers[None, :] if blockers.ndim == 1 else blockers
    if len(targets) * grid.shape[-1] <= PREFILTER_PAIRS:  # one street: GEOS at once is cheaper
        lines = shapely.linestrings(ends)
        return ~shapely.intersects(lines[:, None], grid).any(axis=1)
    # Only a line whose bounding box meets a blocker's can touch it: GEOS decides those, the
    # rest are clear without building their lines (most are, on a street). A missing blocker
    # (None) has NaN bounds, which meet nothing.
    low, high = ends.min(axis=1), ends.max(axis=1)
    bounds = shapely.bounds(grid) if bounds is None else bounds.reshape(*grid.shape, 4)
    near = (
        (low[:, None, 0] <= bounds[..., 2])
        & (high[:, None, 0] >= bounds[..., 0])
        & (low[:, None, 1] <= bounds[..., 3])
        & (high[:, None, 1] >= bounds[..., 1])
    ).any(axis=1)
    if near.any():
        rows = np.flatnonzero(near)
        lines = shapely.linestrings(ends[rows])
        candidates = grid if len(grid) == 1 else grid[rows]
        # shapely.intersects(line, None) is False: a missing blocker blocks nothing
        clear[rows] = ~shapely.intersects(lines[:, None], candidates).any(axis=1)
    return clear
