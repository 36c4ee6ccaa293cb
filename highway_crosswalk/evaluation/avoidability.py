"""Was a collision the AV's failure? The physical avoidability test of a pedestrian's step-out.

A pedestrian who steps out when the AV can neither stop nor pass is not the AV's failure
(Euro NCAP judges its pedestrian tests the same way). A collision is **avoidable** when, at
the moment the pedestrian last started walking before it (its last ``wait`` -> ``walk``),
the AV, reacting one decision step later, could either

- **stop**: brake at its strongest deceleration and halt with its footprint grown by eta
  still short of the crossing line,

      dx - (L/2 + eta) >= v * tau + D(v),

  with D(v) the braking distance at a_max as the environment integrates it (explicit Euler
  steps of dt = 1 / ``simulation_frequency``: D(v) = dt * sum_k max(v - k a_max dt, 0), about
  v^2 / (2 a_max) + v dt / 2),

- or **clear**: drive on at its current speed and have its grown rear past the crossing line
  before the pedestrian, walking at v_walk, enters the AV's grown footprint laterally,

      (dx + L/2 + eta) / v <= (|dy| - (W/2 + eta)) / v_walk,

or when the pedestrian was walking away from the AV's lane (it had already crossed it).
Here dx, dy are the pedestrian's position relative to the AV's centre, v the AV's speed,
tau the decision interval (the AV sees the pedestrian walk one step after it starts), a_max
= 9.8 m/s^2 the AV's hardest braking, L x W = 5 m x 2 m its footprint and eta the collision
margin. Otherwise the collision is **unavoidable**.

The test reads the true (noise-free) state vector at that moment (:class:`Obs` layout), so
it is a property of the situation the pedestrian created, not of the AV's policy. It is
generous where the AV could have escaped by accelerating (counted unavoidable) and strict
where the AV's noisy view (alpha_AV) hid the start; both are rare at the paper's alpha_AV.
"""

from __future__ import annotations

import numpy as np

from highway_crosswalk.envs.actions import AV_ACCELERATIONS
from highway_crosswalk.envs.config import default_config
from highway_crosswalk.envs.observations import Obs
from highway_crosswalk.envs.road_users import AutonomousVehicle

#: [m/s^2] the AV's hardest braking (its strongest deceleration action).
MAX_DECELERATION = float(-AV_ACCELERATIONS.min())
#: [s] the AV's reaction time: one decision step (1 / ``policy_frequency``).
REACTION_TIME = 1.0 / default_config()["policy_frequency"]


#: [s] the environment's integration step (1 / ``simulation_frequency``).
INTEGRATION_STEP = 1.0 / default_config()["simulation_frequency"]


def braking_distance(speed: np.ndarray | float, dt: float = INTEGRATION_STEP) -> np.ndarray:
    """[m] how far an AV at ``speed`` [m/s] travels braking at :data:`MAX_DECELERATION` until
    it stands, integrated as the environment does (the position advances by the speed before
    each step's update, the speed clamped at 0): ``dt * sum_k max(v - k * a_max * dt, 0)``."""
    speed = np.maximum(np.asarray(speed, dtype=np.float64), 0.0)
    drop = MAX_DECELERATION * dt
    steps = np.ceil(speed / drop)  # integration steps until it stands
    return dt * (steps * speed - drop * steps * (steps - 1) / 2.0)


def stopping_distance(
    speed: np.ndarray | float,
    reaction_time: float = REACTION_TIME,
    dt: float = INTEGRATION_STEP,
) -> np.ndarray:
    """[m] how far an AV at ``speed`` [m/s] travels before it halts: one reaction step at its
    speed, then :func:`braking_distance`."""
    speed = np.asarray(speed, dtype=np.float64)
    return speed * reaction_time + braking_distance(speed, dt)


def avoidable(
    walk_state: np.ndarray,
    collision_margin: float,
    reaction_time: float = REACTION_TIME,
    av_length: float = AutonomousVehicle.LENGTH,
    av_width: float = AutonomousVehicle.WIDTH,
    dt: float = INTEGRATION_STEP,
) -> np.ndarray:
    """Whether the AV could have avoided a pedestrian who started walking in state
    ``walk_state`` (see the module's test): one flag per state.

    :param walk_state: true state vectors (shape (10,) or (n, 10), :class:`Obs` layout) at
        the pedestrian's last walk start; rows of NaN (no walk start) give False.
    :param collision_margin: eta [m] of the episode (0.5 m in evaluation).
    :param reaction_time: tau [s] (default: one decision step, 0.1 s).
    :param av_length: the AV's length L [m] (highway-env's 5 m).
    :param av_width: the AV's width W [m] (highway-env's 2 m).
    :param dt: the integration step [s] (default 1 / the default ``simulation_frequency``).
    """
    state = np.atleast_2d(np.asarray(walk_state, dtype=np.float64))
    dx, dy = state[:, Obs.DX], state[:, Obs.DY]
    speed, walking_speed = state[:, Obs.AV_SPEED], state[:, Obs.WALKING_SPEED]
    # side 0 (left): the pedestrian walks towards +y; side 1 (right): towards -y
    direction = np.where(state[:, Obs.SIDE] > 0.5, -1.0, 1.0)
    half_length = av_length / 2.0 + collision_margin
    half_width = av_width / 2.0 + collision_margin
    with np.errstate(invalid="ignore", divide="ignore"):
        can_stop = dx - half_length >= stopping_distance(speed, reaction_time, dt)
        walking_away = (dy * direction > 0.0) & (np.abs(dy) >= half_width)
        time_to_lane = np.maximum(np.abs(dy) - half_width, 0.0) / walking_speed
        rear_past = dx + half_length <= 0.0
        time_to_clear = np.where(speed > 0.0, (dx + half_length) / speed, np.inf)
        can_clear = rear_past | (time_to_clear <= time_to_lane)
    result = can_stop | walking_away | can_clear
    return result & ~np.isnan(state).any(axis=1)


__all__ = [
    "INTEGRATION_STEP",
    "MAX_DECELERATION",
    "REACTION_TIME",
    "avoidable",
    "braking_distance",
    "stopping_distance",
]
