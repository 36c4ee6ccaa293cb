"""The runs of a fleet: what each asks for (:class:`FleetRun`), checked, and what the trainer
keeps of each while it trains (:class:`RunState`)."""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from highway_crosswalk.agents.hyperparams import resolve_hyperparams
from highway_crosswalk.common.checks import check_positive_int
from highway_crosswalk.common.rundir import EpisodeLog, RunDir
from highway_crosswalk.envs.crosswalk_env import CrosswalkEnv
from highway_crosswalk.envs.settings import PAPER_AV_NOISE, Setting
from highway_crosswalk.training.common import check_run_arguments, run_seeds

#: Hyperparameters the fleet needs at these values (they shape the batched computation).
_FIXED_ONE = {"train_freq": 1, "gradient_steps": 1}


@dataclass(frozen=True)
class FleetRun:
    """One run of a fleet: what :func:`~highway_crosswalk.training.sb3.train` would get as
    arguments.

    :param setting: '1' (the AV learns against the rule pedestrian) or '2' (both learn).
    :param ped_noise: alpha_ped (training and evaluation).
    :param av_noise: alpha_AV (default 0.05, the paper's).
    :param seed: the run's seed, used as ``train`` uses it
        (:func:`~highway_crosswalk.training.common.run_seeds`: env, AV model seed, pedestrian
        seed + 10,000, evaluation seed + 1,000,000).
    :param out: the run directory.
    :param episodes: training episodes of this run (None: the fleet's ``episodes``).
    :param hyperparams: this run's learners' hyperparameters, over the fleet's (e.g.
        ``{"gamma": 0.995}``). Runs that differ only in per-member hyperparameters share one
        stack; a key of :data:`~highway_crosswalk.training.fleet.learners.STACK_KEYS` (layer
        sizes, batch size, ...) puts the run's learners into a stack of their own.
    """

    setting: str
    ped_noise: float
    av_noise: float = PAPER_AV_NOISE
    seed: int = 0
    out: str | os.PathLike[str] = "run"
    episodes: int | None = None
    hyperparams: Mapping[str, Any] = field(default_factory=dict)


@dataclass
class RunState:
    """One run inside a fleet: its environment, its members, and its episode in progress."""

    run: FleetRun
    setting: Setting
    env: CrosswalkEnv
    agents: tuple[str, ...]
    members: dict[str, int]
    """Each learner's index in its stack (none while the run waits for a slot, and once it
    has finished in a fleet with slots)."""
    stacks: dict[str, str]
    """Each learner's stack (a key of ``FleetTrainer.fleets``)."""
    hyper: dict[str, Any]
    """The run's resolved hyperparameters."""
    episodes: int
    rundir: RunDir
    done: int = 0
    obs: dict[str, np.ndarray] = field(default_factory=dict)
    active: dict[str, bool] = field(default_factory=dict)
    stats: dict[str, dict[str, float]] = field(default_factory=dict)
    logs: dict[str, EpisodeLog] = field(default_factory=dict)
    start_episode: bool = True
    best_score: list[float] | None = None
    """The best validation's score so far (model selection), None before the first."""
    best_episode: int | None = None
    """The run's episodes at that validation."""
    stopped: bool = False
    """Stopped before its episodes (:meth:`FleetTrainer.stop_run`, e.g. a pruned trial)."""
    finished: bool = False
    """Its models saved and evaluated, its members freed for a pending run (a fleet with
    slots, :mod:`~highway_crosswalk.training.fleet.slots`, finishes each run as it ends)."""
    engine_group: str = ""
    """With the vector engine: the batch its episodes run in (its setting's)."""
    engine_slot: int = -1
    """With the vector engine: its slot in that batch."""

    @property
    def training(self) -> bool:
        """Whether the run still has episodes to train."""
        return not self.stopped and self.done < self.episodes

    def __getstate__(self) -> dict[str, Any]:
        """Pickled (fleet checkpoints) without the open log files."""
        return {**self.__dict__, "logs": {}}

    @property
    def seeds(self) -> dict[str, int]:
        """The run's seeds by use (:func:`~highway_crosswalk.training.common.run_seeds`)."""
        return run_seeds(int(self.run.seed))


def checked_hyper(hyperparams: Mapping[str, Any]) -> dict[str, Any]:
    """Resolved hyperparameters that the fleet can train (one gradient step per env step, a
    constant learning rate)."""
    hyper = resolve_hyperparams(hyperparams)
    for key, wanted in _FIXED_ONE.items():
        if hyper[key] != wanted:
            raise ValueError(
                f"The fleet takes one gradient step per env step: {key} must be "
                f"{wanted}; got {hyper[key]!r}."
            )
    rate = hyper["learning_rate"]
    if isinstance(rate, bool) or not isinstance(rate, (int, float)):
        raise ValueError(f"The fleet needs a constant learning_rate (a number); got {rate!r}.")
    return hyper


def checked_run(i: int, spec: FleetRun | Mapping[str, Any]) -> FleetRun:
    """Run ``i`` of a fleet as a :class:`FleetRun`, its noises, seed and episodes checked."""
    run = spec if isinstance(spec, FleetRun) else FleetRun(**dict(spec))
    try:
        check_run_arguments(run.ped_noise, run.av_noise, run.seed)
        if run.episodes is not None:
            check_positive_int("episodes", run.episodes)
    except ValueError as error:
        raise ValueError(f"FleetRun {i}: {error}") from None
    return run


__all__ = ["FleetRun", "RunState", "checked_hyper", "checked_run"]
