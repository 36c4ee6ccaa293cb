"""The crosswalk's dynamics over arrays: N episodes' states, stepped together.

:class:`CrosswalkBatch` holds what :class:`~highway_crosswalk.envs.crosswalk_env.CrosswalkEnv`
keeps in its road users, one array entry per episode, and steps it term by term as the
reference env does (highway-env's kinematic ``Vehicle.step`` with zero steering, the
pedestrian's walk, the paper's collision test, the arrivals, the rewards), so that both give
the same numbers to the last bit. :class:`~highway_crosswalk.envs.vector_env.CrosswalkVectorEnv`
puts Gymnasium's vector API around it.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from highway_crosswalk.envs.actions import AV_ACCELERATIONS, NO_ACTION, PedestrianAction
from highway_crosswalk.envs.geometry import CROSSING_X
from highway_crosswalk.envs.observations import NOISY_COMPONENTS, OBSERVATION_SIZE, Obs
from highway_crosswalk.envs.random_streams import (
    AGENT_DRAWS,
    START_DRAWS,
    STEP_DRAWS,
    standard_normal_rows,
    uniforms,
)
from highway_crosswalk.envs.road_users import AutonomousVehicle
from highway_crosswalk.envs.street import is_default_street

#: What infos report as a time to goal not known yet [s] (as the reference env).
UNKNOWN_TIME = -1.0
#: Rows of the per-agent arrays (``obs``, ``rewards``, ``taken``).
AV_ROW, PEDESTRIAN_ROW = 0, 1
_WALK = int(PedestrianAction.WALK)


def check_paper_street(config: Mapping[str, Any]) -> None:
    """Refuse what these arrays do not hold: a street beyond the paper's (several
    pedestrians, parked cars: :class:`~highway_crosswalk.envs.batch_street.StreetBatch` holds
    it, and the vector env picks it), or slots on the paper's street."""
    slots = config["observation"].get("pedestrians_count") is not None
    if slots or not is_default_street(config):
        raise ValueError(
            "The vector engine simulates the paper's street here (CrosswalkBatch: one "
            "pedestrian, no parked cars, the 10-number observation); a street with several "
            "pedestrians or parked cars runs in batch_street.StreetBatch (gymnasium.make_vec "
            "picks it), and for a 'pedestrians_count' on the paper's street, or where only "
            "CrosswalkBatch is offered, use the reference env (gymnasium.make, "
            "engine='reference', env_engine='reference')."
        )


class CrosswalkBatch:
    """The states of N crosswalk episodes under one configuration, as arrays.

    Each array has one entry per episode (environment slot): the street ``width`` [m], the
    pedestrian's crossing ``direction`` (+1 from the left), ``goal_y`` [m], ``walking_speed``
    [m/s], ``ped_y`` [m], ``ped_speed`` [m/s], ``ped_walking``, ``ped_arrived``; the AV's
    ``av_x``, ``av_y`` [m], ``av_speed`` [m/s], ``av_acceleration`` (realised over the last
    step) and ``av_command`` (commanded) [m/s^2], ``av_arrived``; ``collision``, ``steps``
    (decisions so far), ``av_ttg`` / ``ped_ttg`` (times to goal [s], -1 until known), the
    episode ``keys`` of the random streams; per agent (rows AV, pedestrian) the actions
    ``taken`` (-1: none), the last ``rewards``, and ``obs``, both agents' observations
    (2, N, 10); ``state``, the true states (N, 10).

    :param num_envs: N.
    :param config: a validated configuration (the env's).
    """

    draws: Any = None
    """The draw layout of a street beyond the paper's
    (:class:`~highway_crosswalk.envs.random_streams.StreetDraws`); None: the paper's."""

    def __init__(self, num_envs: int, config: Mapping[str, Any]) -> None:
        self.check_street(config)
        self.num_envs = num_envs
        self.config = config
        self.dt = 1.0 / config["policy_frequency"]
        """The decision interval [s]."""
        self._sim_dt = 1.0 / config["simulation_frequency"]
        self._frames = config["simulation_frequency"] // config["policy_frequency"]
        self._speed_limit = config["speed_limit"] / 3.6
        self._scale = np.asarray(config["observation_scale"], dtype=np.float64)
        self.alphas = np.empty((2, num_envs))
        """The observation noise of each agent (rows AV, pedestrian) in each episode: the
        configuration's ``av_noise`` and ``pedestrian_noise``, or :meth:`set_noise`'s."""
        self.set_noise(slice(None), config["av_noise"], config["pedestrian_noise"])
        self._widths = np.asarray(config["street_widths"], dtype=np.float64)
        self._right = np.asarray([side == "right" for side in config["sides"]])
        self._walking_speeds = np.asarray(config["walking_speeds"], dtype=np.float64)
        self._hit_x = AutonomousVehicle.LENGTH / 2 + config["collision_margin"]
        self._hit_y = AutonomousVehicle.WIDTH / 2 + config["collision_margin"]
        self._allocate()

    def check_street(self, config: Mapping[str, Any]) -> None:
        """Refuse a street these arrays do not hold (:func:`check_paper_street`; the street's
        batch, :class:`~highway_crosswalk.envs.batch_street.StreetBatch`, holds any)."""
        check_paper_street(config)

    @property
    def av_obs(self) -> np.ndarray:
        """The AV's observations (N, 10; on a street its slots)."""
        return self.obs[AV_ROW]

    def set_noise(self, slots: np.ndarray | slice | int, av_noise: float, ped_noise: float) -> None:
        """Set the noise levels alpha_AV and alpha_ped of the episodes ``slots``."""
        self.alphas[AV_ROW, slots], self.alphas[PEDESTRIAN_ROW, slots] = av_noise, ped_noise
        self._noisy = (
            bool(np.any(self.alphas[AV_ROW] > 0.0)),
            bool(np.any(self.alphas[PEDESTRIAN_ROW] > 0.0)),
        )

    def _allocate(self) -> None:
        n = self.num_envs
        zeros, falses = (lambda: np.zeros(n)), (lambda: np.zeros(n, dtype=bool))
        self.width, self.direction, self.goal_y = zeros(), zeros(), zeros()
        self.walking_speed, self.ped_y, self.ped_speed = zeros(), zeros(), zeros()
        self.ped_x = np.full(n, CROSSING_X)  # the (first) pedestrian's crossing point [m]
        self.ped_walking, self.ped_arrived = falses(), falses()
        self.av_x, self.av_y, self.av_speed = zeros(), zeros(), zeros()
        self.av_acceleration, self.av_command, self.av_arrived = zeros(), zeros(), falses()
        self.collision, self.av_ttg, self.ped_ttg = falses(), zeros(), zeros()
        self.keys = np.zeros(n, dtype=np.uint64)
        self.steps = np.zeros(n, dtype=np.int64)
        self.taken = np.full((n, 2), NO_ACTION, dtype=np.int64)
        self.rewards = np.zeros((n, 2))
        self.state = np.zeros((n, OBSERVATION_SIZE))
        self.obs = np.zeros((2, n, OBSERVATION_SIZE), dtype=np.float32)

    def draw_starts(self, keys: np.ndarray) -> dict[str, np.ndarray]:
        """Each new episode's street width [m], side (True: right), walking speed [m/s], AV
        speed [m/s] and distance of its centre before the line [m], from its key's first
        :data:`~highway_crosswalk.envs.random_streams.START_DRAWS` numbers, as
        :func:`~highway_crosswalk.envs.road_users.draw_av_start` draws them."""
        config = self.config
        u = uniforms(keys, np.zeros(len(keys), dtype=np.uint64), START_DRAWS)

        def pick(values: np.ndarray, column: int) -> np.ndarray:
            index = np.minimum((u[:, column] * len(values)).astype(np.int64), len(values) - 1)
            return values[index]

        low, high = config["initial_speed_range"]
        ttc_low, ttc_high = config["initial_ttc_range"]
        exploring = u[:, 3] < config["exploring_starts"]
        speed_low = np.where(exploring, 0.0, low)
        speed = (speed_low + (high - speed_low) * u[:, 4]) / 3.6
        distance = (ttc_low + (ttc_high - ttc_low) * u[:, 5]) * speed
        if config["exploring_positions"] == "uniform":
            nearest, farthest = -config["av_goal_distance"], ttc_high * high / 3.6
            distance = np.where(exploring, nearest + (farthest - nearest) * u[:, 6], distance)
        else:
            distance = np.where(
                exploring, np.maximum(distance, AutonomousVehicle.LENGTH / 2), distance
            )
        return {
            "width": pick(self._widths, 0),
            "right": pick(self._right, 1),
            "walking_speed": pick(self._walking_speeds, 2),
            "av_speed": speed,
            "av_distance": distance,
        }

    def start(self, slots: np.ndarray, keys: np.ndarray) -> None:
        """Put the environments ``slots`` at the starting state of the episodes ``keys``."""
        self.keys[slots] = keys
        start = self.draw_starts(keys)
        width, right = start["width"], start["right"]
        curb = self.config["pedestrian_curb_distance"]
        self.width[slots] = width
        self.direction[slots] = np.where(right, -1.0, 1.0)
        self.ped_y[slots] = np.where(right, width + curb, -curb)
        self.goal_y[slots] = np.where(right, -curb, width + curb)
        self.walking_speed[slots] = start["walking_speed"]
        self.av_x[slots] = CROSSING_X - start["av_distance"]
        self.av_y[slots] = 0.75 * width
        self.av_speed[slots] = start["av_speed"]
        for zeroed in (self.av_acceleration, self.av_command, self.ped_speed, self.steps):
            zeroed[slots] = 0
        for flag in (self.av_arrived, self.ped_walking, self.ped_arrived, self.collision):
            flag[slots] = False
        self.av_ttg[slots] = UNKNOWN_TIME
        self.ped_ttg[slots] = UNKNOWN_TIME
        self.taken[slots] = NO_ACTION

    def true_state(self, slots: np.ndarray | slice) -> np.ndarray:
        """The noise-free state vectors s of ``slots`` (see :class:`Obs`), shape (n, 10)."""
        return self._state_rows(slots).T

    def _state_rows(self, slots: np.ndarray | slice) -> np.ndarray:
        """:meth:`true_state` component by component: shape (10, n), C-contiguous."""
        av_x, av_speed = self.av_x[slots], self.av_speed[slots]
        ttc_max = self.config["ttc_max"]
        distance = self.ped_x[slots] - av_x
        moving = av_speed > 0.0
        ttc = np.divide(distance, av_speed, out=np.zeros_like(distance), where=moving)
        np.clip(ttc, -ttc_max, ttc_max, out=ttc)
        standing = np.sign(distance) * ttc_max  # +-ttc_max before / after the line, 0 on it
        state = np.empty((OBSERVATION_SIZE, len(av_x)))
        state[Obs.TTC] = np.where(moving, ttc, standing)
        state[Obs.PEDESTRIAN_SPEED] = self.ped_speed[slots]
        state[Obs.WALKING_SPEED] = self.walking_speed[slots]
        state[Obs.AV_SPEED] = av_speed
        np.abs(self.av_acceleration[slots], out=state[Obs.AV_ACCELERATION])
        state[Obs.DX] = distance  # the pedestrian stands on its crossing line
        np.subtract(self.ped_y[slots], self.av_y[slots], out=state[Obs.DY])
        remaining = self.direction[slots] * (self.goal_y[slots] - self.ped_y[slots])
        np.maximum(remaining, 0.0, out=state[Obs.PDTC])
        state[Obs.STREET_WIDTH] = self.width[slots]
        state[Obs.SIDE] = self.direction[slots] < 0.0
        return state

    def standard_normals(self, keys: np.ndarray, steps: np.ndarray, agent: int) -> np.ndarray:
        """The noise draws n of ``agent`` (0: AV, 1: pedestrian) at step ``steps`` of the
        episodes ``keys``: shape (9, n), component by component."""
        first = START_DRAWS + steps.astype(np.uint64) * STEP_DRAWS + agent * AGENT_DRAWS
        return standard_normal_rows(keys, first, 2 * AGENT_DRAWS)[:NOISY_COMPONENTS]

    def observe(self, slots: np.ndarray | slice) -> None:
        """Both agents' observations z = (1 + n) s of the current state of ``slots``, noised
        and scaled as the reference env's (``_observe_all``), element by element the same
        products; built component by component, stored (2, n, 10)."""
        rows = self._state_rows(slots)
        self.state[slots] = rows.T
        observed = np.empty((2, *rows.shape))
        observed[:] = rows
        for agent in (AV_ROW, PEDESTRIAN_ROW):
            if self._noisy[agent]:  # with alpha 0 the factor is exactly 1: no draws needed
                noise = self.standard_normals(self.keys[slots], self.steps[slots], agent)
                observed[agent, :NOISY_COMPONENTS] *= 1.0 + noise * self.alphas[agent, slots]
        if self.config["normalize_observation"]:
            observed /= self._scale[:, None]
        self.obs[:, slots] = observed.transpose(0, 2, 1)

    def advance(
        self, av_action: np.ndarray, ped_action: np.ndarray, live: np.ndarray | None = None
    ) -> None:
        """One decision step of the environments ``live`` (a bool mask; None: all): the
        actions, the integration steps with the collision and arrival checks after each, and
        the rewards (the reference env's ``step``, term by term). The others stay as they are.
        """
        config = self.config
        av_active, ped_active = ~self.av_arrived, ~self.ped_arrived
        if live is not None:
            av_active &= live
            ped_active &= live
        for row, active, action in (
            (AV_ROW, av_active, av_action),
            (PEDESTRIAN_ROW, ped_active, ped_action),
        ):
            taken = np.where(active, action, NO_ACTION)
            self.taken[:, row] = (
                taken if live is None else np.where(live, taken, self.taken[:, row])
            )
        self.av_command = np.where(av_active, AV_ACCELERATIONS[av_action], self.av_command)
        # the pedestrian's set_walking: a walk, or a walker who may not stop where it is
        stops = config["pedestrian_stops"]
        if stops == "anywhere":
            keeps_walking = np.zeros(self.num_envs, dtype=bool)
        elif stops == "never":
            keeps_walking = self.ped_walking
        else:  # 'sidewalk': it may stop until it reaches the curb it starts behind
            near_curb = np.where(self.direction > 0.0, 0.0, self.width)
            keeps_walking = self.ped_walking & (self.direction * (self.ped_y - near_curb) >= 0.0)
        walking = ((ped_action == _WALK) | keeps_walking) & ~self.ped_arrived
        self.ped_walking = np.where(ped_active, walking, self.ped_walking)
        self.ped_speed = np.where(
            ped_active, np.where(self.ped_walking, self.walking_speed, 0.0), self.ped_speed
        )
        speeding = av_active & (self.av_speed > self._speed_limit)
        self.steps += 1 if live is None else live
        time = self.steps * self.dt
        # not collided in this step's integration
        moving = np.ones(self.num_envs, dtype=bool) if live is None else live.copy()
        for _ in range(self._frames):
            self._integrate(moving)
            self._check_events(moving, time)
        collision = self.collision
        av_reward = (
            -config["av_step_penalty"]
            - config["av_collision_penalty"] * collision
            - config["av_speeding_penalty"] * speeding
        )
        ped_reward = (
            -config["pedestrian_step_penalty"] - config["pedestrian_collision_penalty"] * collision
        )
        for row, active, reward in (
            (AV_ROW, av_active, av_reward),
            (PEDESTRIAN_ROW, ped_active, ped_reward),
        ):
            rewards = np.where(active, reward, 0.0)
            self.rewards[:, row] = (
                rewards if live is None else np.where(live, rewards, self.rewards[:, row])
            )

    def _integrate(self, moving: np.ndarray) -> None:
        """One integration step (highway-env's kinematic ``Vehicle.step`` with zero steering,
        then the AV's clamp at standstill; the pedestrian's straight walk)."""
        dt = self._sim_dt
        driving = moving & ~self.av_arrived
        speed = self.av_speed
        command = self.av_command
        fast = speed > AutonomousVehicle.MAX_SPEED
        if fast.any():  # highway-env's clip_actions above its MAX_SPEED
            command = np.where(
                fast, np.minimum(command, AutonomousVehicle.MAX_SPEED - speed), command
            )
        new_speed = np.maximum(speed + command * dt, 0.0)
        self.av_x = np.where(driving, self.av_x + speed * dt, self.av_x)
        realised = np.where(self.av_arrived, 0.0, (new_speed - speed) / dt)
        self.av_acceleration = np.where(moving, realised, self.av_acceleration)
        self.av_command = np.where(driving, command, self.av_command)  # the clip sticks
        self.av_speed = np.where(driving, new_speed, speed)
        walking = moving & ~self.ped_arrived
        self.ped_y = np.where(
            walking, self.ped_y + self.direction * self.ped_speed * dt, self.ped_y
        )

    def _check_events(self, moving: np.ndarray, time: np.ndarray) -> None:
        """After an integration step: the collision test, else the arrivals."""
        ped_y = self.ped_y
        hit = (
            moving
            & (ped_y >= 0.0)
            & (ped_y <= self.width)
            & (np.abs(CROSSING_X - self.av_x) < self._hit_x)
            & (np.abs(ped_y - self.av_y) < self._hit_y)
        )
        self.collision |= hit
        moving &= ~hit
        av_goal_x = CROSSING_X + self.config["av_goal_distance"]
        av_arrives = moving & ~self.av_arrived & (self.av_x >= av_goal_x)
        if av_arrives.any():
            self.av_arrived |= av_arrives
            self.av_speed = np.where(av_arrives, 0.0, self.av_speed)
            self.av_ttg = np.where(av_arrives, time, self.av_ttg)
        ped_arrives = moving & ~self.ped_arrived & (self.direction * (ped_y - self.goal_y) >= 0.0)
        if ped_arrives.any():
            self.ped_arrived |= ped_arrives
            self.ped_walking &= ~ped_arrives
            self.ped_speed = np.where(ped_arrives, 0.0, self.ped_speed)
            self.ped_ttg = np.where(ped_arrives, time, self.ped_ttg)

    def agents_terminated(self) -> np.ndarray:
        """Whether each agent's episode is over (N, 2): a collision, or its arrival."""
        return np.stack([self.collision | self.av_arrived, self.collision | self.ped_arrived], 1)
