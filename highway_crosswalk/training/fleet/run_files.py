"""A fleet's runs and their files: each run checked and given its training env
(:func:`run_states`), its config.json and logs (:func:`open_run`), and its TensorBoard event
files (:class:`TensorBoardLogs`); for :class:`~highway_crosswalk.training.fleet.FleetTrainer`."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from highway_crosswalk.common.files import json_safe
from highway_crosswalk.common.rundir import EpisodeRecord, RunDir
from highway_crosswalk.envs.settings import get_setting
from highway_crosswalk.training.common import check_turns, make_training_env, run_config
from highway_crosswalk.training.fleet.runs import FleetRun, RunState, checked_hyper, checked_run

if TYPE_CHECKING:
    from highway_crosswalk.training.fleet.trainer import FleetTrainer


def run_states(
    trainer: FleetTrainer,
    runs: Sequence[FleetRun | Mapping[str, Any]],
    turns: int | None,
    episodes: int,
) -> list[RunState]:
    """Each run checked (setting, directory, hyperparameters, turns) as a :class:`RunState`
    with its training env; sets :attr:`turns`."""
    states: list[RunState] = []
    seen_dirs: set[Path] = set()
    for i, spec in enumerate(runs):
        run = checked_run(i, spec)
        setting = get_setting(str(run.setting))
        if not setting.learners:
            raise ValueError(
                f"FleetRun {i}: setting {setting.name} has no learner; the fleet "
                "trains settings 1 and 2."
            )
        rundir = RunDir(run.out)
        if rundir.path.resolve() in seen_dirs:
            raise ValueError(f"Two fleet runs write to the same directory {str(run.out)!r}.")
        seen_dirs.add(rundir.path.resolve())
        try:
            trainer.turns = check_turns(turns, setting)
            hyper = checked_hyper({**trainer.hyper, **run.hyperparams})
        except ValueError as error:
            raise ValueError(f"FleetRun {i}: {error}") from None
        states.append(
            RunState(
                run=run,
                setting=setting,
                env=make_training_env(
                    setting, float(run.ped_noise), float(run.av_noise), trainer.env_options
                ),
                agents=tuple(setting.learners),
                members={},
                stacks={},
                hyper=hyper,
                episodes=run.episodes or episodes,
                rundir=rundir,
            )
        )
    return states


def run_options(trainer: FleetTrainer) -> dict[str, Any]:
    """The trainer's options of the options table as every run's config.json records them
    (the asked ``precision``; ``fleet.precision`` is the one used)."""
    return {
        "select": trainer.select,
        "validate_every": trainer.validate_every,
        "validation_episodes": trainer.validation_episodes,
        "turns": trainer.turns,
        "env_options": json_safe(trainer.env_options),
        "env_engine": trainer.env_engine,
        "opponents": trainer.opponents,
        "ped_noise_mix": trainer.ped_noise_mix,
        "eval_engine": trainer.eval_engine,
        "precision": trainer.asked_precision,
        "snapshot_every": trainer.snapshot_every,
    }


def open_run(trainer: FleetTrainer, state: RunState) -> None:
    """Write the run's config.json (its options, hyperparameters, env config and the fleet it
    trains in) and status.json, and open its CSV logs where it holds members."""
    members = {name: fleet.net.members for name, fleet in trainer.fleets.items()}
    slots = {} if trainer.slots is None else {"slots": trainer.slots}
    run = state.run
    state.rundir.write_config(
        run_config(
            state.setting,
            state.env,
            float(run.ped_noise),
            float(run.av_noise),
            int(run.seed),
            state.episodes,
            state.hyper,
            trainer.eval_episodes,
            trainer.torch_threads,
            "fleet",
            **run_options(trainer),
            fleet={
                "runs": len(trainer.runs),
                "device": trainer.device,
                "members": members,
                "precision": trainer.precision,
                "env_engine": trainer.env_engine,
                **slots,
            },
        )
    )
    state.rundir.write_status(0, state.episodes, False, trainer="fleet")
    if state.members:
        state.logs = state.rundir.open_episode_logs(state.agents)


class TensorBoardLogs:
    """Each run's TensorBoard event files, ``RUN/tensorboard/<agent>/`` (SB3's logger): per
    episode the learner's return, length, collision, arrival, timeout, epsilon and mean loss,
    at its step count. Opened on first use (a resumed run appends a new event file)."""

    def __init__(self) -> None:
        self._loggers: dict[Path, Any] = {}

    def write(self, run_dir: Path, records: Mapping[str, EpisodeRecord]) -> None:
        """The episode's scalars of the run in ``run_dir``, one record per learner."""
        from stable_baselines3.common.logger import configure

        for agent, record in records.items():
            folder = run_dir / "tensorboard" / agent
            logger = self._loggers.get(folder)
            if logger is None:
                logger = self._loggers[folder] = configure(str(folder), ["tensorboard"])
            for key in ("length", "collision", "arrived", "timeout", "epsilon"):
                logger.record(f"episode/{key}", float(getattr(record, key)))
            logger.record("episode/return", float(record.ret))
            if record.mean_loss is not None:
                logger.record("train/loss", float(record.mean_loss))
            logger.dump(step=record.timesteps)

    def close(self) -> None:
        """Close every writer (the end of a session)."""
        for logger in self._loggers.values():
            logger.close()
        self._loggers = {}


__all__ = ["TensorBoardLogs", "open_run", "run_options", "run_states"]
