"""Which stable-baselines3 algorithm saved a model zip, and loading it with that algorithm.

SB3 stores no algorithm name in a zip. It stores the policy class (the pickled
``policy_class`` entry of the zip's ``data``) and the algorithm's own attributes. The policy
class's module names the family (``stable_baselines3.dqn.policies``: DQN;
``stable_baselines3.common.policies``: the actor-critic algorithms), and a key that only one
member of a family saves tells the members apart (PPO saves ``clip_range``, sb3-contrib's TRPO
``cg_max_steps``, A2C neither). :func:`saved_by` reads the class reference from the pickle
statically (:mod:`highway_crosswalk.agents.static_pickle`), running nothing.

:func:`load_trusted` is what ``load_agent(..., trust=True)`` (``--trust-model``) loads with: the
algorithm's own ``load``, which unpickles what the zip holds. A policy class the table does not
name (a user's subclass in a module of their own) is matched, still statically, by the data
keys its algorithm saves (:attr:`Algorithm.data_keys`).
"""

from __future__ import annotations

import base64
import binascii
import importlib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from highway_crosswalk.agents.static_pickle import Ref, UnsafePickleError, scan

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm


@dataclass(frozen=True)
class Algorithm:
    """An algorithm whose zips load as a policy: its class, its policies' base class, and the
    data keys that tell it from the others of its family."""

    name: str
    """The class name, as errors and the package give it (``"PPO"``)."""
    module: str
    """Where the class is: ``stable_baselines3``, ``sb3_contrib`` or the project's."""
    policy_module: str
    """The module of its policy classes (every alias: ``MlpPolicy``, ``CnnPolicy``, ...)."""
    policy_base: str
    """The class its policies derive from, in :attr:`policy_module`."""
    markers: tuple[str, ...] = ()
    """Data keys its zips have and the others of its family not (checked in table order)."""
    refused: str = ""
    """Why its zips do not load as a policy ('' where they do)."""
    data_keys: tuple[str, ...] = ()
    """Data keys that name it when its policy class is a user's subclass, in a module the
    table does not know (checked in table order; none: not recognised that way)."""

    @property
    def package(self) -> str:
        """The distribution to install for it."""
        return self.module.split(".")[0].replace("_", "-")

    def load_class(self) -> type[BaseAlgorithm]:
        """The algorithm class; ``ValueError`` naming the package when it is not installed."""
        try:
            return getattr(importlib.import_module(self.module), self.name)  # type: ignore[no-any-return]
        except ImportError:
            raise ValueError(
                f"it was saved by {self.package}'s {self.name}: pip install {self.package}"
            ) from None


_SB3_POLICIES = "stable_baselines3.common.policies"

#: The algorithms with discrete actions, subclasses' policies before their bases'.
ALGORITHMS: tuple[Algorithm, ...] = (
    Algorithm("CrosswalkDQN", "highway_crosswalk.agents.dqn", "highway_crosswalk.agents.dqn",
              "DuelingDQNPolicy"),
    Algorithm("DQN", "stable_baselines3", "stable_baselines3.dqn.policies", "DQNPolicy",
              data_keys=("exploration_initial_eps", "target_update_interval")),
    Algorithm("QRDQN", "sb3_contrib", "sb3_contrib.qrdqn.policies", "QRDQNPolicy"),
    Algorithm("RecurrentPPO", "sb3_contrib", "sb3_contrib.common.recurrent.policies",
              "RecurrentActorCriticPolicy",
              refused="its LSTM state must be carried from step to step, which the "
              "evaluation does not"),
    Algorithm("MaskablePPO", "sb3_contrib", "sb3_contrib.common.maskable.policies",
              "MaskableActorCriticPolicy"),
    Algorithm("PPO", "stable_baselines3", _SB3_POLICIES, "ActorCriticPolicy", ("clip_range",),
              data_keys=("clip_range", "gae_lambda")),
    Algorithm("TRPO", "sb3_contrib", _SB3_POLICIES, "ActorCriticPolicy", ("cg_max_steps",),
              data_keys=("cg_max_steps", "gae_lambda")),
    Algorithm("A2C", "stable_baselines3", _SB3_POLICIES, "ActorCriticPolicy",
              data_keys=("gae_lambda", "vf_coef")),
    Algorithm("ARS", "sb3_contrib", "sb3_contrib.ars.policies", "ARSPolicy"),
)  # fmt: skip

#: The project's own algorithm (the one ``load_agent`` loads safely).
PROJECT = ALGORITHMS[0]


def _pickled_bytes(data: dict[str, Any], key: str) -> bytes | None:
    entry = data.get(key)
    if not (isinstance(entry, dict) and ":serialized:" in entry):
        return None
    try:
        return base64.b64decode(str(entry[":serialized:"]).encode(), validate=True)
    except (binascii.Error, ValueError):
        return None


def policy_class_ref(data: dict[str, Any]) -> Ref | None:
    """The class the zip's pickled ``policy_class`` names, read without running the pickle
    (None where it is missing or is not a plain class reference)."""
    pickled = _pickled_bytes(data, "policy_class")
    if pickled is None:
        return None
    try:
        tree = scan(pickled)
    except UnsafePickleError:
        return None
    return tree if isinstance(tree, Ref) else None


def _with_markers(candidates: list[Algorithm], data: dict[str, Any]) -> Algorithm | None:
    """The first of ``candidates`` (one family, table order) whose markers ``data`` has."""
    return next((a for a in candidates if all(key in data for key in a.markers)), None)


def saved_by(data: dict[str, Any]) -> Algorithm | None:
    """The algorithm that saved a zip whose ``data`` JSON is ``data`` (read statically: from
    the policy class's module and the markers), or None where the table has none for it."""
    ref = policy_class_ref(data)
    if ref is None:
        return None
    return _with_markers([a for a in ALGORITHMS if a.policy_module == ref.module], data)


def _by_data_keys(data: dict[str, Any]) -> Algorithm | None:
    """The first algorithm (table order) whose :attr:`~Algorithm.data_keys` ``data`` has:
    for a policy class of a module the table does not know (nothing is unpickled)."""
    return next(
        (a for a in ALGORITHMS if a.data_keys and all(key in data for key in a.data_keys)), None
    )


def known_algorithms() -> str:
    """The names of the algorithms whose zips load, for error messages."""
    return ", ".join(a.name for a in ALGORITHMS if not a.refused)


def load_trusted(file: Path, data: dict[str, Any]) -> BaseAlgorithm:
    """The model in ``file`` (whose ``data`` JSON is ``data``), loaded on CPU by the algorithm
    that saved it, the SB3 way: unpickling what the zip holds. Unsafe for a file you did not
    make or do not trust.

    :raises ValueError: saying why, for a zip of no algorithm in :data:`ALGORITHMS`, of one
        whose package is missing or whose zips do not load as a policy (``refused``), or one
        the algorithm's ``load`` fails on.
    """
    algorithm = saved_by(data) or _by_data_keys(data)
    if algorithm is None:
        ref = policy_class_ref(data)
        named = f"its policy class {ref}" if ref is not None else "its policy class"
        raise ValueError(
            f"{named} is of no stable-baselines3 algorithm with discrete actions the package "
            f"loads ({known_algorithms()})"
        )
    if algorithm.refused:
        raise ValueError(
            f"it was saved by {algorithm.name}, which does not load: {algorithm.refused}"
        )
    cls = algorithm.load_class()
    kwargs: dict[str, Any] = {"trust": True} if algorithm is PROJECT else {}
    try:
        return cls.load(file, device="cpu", **kwargs)
    except Exception as error:  # SB3 / torch / pickle errors of a damaged file
        raise ValueError(f"{algorithm.name}.load failed: {type(error).__name__}: {error}") from None
