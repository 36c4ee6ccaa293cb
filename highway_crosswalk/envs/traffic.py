"""Other traffic on the street: vehicles driven by highway-env's IDM, in both lanes.

The ``traffic`` key puts up to :data:`MAX_PER_LANE` vehicles ahead of the AV in its lane and as
many oncoming in the other lane (driving along -x). Each is a :class:`TrafficVehicle`,
highway-env's :class:`~highway_env.vehicle.behavior.IDMVehicle` that keeps its lane on the
straight street (no lane change, no steering) and whose IDM leader is the nearest road user
ahead within its lane's band: another vehicle, the AV, or a pedestrian in the lane (on the
carriageway within the lane widened by :data:`PEDESTRIAN_MARGIN`, or walking towards the lane
and not yet beyond it), so that traffic stops for a pedestrian crossing its lane (and drives
on past one who waits at the curb or has crossed it). It brakes as hard as the AV can
(:data:`HARDEST_BRAKING`). Traffic sees every road user: its drivers are highway-env's
models, without occlusion or noise.

The vehicles live in ``road.vehicles`` (highway-env's ``Road.step`` integrates them, the
environment has them decide before each integration step, as highway-env's ``Road.act``
does), hide pedestrians from the AV and from each other as parked cars do
(:mod:`~highway_crosswalk.envs.occlusion`), and can be hit by the AV or hit a pedestrian
(:mod:`~highway_crosswalk.envs.events`); a walking pedestrian halts beside a car in its way
rather than walk into its side (:meth:`~highway_crosswalk.envs.street_scene.StreetScene.
drive`).

Without traffic (the default) nothing of this module runs and no random number is drawn; with
it, its numbers are one block of uniforms drawn after the street's layout (:func:`draw_traffic`).
"""

from __future__ import annotations

import copy
import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from highway_env.road.road import Road
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.kinematics import Vehicle

from highway_crosswalk.envs.config_checks import ConfigKey, int_in, number_range, sub_keys
from highway_crosswalk.envs.geometry import StreetGeometry
from highway_crosswalk.envs.occlusion import DRIVER_EYE
from highway_crosswalk.envs.road_users import Pedestrian

#: The most vehicles in each lane (ahead of the AV; oncoming).
MAX_PER_LANE = 4
#: How far beyond its lane's edge a pedestrian on the carriageway already counts as in the
#: lane for a traffic vehicle's IDM [m]: about two strides, so that a driver brakes for a
#: pedestrian about to step in, not only for one already there.
PEDESTRIAN_MARGIN = 1.0
#: The strongest braking of a traffic vehicle [m/s^2]: the AV's hardest, the paper's -9.8
#: m/s^2 (an emergency stop, about 1 g); highway-env's IDM clips at its ACC_MAX, 6 m/s^2,
#: too weak for a pedestrian stepping out 15 m ahead at 50 km/h.
HARDEST_BRAKING = 9.8

_TRAFFIC_DEFAULTS: dict[str, Any] = {
    "ahead": 0,
    "oncoming": 0,
    "speed_range": (30.0, 50.0),
    "gap_range": (15.0, 40.0),
}


@dataclass(frozen=True)
class TrafficSettings:
    """The ``traffic`` key, with its defaults filled in."""

    ahead: int = 0
    """Vehicles in the AV's lane ahead of it (0 to :data:`MAX_PER_LANE`)."""
    oncoming: int = 0
    """Vehicles in the other lane, driving along -x (0 to :data:`MAX_PER_LANE`)."""
    speed_range: tuple[float, float] = (30.0, 50.0)
    """Each vehicle's IDM target speed, and its initial speed, ~ U(low, high) [km/h]."""
    gap_range: tuple[float, float] = (15.0, 40.0)
    """Bumper-to-bumper gap ~ U(low, high) [m] between consecutive vehicles of a lane; the
    first vehicle ahead keeps one from the AV's front, the first oncoming one from the
    crossing line."""

    @classmethod
    def from_config(cls, value: Mapping[str, Any] | None) -> TrafficSettings:
        merged = {**_TRAFFIC_DEFAULTS, **(value or {})}
        return cls(
            ahead=int(merged["ahead"]),
            oncoming=int(merged["oncoming"]),
            speed_range=(float(merged["speed_range"][0]), float(merged["speed_range"][1])),
            gap_range=(float(merged["gap_range"][0]), float(merged["gap_range"][1])),
        )

    @property
    def count(self) -> int:
        """How many vehicles drive on the street."""
        return self.ahead + self.oncoming


def has_traffic(config: Mapping[str, Any]) -> bool:
    """Whether ``config`` puts other vehicles on the street (its ``traffic`` key; a config
    without the key has none)."""
    return TrafficSettings.from_config(config.get("traffic")).count > 0


def check_traffic(value: Any) -> str | None:
    """The check of the ``traffic`` key, entry by entry."""
    return sub_keys(
        value,
        _TRAFFIC_DEFAULTS,
        {
            "ahead": int_in(0, MAX_PER_LANE),
            "oncoming": int_in(0, MAX_PER_LANE),
            # a target of 0 is not traffic but a parked car (IDM would crawl on the spot)
            "speed_range": number_range(1.0, 144.0),
            "gap_range": number_range(1.0, 500.0),
        },
    )


#: The ``traffic`` configuration key (part of :data:`~highway_crosswalk.envs.config.CONFIG_KEYS`).
TRAFFIC_KEY = ConfigKey(
    "traffic",
    dict(_TRAFFIC_DEFAULTS),
    "-",
    "Other vehicles, driven by highway-env's IDM (they keep their lane and stop for a "
    "pedestrian in it): a dict of 'ahead' (0 to 4 in the AV's lane ahead of it), 'oncoming' "
    "(0 to 4 in the other lane, driving along -x), 'speed_range' ((low, high) km/h: each "
    "one's target and initial speed ~ U) and 'gap_range' ((low, high) m: bumper-to-bumper "
    "gaps ~ U, the first from the AV's front, or from the crossing line oncoming). They hide "
    "pedestrians as parked cars do; the AV observes them through `observation`'s "
    "'vehicles_count'. Reference env only (the vector engine refuses it).",
    check_traffic,
)


def refuse_in_vector_engine(config: Mapping[str, Any]) -> None:
    """The vector engine does not simulate traffic, nor observe vehicle slots: say where it
    runs."""
    observation = config.get("observation") or {}
    if has_traffic(config) or observation.get("vehicles_count") is not None:
        raise ValueError(
            "The vector engine does not simulate other traffic (configuration key 'traffic', "
            "observation 'vehicles_count'); run it in the reference env (gymnasium.make, "
            "engine='reference', env_engine='reference')."
        )


# ----------------------------------------------------------------- an episode's traffic


@dataclass(frozen=True)
class TrafficStart:
    """Where and how one traffic vehicle starts."""

    x: float
    """x of its centre [m]."""
    y: float
    """y of its centre, its lane's middle [m]."""
    direction: int
    """+1 driving along +x (ahead of the AV), -1 along -x (oncoming)."""
    speed: float
    """Its initial and IDM target speed [m/s]."""


def draw_traffic(
    config: Mapping[str, Any], street: StreetGeometry, av_front_x: float, rng: np.random.Generator
) -> list[TrafficStart]:
    """The traffic of a new episode: first the vehicles ahead of the AV (whose front is at
    ``av_front_x`` [m]), then the oncoming ones, each drawing its speed, then its gap, from one
    block of ``2 * count`` uniforms (none drawn without traffic)."""
    settings = TrafficSettings.from_config(config.get("traffic"))
    if settings.count == 0:
        return []
    u = np.asarray(rng.random(2 * settings.count), dtype=np.float64).reshape(-1, 2)
    (v_low, v_high), (g_low, g_high) = settings.speed_range, settings.gap_range
    length = TrafficVehicle.LENGTH
    starts = []
    edge = av_front_x  # the AV's front, then each vehicle's rear
    lanes = [(street.av_lane_y, +1)] * settings.ahead
    lanes += [(street.lane_width / 2, -1)] * settings.oncoming
    for k, (y, direction) in enumerate(lanes):
        if k == settings.ahead:
            edge = street.crossing_x  # the first oncoming vehicle's front keeps its gap from it
        speed = (v_low + (v_high - v_low) * float(u[k, 0])) / 3.6
        gap = g_low + (g_high - g_low) * float(u[k, 1])
        x = edge + gap + length / 2
        starts.append(TrafficStart(x, y, direction, speed))
        edge = x + length / 2
    return starts


class TrafficVehicle(IDMVehicle):
    """A vehicle of the ``traffic`` key: highway-env's IDM along a straight lane.

    It never changes lane and never steers (its heading stays 0 or pi, its y its lane's
    middle), and never reverses: its speed is clamped at 0 after every step. Its IDM leader
    is :meth:`leader`. highway-env's look-ahead impact test is off (``check_collisions``), as
    for the AV: the environment tests footprints after each step.

    :param road: the episode's road.
    :param start: where it starts, in which direction and how fast.
    :param lane_width: its lane's width [m] (the band its leader is looked for in).
    :param carriageway: lateral extent (y) of the carriageway [m]: a pedestrian off it (on a
        sidewalk) holds no one up unless it walks towards the lane.
    :param collision_margin: eta [m]: a pedestrian no farther ahead than the vehicle's front
        plus eta stands beside it, not in its way (it halts there: ``StreetScene.drive``).
    """

    LENGTH = 5.0  # [m] highway-env's default car length
    WIDTH = 2.0  # [m] highway-env's default car width
    speed: float  # [m/s]

    def __init__(
        self,
        road: Road,
        start: TrafficStart,
        lane_width: float,
        carriageway: tuple[float, float],
        collision_margin: float = 0.5,
    ) -> None:
        heading = 0.0 if start.direction > 0 else math.pi
        super().__init__(
            road,
            [start.x, start.y],
            heading=heading,
            speed=start.speed,
            target_speed=start.speed,
            enable_lane_change=False,
        )
        self.check_collisions = False
        self.travel = int(start.direction)
        """+1 driving along +x, -1 along -x (highway-env's ``direction`` is its heading's unit
        vector)."""
        self.lane_y = float(start.y)
        """y of its lane's middle [m], where it stays."""
        self.half_lane = float(lane_width) / 2  # [m]
        self.carriageway = (float(carriageway[0]), float(carriageway[1]))  # [m]
        self.collision_margin = float(collision_margin)  # [m]
        self.last_acceleration = 0.0
        """Realised acceleration of the last step, (v_new - v_old) / dt [m/s^2]."""
        self.history: deque[TrafficVehicle] = deque(maxlen=Vehicle.HISTORY_SIZE)

    # ----------------------------------------------------------------- IDM

    def in_band(self, other: Any) -> bool:
        """Whether ``other`` is in this vehicle's lane: a vehicle whose centre is within the
        lane; a pedestrian on the carriageway within the lane widened by
        :data:`PEDESTRIAN_MARGIN`, or walking towards the lane and not yet beyond it (a
        driver brakes for a pedestrian who steps off the curb or crosses the other lane)."""
        y = other.position[1]
        lateral = abs(y - self.lane_y)
        if not isinstance(other, Pedestrian):
            return lateral < self.half_lane
        low, high = self.carriageway
        if low <= y <= high and lateral < self.half_lane + PEDESTRIAN_MARGIN:
            return True
        far_edge = self.lane_y + other.crossing_direction * self.half_lane
        return other.walking and other.crossing_direction * (far_edge - y) > 0.0

    def leader(self) -> Any:
        """The nearest road user ahead within its lane's band, or None: another vehicle or
        the AV ahead of its centre, a pedestrian ahead of its front plus the collision margin
        (one beside it cannot be avoided by stopping: it waits for the car to pass)."""
        best, nearest = None, math.inf
        beside = self.LENGTH / 2 + self.collision_margin
        for other in self.road.vehicles:
            if other is self:
                continue
            ahead = self.travel * (other.position[0] - self.position[0])
            closest = beside if isinstance(other, Pedestrian) else 0.0
            if closest < ahead < nearest and self.in_band(other):
                best, nearest = other, ahead
        return best

    def lane_distance_to(self, other: Any, lane: Any = None) -> float:
        """The distance along its travel from its centre to ``other``'s [m] (what highway-env's
        IDM reads; its own measures along the lane's +x, wrong for an oncoming vehicle)."""
        return self.travel * float(other.position[0] - self.position[0])

    def act(self, action: Any = None) -> None:
        """highway-env's IDM acceleration towards :meth:`leader`, clipped to
        [-:data:`HARDEST_BRAKING`, ``ACC_MAX``]; no steering (there is no lane to change to)."""
        if self.crashed:
            return
        acceleration = self.acceleration(ego_vehicle=self, front_vehicle=self.leader())
        self.action = {
            "steering": 0.0,
            "acceleration": float(np.clip(acceleration, -HARDEST_BRAKING, self.ACC_MAX)),
        }

    def step(self, dt: float) -> None:
        speed_before = self.speed
        super().step(dt)
        if self.speed < 0.0:
            self.speed = 0.0
        # cos(pi) is exact, sin(pi) is not: keep it on its lane's middle to the last bit
        self.position[1] = self.lane_y
        self.last_acceleration = (self.speed - speed_before) / dt

    def on_state_update(self) -> None:
        # It never leaves its lane: highway-env's closest-lane search is skipped, as the AV's.
        if self.road.record_history:
            past = copy.copy(self)
            past.position = self.position.copy()
            past.history = deque(maxlen=0)
            self.history.appendleft(past)

    # ----------------------------------------------------------------- geometry

    @property
    def box(self) -> tuple[float, float, float, float]:
        """Its footprint (x_min, y_min, x_max, y_max) [m] (axis-aligned: it never steers)."""
        return footprint(self)

    @property
    def eye(self) -> np.ndarray:
        """Where its driver looks from [m]: :data:`~highway_crosswalk.envs.occlusion.
        DRIVER_EYE` in its own frame (turned by pi for an oncoming vehicle)."""
        return self.position + self.travel * np.asarray(DRIVER_EYE)

    @property
    def state(self) -> tuple[float, float, float, float]:
        """[x, y, vx, vy]: its centre [m] and velocity [m/s] (vy exactly 0: it never steers)."""
        return (
            float(self.position[0]),
            float(self.position[1]),
            self.travel * float(self.speed),
            0.0,
        )


def footprint(vehicle: Any) -> tuple[float, float, float, float]:
    """An axis-aligned vehicle's footprint (x_min, y_min, x_max, y_max) [m] (the AV's, a
    traffic vehicle's: neither steers)."""
    x, y = float(vehicle.position[0]), float(vehicle.position[1])
    half_length, half_width = vehicle.LENGTH / 2, vehicle.WIDTH / 2
    return (x - half_length, y - half_width, x + half_length, y + half_width)


def footprints_overlap(a: Any, b: Any) -> bool:
    """Whether two axis-aligned vehicles' footprints overlap (touching is no overlap)."""
    return bool(
        abs(a.position[0] - b.position[0]) < (a.LENGTH + b.LENGTH) / 2
        and abs(a.position[1] - b.position[1]) < (a.WIDTH + b.WIDTH) / 2
    )
