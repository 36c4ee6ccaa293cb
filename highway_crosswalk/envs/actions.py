"""The agents' discrete actions, as ``IntEnum`` s and as highway-env action types."""

from __future__ import annotations

from collections.abc import Mapping
from enum import IntEnum
from typing import TYPE_CHECKING, Any

import numpy as np
from gymnasium import spaces
from highway_env.envs.common.action import ActionType, action_factory

from highway_crosswalk.envs.config import ACCELERATION_RANGE, ACTION_TYPES, CROSSWALK_ACTION

if TYPE_CHECKING:
    from highway_crosswalk.envs.crosswalk_env import CrosswalkEnv


class AVAction(IntEnum):
    """The AV's six longitudinal accelerations (the paper's U^AV)."""

    BRAKE_HARD = 0  # -9.8 m/s^2
    BRAKE = 1  # -5.8 m/s^2
    BRAKE_SOFT = 2  # -3.8 m/s^2
    COAST = 3  # 0 m/s^2
    ACCELERATE_SOFT = 4  # +1 m/s^2
    ACCELERATE = 5  # +3 m/s^2

    @property
    def acceleration(self) -> float:
        """The acceleration this action commands [m/s^2]."""
        return float(AV_ACCELERATIONS[self])


#: Acceleration of each :class:`AVAction`, by index [m/s^2].
AV_ACCELERATIONS = np.array([-9.8, -5.8, -3.8, 0.0, 1.0, 3.0])


class PedestrianAction(IntEnum):
    """The pedestrian's two actions (the paper's U^ped)."""

    WAIT = 0
    WALK = 1


#: The two agents, in the order of joint actions, observations and rewards (index 0: the AV).
AGENTS = ("av", "pedestrian")
#: Each agent's position in joint actions, observations, rewards and ``info["agents_*"]``.
AGENT_INDEX = {agent: index for index, agent in enumerate(AGENTS)}
#: What infos report as an agent's action where it took none (arrived, or at reset).
NO_ACTION = -1
#: Number of actions of each agent.
ACTIONS_BY_AGENT = {"av": len(AVAction), "pedestrian": len(PedestrianAction)}


def check_agent(name: str, agent: object) -> str:
    """``agent`` if it is one of :data:`AGENTS`, else ``ValueError`` naming ``name``."""
    if agent not in AGENTS:
        raise ValueError(f"Unknown {name} {agent!r}; allowed: {list(AGENTS)}.")
    return str(agent)


def action_space(agent: str) -> spaces.Discrete:
    """The space of ``agent`` 's actions: ``Discrete(6)`` for the AV, ``Discrete(2)`` for the
    pedestrian."""
    return spaces.Discrete(ACTIONS_BY_AGENT[check_agent("agent", agent)])


def policy_name(policy: object) -> str:
    """How errors name a policy: its class."""
    return type(policy).__name__


def check_policy_space(agent: str, policy: object) -> None:
    """Refuse a policy (a model with an ``action_space``) made for another agent: e.g. a
    pedestrian model (2 actions) given as the AV's policy (6)."""
    space = getattr(policy, "action_space", None)
    n = getattr(space, "n", None)
    if n is not None and int(n) != ACTIONS_BY_AGENT[agent]:
        raise ValueError(
            f"The {agent} policy {policy_name(policy)} acts in {int(n)} actions; the {agent} "
            f"has {ACTIONS_BY_AGENT[agent]} (is it the other agent's model?)."
        )


def check_policy_actions(agent: str, policy: object, actions: object, count: int) -> np.ndarray:
    """The actions a policy returned for ``count`` observations, as integers, if they are
    ``count`` integer actions of ``agent``; else ``ValueError`` naming the policy and what it
    returned (no rounding of 0.7 to 0, no first element of a longer array)."""
    n = ACTIONS_BY_AGENT[agent]
    array = np.asarray(actions)
    valid = (
        array.size == count
        and np.issubdtype(array.dtype, np.integer)
        and bool(np.all((array >= 0) & (array < n)))
    )
    if not valid:
        shown = repr(actions) if array.size <= 8 else f"an array of shape {array.shape}"
        raise ValueError(
            f"The {agent} policy {policy_name(policy)} returned {shown} for {count} "
            f"observation(s); expected {count} integer action(s) in [0, {n})."
        )
    return array.reshape(-1).astype(np.int64)


class AVAccelerationAction(ActionType):
    """highway-env action type of the AV: ``Discrete(6)``, one acceleration per index."""

    def __init__(self, env: CrosswalkEnv) -> None:
        super().__init__(env)
        self._space = action_space("av")

    def space(self) -> spaces.Discrete:
        return self._space

    @property
    def vehicle_class(self) -> type:
        from highway_crosswalk.envs.road_users import AutonomousVehicle

        return AutonomousVehicle

    def act(self, action: int | np.integer) -> None:
        self.env.av.set_acceleration(AV_ACCELERATIONS[int(action)])

    def get_available_actions(self) -> list[int]:
        return list(range(len(AVAction)))


class PedestrianWalkAction(ActionType):
    """highway-env action type of the pedestrian: ``Discrete(2)``, wait or walk."""

    def __init__(self, env: CrosswalkEnv) -> None:
        super().__init__(env)
        self._space = action_space("pedestrian")

    def space(self) -> spaces.Discrete:
        return self._space

    @property
    def vehicle_class(self) -> type:
        from highway_crosswalk.envs.road_users import Pedestrian

        return Pedestrian

    def act(self, action: int | np.integer) -> None:
        self.env.pedestrian.set_walking(int(action) == PedestrianAction.WALK)

    def get_available_actions(self) -> list[int]:
        return list(range(len(PedestrianAction)))


class CrosswalkMultiAgentAction(ActionType):
    """Tuple action (AV action, pedestrian action), in highway-env's multi-agent convention."""

    def __init__(self, env: CrosswalkEnv) -> None:
        super().__init__(env)
        self._space = spaces.Tuple((action_space("av"), action_space("pedestrian")))

    def space(self) -> spaces.Tuple:
        return self._space

    @property
    def vehicle_class(self) -> type:
        from highway_crosswalk.envs.road_users import AutonomousVehicle

        return AutonomousVehicle

    def act(self, action: tuple[int, int]) -> None:
        av_action, pedestrian_action = action
        self.env.av.set_acceleration(AV_ACCELERATIONS[int(av_action)])
        self.env.pedestrian.set_walking(int(pedestrian_action) == PedestrianAction.WALK)

    def get_available_actions(self) -> list[tuple[int, int]]:
        return [(a, p) for a in range(len(AVAction)) for p in range(len(PedestrianAction))]


def make_action_type(env: CrosswalkEnv, controlled: str, config: Mapping[str, Any]) -> ActionType:
    """The action type that ``config`` (the ``action`` key) names.

    The paper's discrete actions for any ``controlled``; highway-env's ``ContinuousAction``
    through its ``action_factory`` for the AV (``controlled='av'``), acceleration only, on the
    paper's range unless ``acceleration_range`` narrows it.
    """
    kind = config.get("type")
    if kind == CROSSWALK_ACTION:
        if controlled == "av":
            return AVAccelerationAction(env)
        if controlled == "pedestrian":
            return PedestrianWalkAction(env)
        return CrosswalkMultiAgentAction(env)
    if kind not in ACTION_TYPES:
        raise ValueError(f"Unknown action type {kind!r}; allowed: {list(ACTION_TYPES)}.")
    if controlled != "av":
        raise ValueError(f"Action type {kind!r} needs controlled='av'; got {controlled!r}.")
    return action_factory(
        env, {"acceleration_range": ACCELERATION_RANGE, "lateral": False, **config}
    )


def checked_discrete_action(action: Any, n: int, who: str) -> int:
    """The action as an int in [0, n); also takes numpy integers and one-element integer
    arrays (what SB3's ``predict`` returns). Anything else raises ``ValueError``."""
    if isinstance(action, (int, np.integer)) and not isinstance(action, bool):
        index = int(action)
    else:
        array = np.asarray(action) if action is not None else np.asarray([])
        if array.size != 1 or not np.issubdtype(array.dtype, np.integer):
            raise ValueError(f"Invalid {who} action {action!r}; expected an integer in [0, {n}).")
        index = int(array.reshape(-1)[0])
    if not 0 <= index < n:
        raise ValueError(f"Invalid {who} action {action!r}; expected an integer in [0, {n}).")
    return index


def checked_continuous_action(action: Any) -> np.ndarray:
    """A ``ContinuousAction`` of the AV as a float array of shape (1,), if ``action`` is one
    finite number (a scalar or a one-element array); else ``ValueError``."""
    try:
        array = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError):
        array = np.asarray([])
    if array.size != 1 or not np.all(np.isfinite(array)):
        raise ValueError(
            f"Invalid AV action {action!r}; expected one finite number in [-1, 1] "
            "(ContinuousAction, mapped onto the acceleration range)."
        )
    return array.reshape(1)
