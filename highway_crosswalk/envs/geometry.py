"""The street: a straight two-lane road with an unmarked crossing, built on highway-env's road.

Coordinates follow highway-env: x along the street (the AV drives along +x), y across it and
growing to the AV's right (downwards on screen). The left curb is at y = 0, the right curb at
y = b; the AV drives in the middle of the right lane (y = 3b/4), oncoming traffic would use the
left lane (y = b/4). The crossing line is x = ``CROSSING_X``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from highway_env.road.lane import LineType, StraightLane
from highway_env.road.road import Road, RoadNetwork

CROSSING_X = 0.0  # [m] x of the (unmarked) crossing line
ROAD_START_X = -200.0  # [m] where the drawn street begins (behind any start of the AV)
ROAD_END_X = 200.0  # [m] where the drawn street ends (beyond any goal of the AV)


@dataclass(frozen=True)
class StreetGeometry:
    """The street of one episode and the crossing's landmarks.

    All lengths are in metres, in the road frame described in the module docstring.
    """

    width: float
    """b: street width, curb to curb [m]."""
    curb_distance: float = 0.5
    """zeta_ped: how far the pedestrian starts from its curb and arrives beyond the far one [m]."""
    av_goal_distance: float = 10.0
    """zeta_AV: how far the AV's centre must pass the crossing line to arrive [m]."""
    crossing_x: float = CROSSING_X
    """x of the crossing line [m]."""
    goal_offset: float = 0.0
    """How far beyond the crossing line the farthest pedestrian's crossing point lies (a
    street with several pedestrians): the AV's goal lies that much farther [m]."""

    @property
    def lane_width(self) -> float:
        """Each of the two lanes is b / 2 wide [m]."""
        return self.width / 2

    @property
    def av_lane_y(self) -> float:
        """y of the middle of the AV's (right-hand) lane [m]."""
        return 0.75 * self.width

    @property
    def av_goal_x(self) -> float:
        """x the AV's centre must reach to arrive [m]."""
        return self.crossing_x + self.goal_offset + self.av_goal_distance

    @property
    def crossing_distance(self) -> float:
        """b + 2 zeta_ped: the pedestrian's walk from start to goal [m]."""
        return self.width + 2 * self.curb_distance

    def pedestrian_start_y(self, side: str) -> float:
        """y where a pedestrian starting on ``side`` ('left' or 'right') stands [m]."""
        return -self.curb_distance if side == "left" else self.width + self.curb_distance

    def pedestrian_goal_y(self, side: str) -> float:
        """y where a pedestrian starting on ``side`` arrives [m]."""
        return self.width + self.curb_distance if side == "left" else -self.curb_distance

    def on_carriageway(self, y: float) -> bool:
        """Whether a point at lateral position ``y`` lies between the two curbs."""
        return 0.0 <= y <= self.width

    def make_road(self, np_random: np.random.Generator | None = None) -> Road:
        """highway-env's road for this street.

        Two straight lanes, solid curbs, a dashed centre line.
        """
        network = RoadNetwork()
        half = self.lane_width
        # Lane 0 is the left (oncoming) lane, lane 1 the AV's; both are drawn along +x,
        # as highway-env's straight roads are.
        lines = [
            (LineType.CONTINUOUS_LINE, LineType.STRIPED),
            (LineType.NONE, LineType.CONTINUOUS_LINE),
        ]
        for lane_id, line_types in enumerate(lines):
            y = half * (lane_id + 0.5)
            network.add_lane(
                "west",
                "east",
                StraightLane(
                    [ROAD_START_X, y],
                    [ROAD_END_X, y],
                    width=half,
                    line_types=line_types,
                    speed_limit=None,
                ),
            )
        return Road(network=network, np_random=np_random, record_history=False)
