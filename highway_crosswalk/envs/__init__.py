"""The crosswalk scenario as a Gymnasium / highway-env environment, and its PettingZoo wrapper.

This layer imports nothing else of the package: geometry, road users, actions, observations,
the level-1 rule policies, rendering and the paper's settings live here, as highway-env keeps
its vehicles, behaviours and scenarios together.
"""

from __future__ import annotations

from highway_crosswalk.envs.actions import AVAction, PedestrianAction
from highway_crosswalk.envs.crosswalk_env import CrosswalkEnv
from highway_crosswalk.envs.observations import Obs
from highway_crosswalk.envs.rules import AVBestResponse, PedestrianTTCRule
from highway_crosswalk.envs.settings import SETTINGS, Setting, get_setting

__all__ = [
    "AVAction",
    "AVBestResponse",
    "CrosswalkEnv",
    "Obs",
    "PedestrianAction",
    "PedestrianTTCRule",
    "SETTINGS",
    "Setting",
    "get_setting",
]
