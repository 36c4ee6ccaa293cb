"""The level-1 (rule) policies, with stable-baselines3's ``predict`` signature.

A rule acts on its agent's (noisy, scaled) observation exactly as a learner does, so a rule and
a trained model plug into the same places: the environment's ``av_policy`` /
``pedestrian_policy`` keys, evaluation, videos. ``predict`` takes one observation or a batch.

Both rules are stateless: "once walking, the rule pedestrian keeps walking" is read off the
observation, since a walking pedestrian's observed speed (1 + n) * v_walk is never exactly 0.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from highway_env.vehicle.behavior import IDMVehicle

from highway_crosswalk.envs.actions import AV_ACCELERATIONS, PedestrianAction
from highway_crosswalk.envs.config import (
    BEST_RESPONSE,
    CAUTIOUS,
    DEFAULT_OBSERVATION_SCALE,
    TTC_RULE,
    default_config,
)
from highway_crosswalk.envs.observations import (
    AVFeature,
    Obs,
    SlotFeature,
    SlotObservation,
    VehicleFeature,
    slot_observation,
)
from highway_crosswalk.envs.road_users import AutonomousVehicle

_DEFAULTS = default_config()


class RulePolicy:
    """Shared plumbing of the rules: un-scaling observations and SB3's ``predict`` shape rules.

    :param observation_scale: the constants the environment divides observations by
        (``observation_scale`` in the env config; default: the env's default), one per
        component: their number is the observation's size (10, or a street's slots).
    :param normalized: whether observations arrive scaled (``normalize_observation``, default True).
    """

    def __init__(
        self,
        observation_scale: Sequence[float] = DEFAULT_OBSERVATION_SCALE,
        normalized: bool = True,
    ) -> None:
        scale = np.asarray(observation_scale, dtype=np.float64)
        self.scale = scale if normalized else np.ones(scale.size)
        self._scale = self.scale.tolist()  # as Python floats, for act_one

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """Actions for one observation (shape (10,), or a street's slots) or a batch (n, 10).

        Same signature and return as SB3's ``BaseAlgorithm.predict``; rules are deterministic,
        so ``deterministic`` is ignored and ``state`` is passed through.
        """
        obs = np.asarray(observation, dtype=np.float64)
        size = self.scale.size
        if obs.shape[-1] != size or obs.ndim not in (1, 2):
            raise ValueError(
                f"{type(self).__name__}.predict expects an observation of shape ({size},) or "
                f"(n, {size}); got shape {obs.shape}."
            )
        physical = np.atleast_2d(obs) * self.scale
        actions = self._act(physical)
        return (actions[0] if obs.ndim == 1 else actions), state

    def act_many(self, observations: np.ndarray) -> np.ndarray:
        """The actions for a batch of observations (n, 10), as ``predict`` gives them, without
        its checks: what a street calls for its rule-driven pedestrians every step."""
        return self._act(np.asarray(observations, dtype=np.float64) * self.scale)

    def act_one(self, observation: np.ndarray) -> int:
        """The action for one observation (shape (10,)), as ``predict`` gives it, without its
        checks and batching: what the environment calls for a rule-driven agent every step."""
        physical = np.asarray(observation, dtype=np.float64)[None, :] * self.scale
        return int(self._act(physical)[0])

    def _act(self, physical: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    @classmethod
    def from_config(cls, config: Mapping[str, Any]) -> RulePolicy:
        """The rule matched to an environment configuration (scale, limits, time step)."""
        raise NotImplementedError


class PedestrianTTCRule(RulePolicy):
    """The level-1 pedestrian: walk once the observed TTC >= 3 s or once the AV has passed the
    crossing by 4 m; wait otherwise. Once walking it keeps walking to its goal.

    :param ttc_threshold: walk at an observed TTC at or above this [s] (paper: 3 s).
    :param passed_distance: walk once the AV's centre is this far past the crossing [m]
        (paper: 4 m).
    """

    def __init__(
        self,
        observation_scale: Sequence[float] = DEFAULT_OBSERVATION_SCALE,
        normalized: bool = True,
        ttc_threshold: float = 3.0,
        passed_distance: float = 4.0,
    ) -> None:
        super().__init__(observation_scale, normalized)
        self.ttc_threshold = float(ttc_threshold)
        self.passed_distance = float(passed_distance)

    def _act(self, physical: np.ndarray) -> np.ndarray:
        already_walking = physical[:, Obs.PEDESTRIAN_SPEED] != 0.0
        safe_gap = physical[:, Obs.TTC] >= self.ttc_threshold
        # dx = x_ped - x_AV and the pedestrian stands on the crossing line, so the AV's centre
        # is -dx past the crossing.
        av_passed = -physical[:, Obs.DX] >= self.passed_distance
        walk = already_walking | safe_gap | av_passed
        return np.where(walk, PedestrianAction.WALK, PedestrianAction.WAIT).astype(np.int64)

    def act_one(self, observation: np.ndarray) -> int:
        # _act's three tests on Python floats (the same float64 products), some ten times
        # faster than the batched path for the one observation of an environment step
        obs, scale = observation.tolist(), self._scale
        walk = (
            obs[Obs.PEDESTRIAN_SPEED] * scale[Obs.PEDESTRIAN_SPEED] != 0.0
            or obs[Obs.TTC] * scale[Obs.TTC] >= self.ttc_threshold
            or -(obs[Obs.DX] * scale[Obs.DX]) >= self.passed_distance
        )
        return int(PedestrianAction.WALK if walk else PedestrianAction.WAIT)

    @classmethod
    def from_config(cls, config: Mapping[str, Any]) -> PedestrianTTCRule:
        return cls(config["observation_scale"], config["normalize_observation"])


class WalkAtOncePedestrian(RulePolicy):
    """A pedestrian who walks from the first step, whatever the car does (and never stops).

    It tests the AV's reaction to a pedestrian who steps out at the episode's start, when
    the AV is 1 to 5 s (TTC_init) before the crossing.
    """

    def _act(self, physical: np.ndarray) -> np.ndarray:
        return np.full(len(physical), PedestrianAction.WALK, dtype=np.int64)

    def act_one(self, observation: np.ndarray) -> int:
        return int(PedestrianAction.WALK)

    @classmethod
    def from_config(cls, config: Mapping[str, Any]) -> WalkAtOncePedestrian:
        return cls(config["observation_scale"], config["normalize_observation"])


class StochasticPedestrian(RulePolicy):
    """Shared plumbing of the pedestrians who act on chance, not on the car: a uniform draw
    per decision, from the policy's own seeded generator (``predict``) or from the caller
    (:meth:`act_with`, e.g. a training engine's counter-based stream, so that a run does not
    depend on the batch it is in).

    The behaviour is a two-state Markov chain read off the observation (a walking
    pedestrian's observed speed is never exactly 0): a waiting pedestrian starts with
    probability ``1 - exp(-dt / mean_wait)`` per decision, a walking one stops with
    probability ``1 - exp(-dt / mean_walk)`` (never, for ``mean_walk=inf``). The waits and walks
    are thus exponential with those means [s].

    :param mean_wait: mean time before a waiting pedestrian starts [s] (> 0; default: the
        class's :attr:`MEAN_WAIT`).
    :param mean_walk: mean time a walking pedestrian walks before it stops [s] (> 0; inf:
        it never stops once it walks; default: the class's :attr:`MEAN_WALK`).
    :param dt: the decision interval [s] (1 / env config ``policy_frequency``, paper: 0.1 s).
    :param seed: seed of the generator ``predict`` draws from (None: fresh entropy).
    """

    MEAN_WAIT = 2.0  # [s] default mean wait before a start
    MEAN_WALK = math.inf  # [s] default mean walk before a stop (inf: never stops)

    def __init__(
        self,
        observation_scale: Sequence[float] = DEFAULT_OBSERVATION_SCALE,
        normalized: bool = True,
        mean_wait: float | None = None,
        mean_walk: float | None = None,
        dt: float = 1.0 / _DEFAULTS["policy_frequency"],
        seed: int | None = None,
    ) -> None:
        super().__init__(observation_scale, normalized)
        mean_wait = self.MEAN_WAIT if mean_wait is None else mean_wait
        mean_walk = self.MEAN_WALK if mean_walk is None else mean_walk
        for name, value in (("mean_wait", mean_wait), ("mean_walk", mean_walk), ("dt", dt)):
            if not float(value) > 0.0:
                raise ValueError(f"{name} must be > 0 [s]; got {value!r}.")
        self.mean_wait, self.mean_walk, self.dt = float(mean_wait), float(mean_walk), float(dt)
        self.start_probability = -math.expm1(-self.dt / self.mean_wait)
        self.stop_probability = -math.expm1(-self.dt / self.mean_walk)
        self.rng = np.random.default_rng(seed)

    def reseed(self, seed: int | None) -> None:
        """Restart ``predict``'s generator from ``seed`` (a cross-play does so in every cell)."""
        self.rng = np.random.default_rng(seed)

    def _act(self, physical: np.ndarray) -> np.ndarray:
        return self.act_with(physical, self.rng.random(len(physical)))

    def act_one(self, observation: np.ndarray) -> int:
        physical = np.asarray(observation, dtype=np.float64)[None, :] * self.scale
        return int(self._act(physical)[0])

    def act_with(self, physical: np.ndarray, uniforms: np.ndarray) -> np.ndarray:
        """The actions for un-scaled observations ``physical`` (n, 10), given one uniform
        draw in [0, 1) per row."""
        walking = physical[:, Obs.PEDESTRIAN_SPEED] != 0.0
        walk = np.where(
            walking, uniforms >= self.stop_probability, uniforms < self.start_probability
        )
        return np.where(walk, PedestrianAction.WALK, PedestrianAction.WAIT).astype(np.int64)

    @classmethod
    def from_config(cls, config: Mapping[str, Any]) -> StochasticPedestrian:
        return cls(
            config["observation_scale"],
            config["normalize_observation"],
            dt=1.0 / config["policy_frequency"],
        )


class RandomStartPedestrian(StochasticPedestrian):
    """A pedestrian who starts at a random moment regardless of the car (exponential wait,
    mean ``mean_wait``, default 2 s) and then walks to its goal without stopping."""


class HesitantPedestrian(StochasticPedestrian):
    """A pedestrian who hesitates: starts, stops, starts again, regardless of the car (waits
    of mean ``mean_wait``, default 1 s, walks of mean ``mean_walk``, default 1.5 s), on the
    sidewalk and on the street alike."""

    MEAN_WAIT = 1.0  # [s]
    MEAN_WALK = 1.5  # [s]


def closest_action(speed: np.ndarray, target: np.ndarray, dt: float) -> np.ndarray:
    """The AV action whose speed after one step, v + a dt, is closest to ``target`` [m/s]
    (the first such action on a tie), for a batch of speeds ``speed`` [m/s]."""
    next_speeds = speed[:, None] + AV_ACCELERATIONS[None, :] * dt
    return np.argmin(np.abs(next_speeds - target[:, None]), axis=1).astype(np.int64)


class AVBestResponse(RulePolicy):
    """The level-1 AV: the best response to a crossing pedestrian.

    While the pedestrian walks and is still ahead of the AV's front, the best speed is
    v_best = d_low / dt_ped, with d_low the longitudinal distance from the AV's front to the
    pedestrian and dt_ped = PDTC / v_walk the pedestrian's remaining crossing time; otherwise
    v_best = v_limit. The AV takes the action whose speed after one step, v + a * dt, is
    closest to v_best (the first such action on a tie).

    :param speed_limit: v_limit [km/h] (env config ``speed_limit``, paper: 50 km/h).
    :param dt: the decision interval [s] (1 / env config ``policy_frequency``, paper: 0.1 s).
    :param av_length: the AV's length [m], to measure from its front (highway-env's 5 m).
    """

    def __init__(
        self,
        observation_scale: Sequence[float] = DEFAULT_OBSERVATION_SCALE,
        normalized: bool = True,
        speed_limit: float = _DEFAULTS["speed_limit"],
        dt: float = 1.0 / _DEFAULTS["policy_frequency"],
        av_length: float = AutonomousVehicle.LENGTH,
    ) -> None:
        super().__init__(observation_scale, normalized)
        self.speed_limit = float(speed_limit) / 3.6  # [m/s]
        self.dt = float(dt)
        self.av_length = float(av_length)

    def best_speed(self, physical: np.ndarray) -> np.ndarray:
        """v_best [m/s] for a batch of un-scaled observations."""
        walking = physical[:, Obs.PEDESTRIAN_SPEED] != 0.0
        d_low = physical[:, Obs.DX] - self.av_length / 2
        with np.errstate(divide="ignore", invalid="ignore"):
            crossing_time = physical[:, Obs.PDTC] / physical[:, Obs.WALKING_SPEED]
            yielding = walking & (d_low > 0.0) & (crossing_time > 0.0)
            return np.where(
                yielding, d_low / np.where(yielding, crossing_time, 1.0), self.speed_limit
            )

    def _act(self, physical: np.ndarray) -> np.ndarray:
        return closest_action(physical[:, Obs.AV_SPEED], self.best_speed(physical), self.dt)

    @classmethod
    def from_config(cls, config: Mapping[str, Any]) -> AVBestResponse:
        return cls(
            config["observation_scale"],
            config["normalize_observation"],
            speed_limit=config["speed_limit"],
            dt=1.0 / config["policy_frequency"],
        )


class CautiousAV(RulePolicy):
    """The level-1 AV of a street with several pedestrians and parked cars: the careful
    driver's rule, on the AV's slot observation (SB3's ``predict`` signature).

    Its target speed is the least of v_limit; for each walking pedestrian it sees that is in
    or heading into its lane ahead, the speed at which its front (plus ``margin``) reaches the
    pedestrian's line just as the pedestrian has cleared the lane (its footprint, plus
    ``margin``, on the far side): the best response (:class:`AVBestResponse`) to the
    pedestrian's passage through the AV's lane, where it can still stop short of that line;
    0 where it can still stop within half the margin; else it drives on, as the paper's best
    response does once past the line (stopping would leave it in the pedestrian's path); and,
    while the far end of a parked car lies within ``caution_distance`` ahead (the slot
    observation's occluder-ahead component), ``cautious_speed``: where a hidden pedestrian
    may step out, it drives at a speed it can stop from; with vehicle slots
    (``vehicles_count``), the speed highway-env's IDM (:class:`~highway_env.vehicle.behavior.
    IDMVehicle`'s parameters, v_limit as its desired speed) reaches in one step behind the
    nearest vehicle ahead in its lane (:meth:`following_speed`). It takes the action whose
    speed after one step is closest to the target (the first on a tie).

    :param slots: the AV's slot observation (``observation``'s 'pedestrians_count').
    :param normalized: whether observations arrive scaled (``normalize_observation``).
    :param speed_limit: v_limit [km/h] (env config ``speed_limit``).
    :param dt: the decision interval [s] (1 / ``policy_frequency``).
    :param cautious_speed: its speed near parked cars [km/h] (default 30 km/h, the usual
        urban speed limit of a residential zone: from it the AV stops within 4.4 m at
        -9.8 m/s^2 plus a 0.1 s step).
    :param caution_distance: how far ahead a parked car's far end slows it [m] (default 20
        m: about the stopping distance at 50 km/h with -5.8 m/s^2).
    :param margin: the clearance it keeps from a pedestrian, along and across [m] (default
        1 m: the evaluation's collision margin eta, 0.5 m, twice).
    """

    def __init__(
        self,
        slots: SlotObservation,
        normalized: bool = True,
        speed_limit: float = _DEFAULTS["speed_limit"],
        dt: float = 1.0 / _DEFAULTS["policy_frequency"],
        cautious_speed: float = 30.0,
        caution_distance: float = 20.0,
        margin: float = 1.0,
    ) -> None:
        super().__init__(slots.scale, normalized)
        self.slots = slots
        self.margin = float(margin)
        self.speed_limit = float(speed_limit) / 3.6  # [m/s]
        self.dt = float(dt)
        self.cautious_speed = float(cautious_speed) / 3.6  # [m/s]
        self.caution_distance = float(caution_distance)
        self.av_length = AutonomousVehicle.LENGTH

    def target_speed(self, physical: np.ndarray) -> np.ndarray:
        """The target speed [m/s] for a batch of un-scaled slot observations."""
        n_av, width = self.slots.av_size, self.slots.features
        pedestrians = physical[:, n_av : self.slots.vehicles_start]
        slots = pedestrians.reshape(len(physical), self.slots.count, width)
        walking = (slots[..., SlotFeature.PRESENCE] > 0.5) & (
            slots[..., SlotFeature.PEDESTRIAN_SPEED] != 0.0
        )
        # the pedestrian walks towards +y from the left sidewalk (side 0), -y from the right
        heading = np.where(slots[..., SlotFeature.SIDE] > 0.5, -1.0, 1.0)
        # how far it still walks until its point is a margin beyond the AV's far side
        to_clear = AutonomousVehicle.WIDTH / 2 + self.margin - heading * slots[..., SlotFeature.DY]
        gap = slots[..., SlotFeature.DX] - self.av_length / 2 - self.margin
        # where it can no longer stop short of the pedestrian's line (one step, then its
        # hardest braking), stopping would leave it standing in the pedestrian's path: it
        # drives on, as the paper's best response does once its front has passed the line
        speed = physical[:, AVFeature.AV_SPEED, None]
        stopping = speed * self.dt + speed**2 / (2 * -AV_ACCELERATIONS.min())
        # too close for the best response but not for a stop short of the margin's half
        halting = (
            walking & (to_clear > 0.0) & (gap < stopping) & (gap + self.margin / 2 >= stopping)
        )
        with np.errstate(divide="ignore", invalid="ignore"):
            clear_time = to_clear / slots[..., SlotFeature.WALKING_SPEED]
            yielding = walking & (to_clear > 0.0) & (gap >= stopping)
            v_best = np.where(yielding, gap / np.where(yielding, clear_time, 1.0), np.inf)
        v_best[halting] = 0.0
        target = np.minimum(v_best.min(axis=1), self.speed_limit)
        near = physical[:, AVFeature.OCCLUDER_AHEAD] < self.caution_distance
        if self.slots.vehicles:
            target = np.minimum(target, self.following_speed(physical))
        return np.where(near, np.minimum(target, self.cautious_speed), target)

    def following_speed(self, physical: np.ndarray) -> np.ndarray:
        """v + a_IDM dt [m/s], at least 0, behind the nearest vehicle ahead in the AV's lane
        (a vehicle slot with dx > 0 and |dy| under half a lane, b / 4): highway-env's IDM
        acceleration towards it, its gap measured centre to centre as highway-env's is; inf
        where no vehicle is ahead in the lane."""
        n, start, width = len(physical), self.slots.vehicles_start, len(VehicleFeature)
        cars = physical[:, start : start + self.slots.vehicles * width].reshape(n, -1, width)
        half_lane = physical[:, AVFeature.STREET_WIDTH, None] / 4
        ahead = (
            (cars[..., VehicleFeature.PRESENCE] > 0.5)
            & (cars[..., VehicleFeature.DX] > 0.0)
            & (np.abs(cars[..., VehicleFeature.DY]) < half_lane)
        )
        gap = np.where(ahead, cars[..., VehicleFeature.DX], np.inf)
        nearest = np.argmin(gap, axis=1)
        d = gap[np.arange(n), nearest]
        v_lead = cars[np.arange(n), nearest, VehicleFeature.VX]
        v = physical[:, AVFeature.AV_SPEED]
        idm = IDMVehicle
        ab = -idm.COMFORT_ACC_MAX * idm.COMFORT_ACC_MIN
        wanted = idm.DISTANCE_WANTED + v * idm.TIME_WANTED + v * (v - v_lead) / (2 * np.sqrt(ab))
        with np.errstate(divide="ignore", invalid="ignore"):
            free = 1.0 - np.power(np.maximum(v, 0.0) / self.speed_limit, idm.DELTA)
            accel = idm.COMFORT_ACC_MAX * (free - np.square(wanted / d))
        return np.where(np.isfinite(d), np.maximum(v + accel * self.dt, 0.0), np.inf)

    def _act(self, physical: np.ndarray) -> np.ndarray:
        speed = physical[:, AVFeature.AV_SPEED]
        return closest_action(speed, self.target_speed(physical), self.dt)

    @classmethod
    def from_config(cls, config: Mapping[str, Any]) -> CautiousAV:
        slots = slot_observation(config["observation"])
        if slots is None:
            raise ValueError(
                "The 'cautious' AV rule reads the slot observation: set observation "
                "{'type': 'CrosswalkObservation', 'pedestrians_count': K}."
            )
        return cls(
            slots,
            config["normalize_observation"],
            speed_limit=config["speed_limit"],
            dt=1.0 / config["policy_frequency"],
        )


class NearestPedestrianView:
    """A policy of the paper's 10-number observation (a paper AV, a rule) driven on a street
    with several pedestrians: each step it sees the nearest pedestrian of the AV's slot
    observation as the paper's observation, and nothing of the others or the parked cars.
    With no pedestrian in sight it sees one who has crossed, far ahead.

    The slot components share the paper's scales (:data:`~highway_crosswalk.envs.observations.
    SLOT_FEATURE_SCALE`), so a scaled slot maps onto a scaled paper observation as it is.

    :param policy: the paper-observation policy (SB3's ``predict``).
    :param slots: the AV's slot observation.
    :param normalized: whether observations arrive scaled.
    """

    def __init__(self, policy: Any, slots: SlotObservation, normalized: bool = True) -> None:
        self.policy = policy
        self.slots = slots
        self.normalized = normalized
        #: A scaled or physical 'nobody in sight' pedestrian: TTC_max 10 s, far ahead (80 m).
        far = np.array([10.0, 0.0, 1.4, 0.0, 0.0, 80.0, 0.0, 0.0, 0.0, 0.0])
        self._far = far / np.asarray(DEFAULT_OBSERVATION_SCALE) if normalized else far

    @property
    def action_space(self) -> Any:
        return getattr(self.policy, "action_space", None)

    def paper_view(self, observation: np.ndarray) -> np.ndarray:
        """The paper observation(s) of the nearest pedestrian, (n, 10)."""
        obs = np.atleast_2d(np.asarray(observation, dtype=np.float32))
        view = np.tile(self._far.astype(np.float32), (len(obs), 1))
        first = obs[:, self.slots.av_size :]
        seen = first[:, SlotFeature.PRESENCE] > 0.5
        pairs = (
            (Obs.TTC, SlotFeature.TTC),
            (Obs.PEDESTRIAN_SPEED, SlotFeature.PEDESTRIAN_SPEED),
            (Obs.WALKING_SPEED, SlotFeature.WALKING_SPEED),
            (Obs.DX, SlotFeature.DX),
            (Obs.DY, SlotFeature.DY),
            (Obs.PDTC, SlotFeature.PDTC),
            (Obs.SIDE, SlotFeature.SIDE),
        )
        for paper, slot in pairs:
            view[seen, paper] = first[seen, slot]
        view[:, Obs.AV_SPEED] = obs[:, AVFeature.AV_SPEED]
        view[:, Obs.AV_ACCELERATION] = obs[:, AVFeature.AV_ACCELERATION]
        view[:, Obs.STREET_WIDTH] = obs[:, AVFeature.STREET_WIDTH]
        return view

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        single = np.asarray(observation).ndim == 1
        actions, state = self.policy.predict(
            self.paper_view(observation), state, episode_start, deterministic
        )
        actions = np.asarray(actions)
        return (actions.reshape(-1)[0] if single else actions), state


def street_rule(agent: str, name: str, config: Mapping[str, Any]) -> str:
    """The rule a setting's ``name`` stands for under ``config``: on a street observed through
    slots, the AV's best response is the cautious rule (its extension to several pedestrians
    and parked cars); otherwise ``name`` itself."""
    if agent == "av" and name == BEST_RESPONSE:
        if slot_observation(config.get("observation", {})) is not None:
            return CAUTIOUS
    return name


def on_street(av_policy: Any, config: Mapping[str, Any]) -> Any:
    """``av_policy``, or, where ``config``'s AV observes slots and the policy observes the
    paper's 10 numbers (a paper AV), the policy seeing the nearest pedestrian
    (:class:`NearestPedestrianView`)."""
    slots = slot_observation(config.get("observation", {}))
    space = getattr(av_policy, "observation_space", None)
    if slots is None or getattr(space, "shape", None) != (len(Obs),):
        return av_policy
    return NearestPedestrianView(av_policy, slots, config.get("normalize_observation", True))


#: Rule classes by the names the env config's ``av_policy`` / ``pedestrian_policy`` accept.
AV_RULE_CLASSES: dict[str, type[RulePolicy]] = {
    BEST_RESPONSE: AVBestResponse,
    CAUTIOUS: CautiousAV,
}
PEDESTRIAN_RULE_CLASSES: dict[str, type[RulePolicy]] = {TTC_RULE: PedestrianTTCRule}


def make_rule(agent: str, name: str, config: Mapping[str, Any]) -> RulePolicy:
    """The rule called ``name`` for ``agent`` ('av' or 'pedestrian'), matched to ``config``."""
    classes = AV_RULE_CLASSES if agent == "av" else PEDESTRIAN_RULE_CLASSES
    if name not in classes:
        raise ValueError(f"Unknown {agent} rule {name!r}; allowed: {sorted(classes)}.")
    observation = config.get("observation", {})
    if agent == "av" and name != CAUTIOUS and slot_observation(observation) is not None:
        raise ValueError(
            f"The AV rule {name!r} reads the paper's 10-number observation; with slots "
            f"(observation {dict(observation)!r}) the AV's rule is {CAUTIOUS!r}."
        )
    return classes[name].from_config(config)
