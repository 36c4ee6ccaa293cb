"""What a step of the crosswalk environment reports in its info.

Every key keeps one type and shape from step to step (-1.0 for a time not known yet, -1 for
an agent that did not act), as Gymnasium's vector envs need to stack infos; the keys are
listed in :class:`~highway_crosswalk.envs.crosswalk_env.CrosswalkEnv`'s docstring.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from highway_crosswalk.envs.actions import NO_ACTION
from highway_crosswalk.envs.observations import Obs

if TYPE_CHECKING:
    from highway_crosswalk.envs.crosswalk_env import CrosswalkEnv

#: What infos report as a time to goal not known yet [s] (the agent has not arrived).
UNKNOWN_TIME = -1.0


def step_info(env: CrosswalkEnv) -> dict[str, Any]:
    """The info of the step ``env`` just took (or of its reset); on a street with several
    pedestrians also ``pedestrians_arrived`` and ``pedestrians_visible`` ((P,) bools) and
    ``hit_pedestrian`` (the index the AV hit, -1: none)."""
    av = env.av

    def acted(agent: str) -> int | float:
        taken = env.last_actions[agent]
        if isinstance(taken, float):  # a ContinuousAction's acceleration
            return taken
        if taken is None:  # NaN for a ContinuousAction, whose -1 is an acceleration
            return float("nan") if agent == "av" and env._continuous else NO_ACTION
        return int(taken)

    def known(time: float | None) -> float:
        # -1, not NaN: Gymnasium's and PettingZoo's checkers compare infos with ==
        return UNKNOWN_TIME if time is None else float(time)

    controlled = env.config["controlled"]
    # the action as the env took it (checked; -1 for an agent that did not act)
    both = np.array([acted("av"), acted("pedestrian")]) if controlled == "both" else None
    taken: Any = acted(controlled) if both is None else both
    info = {
        "collision": bool(env.collision),
        "av_arrived": bool(av.arrived),
        "pedestrian_arrived": bool(env.pedestrian.arrived),
        "ttc": float(env._state[Obs.TTC]),
        "time": env.time,
        "av_time_to_goal": known(env.av_time_to_goal),
        "pedestrian_time_to_goal": known(env.pedestrian_time_to_goal),
        "av_speed": av.speed,
        "av_acceleration": av.acceleration,
        "av_action": acted("av"),
        "pedestrian_action": acted("pedestrian"),
        "agents_rewards": np.array(env._last_rewards, dtype=np.float64),
        "agents_terminated": np.array(env._agents_terminated(), dtype=bool),
        "speed": av.speed,
        "crashed": bool(env.collision),
        "action": taken,
    }
    if env.scene is not None:
        info.update(env.scene.info())
    return info
