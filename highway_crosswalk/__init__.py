"""highway-crosswalk: an AV and a pedestrian at an unmarked crosswalk, as a highway-env scenario.

Importing the package registers the gymnasium ids ``crosswalk-v0`` (the AV acts),
``crosswalk-pedestrian-v0`` (the pedestrian acts) and ``crosswalk-multi-agent-v0`` (both act).
Without the import, use ``gymnasium.make("highway_crosswalk:crosswalk-v0")``.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

import gymnasium

from highway_crosswalk.actions import AVAction, PedestrianAction
from highway_crosswalk.env import CrosswalkEnv
from highway_crosswalk.observations import Obs
from highway_crosswalk.policies import AVBestResponse, PedestrianTTCRule
from highway_crosswalk.settings import SETTINGS, get_setting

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
            entry_point="highway_crosswalk.env:CrosswalkEnv",
            kwargs={"defaults": {"controlled": controlled}},
        )


_register()


def parallel_env(**config):  # noqa: ANN201 - the PettingZoo factory convention
    """A PettingZoo ``ParallelEnv`` with agents ``"av"`` and ``"pedestrian"``.

    Keyword arguments are configuration keys (see :mod:`highway_crosswalk.config`), plus
    ``render_mode``.
    """
    from highway_crosswalk.parallel import CrosswalkParallelEnv

    render_mode = config.pop("render_mode", None)
    return CrosswalkParallelEnv(config=config, render_mode=render_mode)


__all__ = [
    "AVAction",
    "AVBestResponse",
    "CrosswalkEnv",
    "ENV_IDS",
    "Obs",
    "PedestrianAction",
    "PedestrianTTCRule",
    "SETTINGS",
    "get_setting",
    "parallel_env",
    "__version__",
]
