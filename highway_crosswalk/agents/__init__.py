"""Level-2 agents: the paper's DQN on stable-baselines3, loading trained and pretrained models.

``load_agent(path, agent="av")`` is what evaluation, videos and the environment's
``av_policy`` / ``pedestrian_policy`` use to turn a saved model into a policy. It unpickles
nothing in the file (:mod:`highway_crosswalk.agents.safe_load`) unless ``trust=True``.

torch and stable-baselines3 are imported on first use (``CrosswalkDQN``, ``load_agent``), so
that importing this package, e.g. to build the command line, stays fast.
"""

from __future__ import annotations

import importlib
import os
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

from highway_crosswalk.agents.exploration import (
    AV_RANDOM_ACTION_PROBABILITIES,
    PEDESTRIAN_RANDOM_ACTION_PROBABILITIES,
    EpisodeEpsilonSchedule,
)
from highway_crosswalk.envs.actions import ACTIONS_BY_AGENT, check_agent

if TYPE_CHECKING:
    from highway_crosswalk.agents.dqn import CrosswalkDQN


#: Names served lazily, by the module that defines them.
_LAZY = {
    "CrosswalkDQN": "highway_crosswalk.agents.dqn",
    "CombinedNStepReplayBuffer": "highway_crosswalk.agents.dqn",
    "DuelingDQNPolicy": "highway_crosswalk.agents.dqn",
    "DuelingQNetwork": "highway_crosswalk.agents.dqn",
    "load_pretrained": "highway_crosswalk.agents.pretrained",
    "list_pretrained": "highway_crosswalk.agents.pretrained",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def load_agent(
    path: str | os.PathLike[str], agent: str = "av", trust: bool = False
) -> CrosswalkDQN:
    """Load a saved :class:`~highway_crosswalk.agents.dqn.CrosswalkDQN` zip as ``agent`` 's
    policy (on CPU; call ``predict(obs, deterministic=True)`` for its greedy actions).

    By default nothing in the file is unpickled: every pickled entry of the zip's ``data`` is
    rebuilt by the project (:mod:`highway_crosswalk.agents.safe_load`), and a zip holding any
    other pickled entry, or spaces that are not the project's, is refused. The model is the
    same as SB3's own loading gives.

    :param path: the model file (``av.zip`` / ``pedestrian.zip`` of a training run; the
        ``.zip`` suffix may be left out, as in SB3).
    :param agent: 'av' (the model must have 6 actions) or 'pedestrian' (2 actions).
    :param trust: load the file the SB3 way, unpickling whatever it holds (default False).
        Unsafe: a crafted zip runs its own code. Only for files you made or trust, e.g. an
        SB3 zip from elsewhere that the safe loading refuses.
    :raises ValueError: naming the file and what was expected when it is missing, not an SB3
        model zip, or a model of the other agent; without ``trust``, also for a zip holding
        pickled entries the project does not rebuild or spaces that are not the project's.
    """
    check_agent("agent", agent)
    file = Path(path)
    if not file.is_file() and file.with_name(file.name + ".zip").is_file():
        file = file.with_name(file.name + ".zip")
    expected = (
        f"a {agent} model saved by `highway-crosswalk train` "
        f"(a CrosswalkDQN zip such as {agent}.zip)"
    )
    if not file.is_file():
        raise ValueError(f"Model file {str(file)!r} does not exist; expected {expected}.")
    if not zipfile.is_zipfile(file):
        raise ValueError(f"Model file {str(file)!r} is not a zip archive; expected {expected}.")
    from highway_crosswalk.agents.dqn import CrosswalkDQN
    from highway_crosswalk.agents.safe_load import NotAModelZipError, safe_custom_objects

    custom_objects = None
    if not trust:
        try:
            custom_objects = safe_custom_objects(file)
        except NotAModelZipError as error:
            raise ValueError(
                f"Model file {str(file)!r} could not be loaded as a CrosswalkDQN ({error}); "
                f"expected {expected}."
            ) from None
    try:
        model = CrosswalkDQN.load(file, device="cpu", custom_objects=custom_objects, trust=trust)
    except Exception as error:  # SB3 / torch / pickle errors of a damaged or foreign file
        raise ValueError(
            f"Model file {str(file)!r} could not be loaded as a CrosswalkDQN "
            f"({type(error).__name__}: {error}); expected {expected}."
        ) from None
    n_actions = getattr(model.action_space, "n", None)
    saved_agent = getattr(model, "agent", None)
    if n_actions != ACTIONS_BY_AGENT[agent] or (saved_agent is not None and saved_agent != agent):
        by_actions = {n: name for name, n in ACTIONS_BY_AGENT.items()}
        other = saved_agent or by_actions.get(int(n_actions or 0), "unknown agent")
        raise ValueError(
            f"Model file {str(file)!r} holds a model of the {other} ({n_actions} actions); "
            f"expected {expected} with {ACTIONS_BY_AGENT[agent]} actions."
        )
    return model


__all__ = [
    "ACTIONS_BY_AGENT",
    "AV_RANDOM_ACTION_PROBABILITIES",
    "CombinedNStepReplayBuffer",
    "CrosswalkDQN",
    "DuelingDQNPolicy",
    "DuelingQNetwork",
    "EpisodeEpsilonSchedule",
    "PEDESTRIAN_RANDOM_ACTION_PROBABILITIES",
    "list_pretrained",
    "load_agent",
    "load_pretrained",
]
