"""The two road users: the AV (highway-env's kinematic vehicle) and a point-like pedestrian.

Both live in ``road.vehicles`` so that highway-env's ``Road.step`` integrates them. Collisions
follow the paper's footprint test (:func:`is_collision`) on the state after each step, so
highway-env's own look-ahead impact test, which can flag a crash one step early, is switched
off for both (``check_collisions = False``).
"""

from __future__ import annotations

import copy
from collections import deque
from collections.abc import Sequence
from typing import Any

import numpy as np
from highway_env.road.road import Road
from highway_env.vehicle.kinematics import Vehicle
from highway_env.vehicle.objects import RoadObject


class AutonomousVehicle(Vehicle):
    """The AV: highway-env's kinematic bicycle model driven straight along +x.

    It never steers and never reverses: its speed is clamped at 0 after every step, since
    highway-env's ``MIN_SPEED`` (-40 m/s) would let hard braking drive it backwards.
    """

    LENGTH = 5.0  # [m] highway-env's default car length
    WIDTH = 2.0  # [m] highway-env's default car width
    speed: float  # [m/s]
    #: Speeds at which highway-env's ``TimeToCollision`` observation evaluates the AV [m/s]:
    #: 0 to 15 m/s (54 km/h, above the speed limit), 2.5 m/s apart. Only that observation
    #: reads them (as it reads an ``MDPVehicle``'s); the AV's dynamics ignore them.
    target_speeds = np.linspace(0.0, 15.0, 7)
    #: No planned route: the AV drives one straight road (highway-env's TTC grid reads it).
    route = None

    def __init__(self, road: Road, position: Sequence[float], speed: float) -> None:
        super().__init__(road, position, heading=0.0, speed=speed)
        self.check_collisions = False
        self.action = {"steering": 0.0, "acceleration": 0.0}
        self.acceleration = 0.0
        """Realised acceleration of the last step, (v_new - v_old) / dt [m/s^2]."""
        self.arrived = False
        """Whether the AV has reached its goal; an arrived AV is parked and no longer moves."""

    def set_acceleration(self, acceleration: float) -> None:
        """Command the longitudinal acceleration [m/s^2] for the next step (never steering)."""
        self.action = {"steering": 0.0, "acceleration": float(acceleration)}

    def step(self, dt: float) -> None:
        if self.arrived:
            self.acceleration = 0.0
            return
        speed_before = self.speed
        super().step(dt)
        if self.speed < 0.0:
            self.speed = 0.0
        self.acceleration = (self.speed - speed_before) / dt

    def on_state_update(self) -> None:
        # The street is straight and the AV never steers: it stays in its lane, so
        # highway-env's closest-lane search (3/4 of the step's cost) is skipped.
        if self.road.record_history:
            self.history.appendleft(Vehicle.create_from(self))

    @property
    def speed_index(self) -> int:
        """Index of the entry of :attr:`target_speeds` closest to the current speed."""
        return int(np.argmin(np.abs(self.target_speeds - self.speed)))

    def index_to_speed(self, index: int) -> float:
        """The entry ``index`` of :attr:`target_speeds` [m/s]."""
        return float(self.target_speeds[index])


class Pedestrian(RoadObject):
    """A point-like pedestrian crossing the street along y, at the crossing line.

    For highway-env's rectangle tests and drawing it is a square of side 2 eta (the collision
    margin) centred on the point, so that "the point lies in the AV's footprint grown by eta"
    is exactly "the two rectangles overlap".
    """

    def __init__(
        self,
        road: Road,
        position: Sequence[float],
        walking_speed: float,
        direction: int,
        goal_y: float,
        collision_margin: float,
        stops: str = "anywhere",
        carriageway: tuple[float, float] = (0.0, 0.0),
    ) -> None:
        # Instance attributes, not class attributes: the margin differs between environments.
        self.LENGTH = self.WIDTH = 2.0 * collision_margin  # [m]
        super().__init__(road, position, heading=direction * np.pi / 2, speed=0.0)
        self.check_collisions = False
        self.walking_speed = float(walking_speed)
        """v_walk: the speed of ``walk`` [m/s]."""
        self.crossing_direction = int(direction)
        """+1 when crossing towards +y (from the left sidewalk), -1 otherwise."""
        self.goal_y = float(goal_y)
        """y at which the pedestrian arrives [m]."""
        self.stops = stops
        """Where a walking pedestrian may stop: 'anywhere', 'sidewalk' or 'never' (the
        ``pedestrian_stops`` config key)."""
        self.carriageway = (float(carriageway[0]), float(carriageway[1]))
        """Lateral extent (y) of the carriageway, between the curbs [m]."""
        self.walking = False
        """Whether it walks: its last action was ``walk``, or it may not stop where it is."""
        self.arrived = False
        """Whether the pedestrian has reached the far sidewalk; it then stands still."""
        self.appears_at = 0.0
        """When it steps up to its curb [s] (a street's ``start_delay``); before, it is not on
        the street: not seen, not drawn, and it waits."""
        self.history: deque[Pedestrian] = deque(maxlen=Vehicle.HISTORY_SIZE)
        """Past states, most recent first, recorded while ``road.record_history`` is set."""

    def __setstate__(self, state: dict[str, Any]) -> None:
        """Unpickle; a pedestrian pickled before ``stops`` existed (a fleet checkpoint's, mid-
        episode) could stop anywhere."""
        defaults = {"stops": "anywhere", "carriageway": (0.0, 0.0), "appears_at": 0.0}
        self.__dict__.update({**defaults, **state})

    def set_walking(self, walking: bool) -> None:
        """``walk`` sets the speed to v_walk for the next step, ``wait`` sets it to 0 where the
        pedestrian may stop (:meth:`may_stop`); an arrived pedestrian stands still."""
        keeps_walking = self.walking and not self.may_stop()
        self.walking = (bool(walking) or keeps_walking) and not self.arrived
        self.speed = self.walking_speed if self.walking else 0.0

    def may_stop(self) -> bool:
        """Whether a ``wait`` stops the pedestrian where it is (see ``stops``)."""
        if self.stops == "anywhere":
            return True
        if self.stops == "never":
            return not self.walking
        # 'sidewalk': until it reaches the curb it starts behind; from there on to its goal
        near_curb = self.carriageway[0] if self.crossing_direction > 0 else self.carriageway[1]
        return self.crossing_direction * (self.position[1] - near_curb) < 0.0

    def act(self, action: object = None) -> None:
        # Its action is set by the environment through set_walking (Road.act calls this).
        pass

    def step(self, dt: float) -> None:
        if self.arrived:
            return
        self.position[1] += self.crossing_direction * self.speed * dt
        if self.road.record_history:
            past = copy.copy(self)
            past.position = self.position.copy()
            past.history = deque(maxlen=0)
            self.history.appendleft(past)

    @property
    def velocity(self) -> np.ndarray:
        """(vx, vy) in m/s: along y, towards its goal while it walks, else zero (exact, where
        ``speed * direction`` would leave a 1e-16 vx)."""
        return np.array([0.0, self.crossing_direction * self.speed])

    def to_dict(
        self, origin_vehicle: RoadObject | None = None, observe_intentions: bool = True
    ) -> dict[str, float]:
        """The features highway-env's ``Kinematics`` observation reads, as a ``Vehicle``'s:
        its real velocity and heading, where ``RoadObject.to_dict`` reports zero velocity and
        no heading (NaN in an observation that asks for it)."""
        vx, vy = self.velocity
        d = {
            "presence": 1,
            "x": self.position[0],
            "y": self.position[1],
            "vx": vx,
            "vy": vy,
            "heading": self.heading,
            "cos_h": 0.0,
            "sin_h": float(self.crossing_direction),
            # its destination lies straight ahead, across the street
            "cos_d": 0.0,
            "sin_d": float(self.crossing_direction) if observe_intentions else 0.0,
            "long_off": 0.0,
            "lat_off": 0.0,
            "ang_off": 0.0,
        }
        if origin_vehicle is not None:
            origin = origin_vehicle.to_dict()
            for key in ("x", "y", "vx", "vy"):
                d[key] -= origin[key]
        return d

    @property
    def remaining_distance(self) -> float:
        """PDTC: the distance still to walk to the goal [m], never negative."""
        return max(0.0, self.crossing_direction * (self.goal_y - self.position[1]))


def draw_av_start(config: dict[str, Any], rng: np.random.Generator) -> tuple[float, float]:
    """The AV's initial speed [m/s] and the distance of its centre before the crossing line
    [m]: v_AV ~ U(initial_speed_range) [km/h] and TTC_init ~ U(initial_ttc_range), placed
    TTC_init * v_AV before the line (the paper's start); with probability ``exploring_starts``
    v_AV ~ U(0, high) instead, its front never past the line (``exploring_positions``
    'ttc'), or its centre uniformly between the paper's farthest start and its goal
    ('uniform').

    The draw order is part of the seeding contract: with ``exploring_starts`` 0 (the default)
    no extra number is drawn, so a seed gives the paper's scene of earlier versions."""
    low, high = config["initial_speed_range"]
    exploring = config["exploring_starts"] > 0 and rng.random() < config["exploring_starts"]
    speed = float(rng.uniform(0.0 if exploring else low, high)) / 3.6
    ttc_init = float(rng.uniform(*config["initial_ttc_range"]))
    distance = ttc_init * speed
    if exploring and config["exploring_positions"] == "uniform":
        farthest = config["initial_ttc_range"][1] * high / 3.6
        distance = float(rng.uniform(-config["av_goal_distance"], farthest))
    elif exploring:
        distance = max(distance, AutonomousVehicle.LENGTH / 2)
    return speed, distance


def is_collision(
    av_position: np.ndarray,
    pedestrian_position: np.ndarray,
    margin: float,
    av_length: float = AutonomousVehicle.LENGTH,
    av_width: float = AutonomousVehicle.WIDTH,
) -> bool:
    """The paper's collision test: the pedestrian's point lies strictly inside the AV's
    (axis-aligned) footprint grown by ``margin`` [m] on all sides."""
    return bool(
        abs(pedestrian_position[0] - av_position[0]) < av_length / 2 + margin
        and abs(pedestrian_position[1] - av_position[1]) < av_width / 2 + margin
    )
