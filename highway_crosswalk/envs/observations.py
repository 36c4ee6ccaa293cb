"""What the agents observe: the paper's 9-component state (10 numbers), noised and scaled.

Both agents observe the same state vector

    [TTC, |v_ped|, |v_walk|, |v_AV|, |a_AV|, dx, dy, PDTC, b, side]

with (dx, dy) the pedestrian's position relative to the AV's centre, PDTC the pedestrian's
remaining crossing distance, b the street width and side 0 (left) or 1 (right). Each agent sees
z = (1 + n) * s with n ~ N(0, alpha^2) drawn per component and per step (the side flag is not
noised); learners get z divided by fixed constants (``observation_scale`` in the config).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from enum import IntEnum
from functools import cached_property
from typing import TYPE_CHECKING, Any

import numpy as np
from gymnasium import spaces
from highway_env.envs.common.observation import (
    GrayscaleObservation,
    ObservationType,
    observation_factory,
)

from highway_crosswalk.envs.config import CROSSWALK_OBSERVATION, OBSERVATION_TYPES, UNSEEN_CHOICES

if TYPE_CHECKING:
    from highway_crosswalk.envs.crosswalk_env import CrosswalkEnv


class Obs(IntEnum):
    """Index of each component in an observation vector."""

    TTC = 0
    PEDESTRIAN_SPEED = 1
    WALKING_SPEED = 2
    AV_SPEED = 3
    AV_ACCELERATION = 4
    DX = 5
    DY = 6
    PDTC = 7
    STREET_WIDTH = 8
    SIDE = 9


OBSERVATION_SIZE = len(Obs)
#: Components that the noise model disturbs: all but the side flag.
NOISY_COMPONENTS = OBSERVATION_SIZE - 1


def time_to_collision(crossing_x: float, av_x: float, av_speed: float, ttc_max: float) -> float:
    """Signed TTC [s] from the AV's centre to the crossing line, clipped to [-ttc_max, ttc_max].

    Positive while the AV approaches, negative once its centre has passed the line; an AV at
    standstill gives +ttc_max before the line and -ttc_max after it. Never inf or NaN.
    """
    distance = crossing_x - av_x
    if av_speed > 0.0:
        return min(max(distance / av_speed, -ttc_max), ttc_max)
    if distance > 0.0:
        return ttc_max
    return -ttc_max if distance < 0.0 else 0.0


def times_to_collision(
    crossing_x: np.ndarray, av_x: float, av_speed: float, ttc_max: float
) -> np.ndarray:
    """:func:`time_to_collision` for several crossing points at once [s]: the same
    divisions and clips, element by element."""
    distance = np.asarray(crossing_x, dtype=np.float64) - av_x
    if av_speed > 0.0:
        return np.minimum(np.maximum(distance / av_speed, -ttc_max), ttc_max)
    return np.where(distance > 0.0, ttc_max, np.where(distance < 0.0, -ttc_max, 0.0))


def observation_space() -> spaces.Box:
    """The space of one agent's observation: 10 float32 numbers, unbounded (noise is Gaussian)."""
    return spaces.Box(-np.inf, np.inf, shape=(OBSERVATION_SIZE,), dtype=np.float32)


def add_noise(state: np.ndarray, alpha: float | np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """z = (1 + n) * s with n ~ N(0, alpha^2) per component; the side flag stays exact.

    ``state`` has the components along its last axis (one state or a batch); ``alpha`` is a
    scalar or one value per state of the batch. Standard normals are drawn whatever alpha is
    (even 0), so the random stream, and with it every other draw, does not depend on alpha.
    """
    observed = np.array(state, dtype=np.float64, copy=True)
    add_noise_inplace(observed, np.asarray(alpha, dtype=np.float64)[..., None], rng)
    return observed


def add_noise_inplace(
    observed: np.ndarray, alpha_column: np.ndarray, rng: np.random.Generator
) -> None:
    """:func:`add_noise` on ``observed`` itself (float64, components on the last axis), with
    ``alpha_column`` already shaped to broadcast against ``observed[..., :9]``."""
    noisy = observed[..., :NOISY_COMPONENTS]
    noisy *= 1.0 + rng.standard_normal(noisy.shape) * alpha_column


class CrosswalkObservation(ObservationType):
    """highway-env observation type of one agent of the crosswalk scenario."""

    def __init__(self, env: CrosswalkEnv, agent: str, slots: SlotObservation | None = None) -> None:
        super().__init__(env)
        self.agent = agent
        self._space = slots.space() if slots is not None else observation_space()

    def space(self) -> spaces.Box:
        return self._space

    def observe(self) -> np.ndarray:
        return self.env.observe_agent(self.agent)


class CrosswalkMultiAgentObservation(ObservationType):
    """Tuple observation (av, pedestrian), in highway-env's multi-agent convention."""

    def __init__(self, env: CrosswalkEnv, slots: SlotObservation | None = None) -> None:
        super().__init__(env)
        av_space = slots.space() if slots is not None else observation_space()
        self._space = spaces.Tuple((av_space, observation_space()))

    def space(self) -> spaces.Tuple:
        return self._space

    def observe(self) -> tuple[np.ndarray, np.ndarray]:
        return self.env.observe_agent("av"), self.env.observe_agent("pedestrian")


#: What the scenario gives highway-env's ``GrayscaleObservation`` where its config is silent:
#: it has no defaults of its own, and the scene's ``scaling = None`` (fit the crossing) means
#: nothing to highway-env's viewer. 128 x 64 px at 2 px/m shows 64 m x 32 m around the AV.
GRAYSCALE_DEFAULTS: dict[str, Any] = {
    "observation_shape": (128, 64),
    "stack_size": 4,
    "weights": (0.2989, 0.5870, 0.1140),
    "scaling": 2.0,
}


class CheckedGrayscaleObservation(GrayscaleObservation):
    """highway-env's ``GrayscaleObservation``, warning once if its frames are black because
    SDL's video driver is the dummy one (its viewer then draws nothing)."""

    def observe(self) -> np.ndarray:
        from highway_crosswalk.envs.rendering import warn_if_blank

        obs = super().observe()
        warn_if_blank(obs[-1], "A GrayscaleObservation frame")
        return obs


def make_observation_type(
    env: CrosswalkEnv, controlled: str, config: Mapping[str, Any]
) -> ObservationType:
    """The observation type that ``config`` (the ``observation`` key) names.

    The paper's for any ``controlled``; highway-env's own types through its
    ``observation_factory``, observed by the AV (``controlled='av'``).
    """
    kind = config.get("type")
    if kind == CROSSWALK_OBSERVATION:
        slots = slot_observation(config)
        if controlled == "both":
            return CrosswalkMultiAgentObservation(env, slots)
        return CrosswalkObservation(env, controlled, slots if controlled == "av" else None)
    if kind not in OBSERVATION_TYPES:
        raise ValueError(f"Unknown observation type {kind!r}; allowed: {list(OBSERVATION_TYPES)}.")
    if controlled != "av":
        raise ValueError(f"Observation type {kind!r} needs controlled='av'; got {controlled!r}.")
    arguments = dict(config)
    if kind == "GrayscaleObservation":
        from highway_crosswalk.envs.rendering import use_offscreen_driver

        use_offscreen_driver()
        arguments = {**GRAYSCALE_DEFAULTS, **arguments}
        if arguments["scaling"] is None:
            arguments["scaling"] = env.config["scaling"] or GRAYSCALE_DEFAULTS["scaling"]
        return CheckedGrayscaleObservation(env, **arguments)
    return observation_factory(env, arguments)


def reset_observation_type(observation_type: ObservationType) -> None:
    """Forget what an observation type carries over from the last episode (its frame stack),
    as highway-env's own reset, which builds the type anew, does."""
    if isinstance(observation_type, GrayscaleObservation):
        observation_type.obs = np.zeros_like(observation_type.obs)  # never the one returned


# ----------------------------------------------------------------- slots (the street)


class AVFeature(IntEnum):
    """Index of each of the AV's own components at the head of a slot observation."""

    AV_SPEED = 0
    AV_ACCELERATION = 1
    STREET_WIDTH = 2
    OCCLUDER_AHEAD = 3


#: Index of the AV's goal distance, after its :class:`AVFeature` components, with
#: ``observation``'s 'goal_distance': how far its centre still is from its goal [m].
GOAL_DISTANCE = len(AVFeature)


class SlotFeature(IntEnum):
    """Index of each component within a pedestrian slot of a slot observation."""

    PRESENCE = 0
    TTC = 1
    PEDESTRIAN_SPEED = 2
    WALKING_SPEED = 3
    DX = 4
    DY = 5
    PDTC = 6
    SIDE = 7
    AGE = 8


class VehicleFeature(IntEnum):
    """Index of each component within a vehicle slot of a slot observation (``vehicles_count``):
    another vehicle's presence, its centre relative to the AV's [m] and its velocity [m/s]."""

    PRESENCE = 0
    DX = 1
    DY = 2
    VX = 3
    VY = 4


#: The farthest parked car ahead that the AV's 'occluder ahead' component reports [m]; also
#: what it reads with none ahead.
OCCLUDER_RANGE = 80.0
#: Fixed scales of the AV's components: |v_AV| m/s, |a_AV| m/s^2, b m, occluder ahead m,
#: goal distance m (the last only with 'goal_distance').
AV_FEATURE_SCALE = (20.0, 10.0, 10.0, OCCLUDER_RANGE, 80.0)
#: Fixed scales of a slot's components: presence, TTC s, |v_ped| m/s, |v_walk| m/s, dx m,
#: dy m, PDTC m, side, age s (as the paper's observation_scale where the two share one).
SLOT_FEATURE_SCALE = (1.0, 10.0, 2.0, 2.0, 80.0, 10.0, 10.0, 1.0, 10.0)
#: Fixed scales of a vehicle slot's components: presence, dx m, dy m (as a pedestrian
#: slot's), vx m/s, vy m/s (as the AV's own speed).
VEHICLE_FEATURE_SCALE = (1.0, 80.0, 10.0, 20.0, 20.0)


@dataclass(frozen=True)
class SlotObservation:
    """The AV's observation of a street with several pedestrians (``observation`` with a
    'pedestrians_count'): its own components (:class:`AVFeature`), then that many slots
    (:class:`SlotFeature`), the pedestrians it sees nearest first, absent slots zeroed, then
    ``vehicles`` slots (:class:`VehicleFeature`), the other traffic nearest first (by distance
    from the AV's centre; every vehicle is seen: vehicles are not occluded). One flat float32
    vector of ``4 + count * features + vehicles * 5`` numbers.

    Noise is the paper's, z = (1 + n) s per component, except on presence, side and age
    (exact: flags, and the AV's own clock); scaling divides by the fixed scales above.
    """

    count: int
    """Pedestrian slots (highway-env's ``vehicles_count``)."""
    unseen: str = "absent"
    """What the AV knows of a pedestrian it cannot see (one of :data:`UNSEEN_CHOICES`):
    'absent', nothing (presence 0, features zeroed: highway-env's convention), or
    'last_seen', its state when last seen, relative to the AV now, with the time since in
    the slot's age component."""
    vehicles: int = 0
    """Vehicle slots (``observation``'s 'vehicles_count'; 0: none, the AV observes no
    traffic)."""
    goal: bool = False
    """Whether the AV's own components end with its distance to its goal (``observation``'s
    'goal_distance'): without it, an AV with no pedestrian in a slot does not know where it
    is."""

    @property
    def av_size(self) -> int:
        """The AV's own components: 4, or 5 with its goal distance."""
        return len(AVFeature) + self.goal

    @property
    def features(self) -> int:
        """Components per slot: 9 with 'last_seen' (its age), else 8."""
        return len(SlotFeature) if self.unseen == "last_seen" else len(SlotFeature) - 1

    @property
    def size(self) -> int:
        return self.vehicles_start + self.vehicles * len(VehicleFeature)

    @property
    def vehicles_start(self) -> int:
        """Index of the first vehicle slot's first component."""
        return self.av_size + self.count * self.features

    def space(self) -> spaces.Box:
        return spaces.Box(-np.inf, np.inf, shape=(self.size,), dtype=np.float32)

    @cached_property  # read every step: built once (the dataclass is frozen)
    def scale(self) -> np.ndarray:
        slot = SLOT_FEATURE_SCALE[: self.features]
        vehicles = VEHICLE_FEATURE_SCALE * self.vehicles
        own = AV_FEATURE_SCALE[: self.av_size]
        return np.asarray(own + slot * self.count + vehicles, dtype=np.float64)

    @cached_property
    def noisy(self) -> np.ndarray:
        """Which components the noise disturbs."""
        slot = np.ones(self.features, dtype=bool)
        exact = [SlotFeature.PRESENCE, SlotFeature.SIDE]
        slot[[i for i in exact + [SlotFeature.AGE] if i < self.features]] = False
        vehicle = np.arange(len(VehicleFeature)) != VehicleFeature.PRESENCE
        return np.concatenate(
            [
                np.ones(self.av_size, dtype=bool),
                np.tile(slot, self.count),
                np.tile(vehicle, self.vehicles),
            ]
        )

    def state(
        self,
        av: np.ndarray,
        peds: np.ndarray,
        shown: np.ndarray,
        age: np.ndarray,
        ttc_max: float,
        traffic: np.ndarray | None = None,
    ) -> np.ndarray:
        """The noise-free observation.

        :param av: the AV's [x, y, speed, |acceleration|, street width, occluder ahead, goal
            distance].
        :param peds: per pedestrian [x, y, speed, walking speed, PDTC, side] (P, 6), as
            the AV knows it (now, or when last seen).
        :param shown: which pedestrians fill a slot (seen, or remembered).
        :param age: per pedestrian, the seconds since it was last seen (0: seen now).
        :param traffic: per traffic vehicle [x, y, vx, vy] (T, 4) [m, m/s]; None: none.
        """
        x, y, speed, accel, width, occluder = av[:6]
        out = np.zeros(self.size)
        out[:4] = (speed, accel, width, occluder)
        if self.goal:
            out[GOAL_DISTANCE] = av[6]
        dx, dy = peds[:, 0] - x, peds[:, 1] - y
        order = np.argsort(np.hypot(dx, dy), kind="stable")
        order = order[shown[order]][: self.count]
        if order.size:
            slots = out[self.av_size : self.vehicles_start].reshape(self.count, self.features)
            filled = slots[: order.size]
            filled[:, SlotFeature.PRESENCE] = 1.0
            filled[:, SlotFeature.TTC] = times_to_collision(peds[order, 0], x, speed, ttc_max)
            filled[:, SlotFeature.PEDESTRIAN_SPEED] = peds[order, 2]
            filled[:, SlotFeature.WALKING_SPEED] = peds[order, 3]
            filled[:, SlotFeature.DX] = dx[order]
            filled[:, SlotFeature.DY] = dy[order]
            filled[:, SlotFeature.PDTC] = peds[order, 4]
            filled[:, SlotFeature.SIDE] = peds[order, 5]
            if self.features > 8:
                filled[:, SlotFeature.AGE] = age[order]
        if self.vehicles and traffic is not None and len(traffic):
            rel = traffic[:, :2] - (x, y)
            nearest = np.argsort(np.hypot(rel[:, 0], rel[:, 1]), kind="stable")
            for slot, j in enumerate(nearest[: self.vehicles]):
                start = self.vehicles_start + slot * len(VehicleFeature)
                out[start : start + len(VehicleFeature)] = (1.0, *rel[j], *traffic[j, 2:])
        return out


def observation_spaces() -> list[spaces.Box]:
    """Every observation space a learner of this project can have: the paper's (10 numbers),
    then each slot observation's (1 to 8 slots, either 'unseen', 0 to 8 vehicle slots), each
    size once (all are unbounded float32 boxes: a size is a space)."""
    sizes = {
        SlotObservation(k, unseen, v, goal).size
        for unseen in UNSEEN_CHOICES
        for k in range(1, 9)
        for v in range(9)
        for goal in (False, True)
    }
    slots = [spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float32) for n in sorted(sizes)]
    return [observation_space(), *slots]


def slot_observation(config: Mapping[str, Any]) -> SlotObservation | None:
    """The AV's slot observation that an ``observation`` dict of the paper's type asks for
    (its 'pedestrians_count', 'unseen' and 'vehicles_count'), or None: the paper's 10
    numbers."""
    count = config.get("pedestrians_count")
    if count is None:
        return None
    vehicles = int(config.get("vehicles_count") or 0)
    goal = bool(config.get("goal_distance", False))
    return SlotObservation(int(count), config.get("unseen", "absent"), vehicles, goal)


def pedestrian_views(
    av: np.ndarray, peds: np.ndarray, sees_av: np.ndarray, ttc_max: float
) -> np.ndarray:
    """Each pedestrian's paper state (:class:`Obs`, shape (P, 10)), of the AV and itself;
    one who cannot see the AV reads a car far away: TTC +ttc_max, |v_AV|, |a_AV|, dx and dy 0.

    :param av: the AV's [x, y, speed, |acceleration|, street width, occluder ahead].
    :param peds: per pedestrian [x, y, speed, walking speed, PDTC, side] (P, 6).
    """
    x, y, speed, accel, width = av[:5]
    views = np.empty((len(peds), OBSERVATION_SIZE))
    views[:, Obs.TTC] = times_to_collision(peds[:, 0], x, speed, ttc_max)
    views[:, Obs.PEDESTRIAN_SPEED] = peds[:, 2]
    views[:, Obs.WALKING_SPEED] = peds[:, 3]
    views[:, Obs.AV_SPEED] = speed
    views[:, Obs.AV_ACCELERATION] = accel
    views[:, Obs.DX] = peds[:, 0] - x
    views[:, Obs.DY] = peds[:, 1] - y
    views[:, Obs.PDTC] = peds[:, 4]
    views[:, Obs.STREET_WIDTH] = width
    views[:, Obs.SIDE] = peds[:, 5]
    blind = ~sees_av
    if blind.any():
        views[blind, Obs.TTC] = ttc_max
        for column in (Obs.AV_SPEED, Obs.AV_ACCELERATION, Obs.DX, Obs.DY):
            views[blind, column] = 0.0
    return views
