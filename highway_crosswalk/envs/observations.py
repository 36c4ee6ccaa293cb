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
from enum import IntEnum
from typing import TYPE_CHECKING, Any

import numpy as np
from gymnasium import spaces
from highway_env.envs.common.observation import (
    GrayscaleObservation,
    ObservationType,
    observation_factory,
)

from highway_crosswalk.envs.config import CROSSWALK_OBSERVATION, OBSERVATION_TYPES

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

    def __init__(self, env: CrosswalkEnv, agent: str) -> None:
        super().__init__(env)
        self.agent = agent
        self._space = observation_space()

    def space(self) -> spaces.Box:
        return self._space

    def observe(self) -> np.ndarray:
        return self.env.observe_agent(self.agent)


class CrosswalkMultiAgentObservation(ObservationType):
    """Tuple observation (av, pedestrian), in highway-env's multi-agent convention."""

    def __init__(self, env: CrosswalkEnv) -> None:
        super().__init__(env)
        self._space = spaces.Tuple((observation_space(), observation_space()))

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
        if controlled == "both":
            return CrosswalkMultiAgentObservation(env)
        return CrosswalkObservation(env, controlled)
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
