"""highway-crosswalk: an AV and a pedestrian at an unmarked crosswalk, as a highway-env scenario.

Importing the package registers the gymnasium ids ``crosswalk-v0`` (the AV acts),
``crosswalk-pedestrian-v0`` (the pedestrian acts) and ``crosswalk-multi-agent-v0`` (both act).
Without the import, use ``gymnasium.make("highway_crosswalk:crosswalk-v0")``.
"""

from __future__ import annotations

import importlib
from importlib.metadata import PackageNotFoundError, version
from typing import Any

import gymnasium

from highway_crosswalk.envs import (
    SETTINGS,
    AVAction,
    AVBestResponse,
    CrosswalkEnv,
    Obs,
    PedestrianAction,
    PedestrianTTCRule,
    get_setting,
)

try:
    __version__ = version("highway-crosswalk")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0"

#: The registered ids and the ``controlled`` value each stands for.
ENV_IDS = {
    "crosswalk-v0": "av",
    "crosswalk-pedestrian-v0": "pedestrian",
    "crosswalk-multi-agent-v0": "both",
}


def _register() -> None:
    # Guarded: gymnasium only warns on re-registration, and this module may be imported
    # again (e.g. by "highway_crosswalk:crosswalk-v0" in a subprocess worker).
    for env_id, controlled in ENV_IDS.items():
        if env_id in gymnasium.registry:
            continue
        gymnasium.register(
            id=env_id,
            entry_point="highway_crosswalk.envs.crosswalk_env:CrosswalkEnv",
            vector_entry_point="highway_crosswalk.envs.vector_env:CrosswalkVectorEnv",
            kwargs={"defaults": {"controlled": controlled}},
        )


_register()


def parallel_env(**config):  # noqa: ANN201 - the PettingZoo factory convention
    """A PettingZoo ``ParallelEnv`` with agents ``"av"`` and ``"pedestrian"``.

    Keyword arguments are configuration keys (see :mod:`highway_crosswalk.envs.config`), plus
    ``render_mode``.

    :raises MissingExtra: where PettingZoo is not installed (the ``marl`` extra).
    """
    from highway_crosswalk.common.extras import require

    require("pettingzoo", "marl", "the PettingZoo multi-agent env")
    from highway_crosswalk.envs.parallel_env import CrosswalkParallelEnv

    render_mode = config.pop("render_mode", None)
    return CrosswalkParallelEnv(config=config, render_mode=render_mode)


#: Names served on first use, by the module that defines them (they import torch or SB3).
_LAZY = {
    "CrosswalkDQN": "highway_crosswalk.agents.dqn",
    "load_agent": "highway_crosswalk.agents",
    "load_pretrained": "highway_crosswalk.agents.pretrained",
    "evaluate": "highway_crosswalk.evaluation.evaluator",
    "train": "highway_crosswalk.training.single",
    "train_fleet": "highway_crosswalk.training.fleet.trainer",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "AVAction",
    "AVBestResponse",
    "CrosswalkEnv",
    "CrosswalkDQN",
    "ENV_IDS",
    "Obs",
    "PedestrianAction",
    "PedestrianTTCRule",
    "SETTINGS",
    "get_setting",
    "parallel_env",
    "__version__",
    "evaluate",
    "load_agent",
    "load_pretrained",
    "train",
    "train_fleet",
]
