"""Run directories: the one module that knows their files, and who may overwrite them.

A training run (``highway-crosswalk train --out RUN``, a fleet run, a sweep's run, a pretrained
agent) is a directory::

    config.json             the resolved configuration: setting, noises, seeds, env config,
                            hyperparameters, trainer, package versions
    status.json             episodes done, whether the run finished, the trainer's time
    av.zip, pedestrian.zip  the final models (SB3 zips; pedestrian.zip in setting 2 only)
    av_log.csv, ...         one row per episode per learner (:data:`LOG_COLUMNS`)
    tensorboard/<agent>/    TensorBoard event files (``tensorboard=True``)
    checkpoint.pt           ``train()``'s latest checkpoint (the fleet's of this one run),
                            deleted once the run has finished
    snapshots/              models saved during training, where asked (``ep<N>_<agent>.zip``)
    validation.csv          with model selection: each periodic validation (VALIDATION_COLUMNS)
    best/, final/           with ``select="best"``: the best validated models, the final ones
    average/                with ``select="average"``: the models whose weights are averaged
    selection.json          with ``select="validated-average"``: each candidate's validation
    eval.json               the final evaluation (eta = 0.5 m), the schema of ``evaluate --json``
    run.log, result.json    in a sweep: everything the run printed, and its record

A setting-X run of a sweep holds only ``run.log`` and ``result.json``. Evaluation, videos and
the analysis read runs through :func:`read_run`; the trainers and the sweep write them through
:class:`RunDir`.
"""

from __future__ import annotations

import csv
import os
import shutil
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from highway_crosswalk.common.files import package_versions, read_json, write_json
from highway_crosswalk.envs.config import evaluation_options
from highway_crosswalk.envs.settings import Setting, get_setting

#: Columns of each learner's per-episode CSV log.
LOG_COLUMNS = (
    "episode",  # index of the episode, from 0
    "return",  # the learner's undiscounted return over its own steps
    "length",  # the learner's own steps (transitions it stored) in this episode
    "collision",  # 1 if the episode ended in a collision
    "arrived",  # 1 if the learner reached its goal
    "timeout",  # 1 if the episode was truncated at the timeout
    "epsilon",  # the learner's epsilon during this episode
    "mean_loss",  # mean Huber loss of its gradient steps in this episode (empty if none)
    "timesteps",  # the learner's total transitions so far
)
#: Files and folders a training writes (and the only ones ``overwrite`` removes).
TRAINING_ENTRIES = (
    "config.json",
    "status.json",
    "eval.json",
    "av.zip",
    "pedestrian.zip",
    "av_log.csv",
    "pedestrian_log.csv",
    "tensorboard",
    "checkpoint.pt",
    # the checkpoint folders of runs trained before train() was a fleet of one
    "checkpoints",
    "checkpoints.tmp",
    "checkpoints.old",
    "snapshots",
    "best",
    "final",
    "average",
    "validation.csv",
    "selection.json",
)
#: Columns of a run's validation log (model selection).
VALIDATION_COLUMNS = (
    "episode",
    "collision_rate",
    "timeout_rate",
    "av_duration_mean",
    "ped_duration_mean",
    "best",
)


@dataclass
class EpisodeRecord:
    """One learner's statistics of one episode: a row of its CSV log (see :data:`LOG_COLUMNS`)."""

    episode: int
    ret: float
    length: int
    collision: bool
    arrived: bool
    timeout: bool
    epsilon: float
    mean_loss: float | None
    timesteps: int

    def row(self) -> list[Any]:
        """The CSV row (booleans as 0/1, a missing loss as an empty cell)."""
        return [
            self.episode,
            repr(float(self.ret)),
            self.length,
            int(self.collision),
            int(self.arrived),
            int(self.timeout),
            repr(float(self.epsilon)),
            "" if self.mean_loss is None else repr(float(self.mean_loss)),
            self.timesteps,
        ]


class EpisodeLog:
    """A learner's open CSV log: one :class:`EpisodeRecord` per row."""

    def __init__(self, handle: IO[str]) -> None:
        self.handle = handle
        self._writer = csv.writer(handle)

    def write(self, record: EpisodeRecord) -> None:
        """Append the record's row."""
        self._writer.writerow(record.row())

    def flush(self) -> None:
        """Push the rows written so far to the file (before a checkpoint names them)."""
        self.handle.flush()

    def close(self) -> None:
        """Close the file."""
        self.handle.close()


class RunDir:
    """The files of one run directory (see the module docstring for the layout).

    :param path: the directory; nothing is created until something is written.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)

    def __repr__(self) -> str:
        return f"RunDir({str(self.path)!r})"

    # ------------------------------------------------------------ paths

    @property
    def config_path(self) -> Path:
        """``config.json``."""
        return self.path / "config.json"

    @property
    def status_path(self) -> Path:
        """``status.json``."""
        return self.path / "status.json"

    @property
    def eval_path(self) -> Path:
        """``eval.json``."""
        return self.path / "eval.json"

    @property
    def result_path(self) -> Path:
        """``result.json`` (a sweep's record of the run)."""
        return self.path / "result.json"

    @property
    def run_log_path(self) -> Path:
        """``run.log`` (everything a sweep's run printed)."""
        return self.path / "run.log"

    @property
    def checkpoint_path(self) -> Path:
        """``checkpoint.pt``: :func:`~highway_crosswalk.training.train`'s latest checkpoint."""
        return self.path / "checkpoint.pt"

    def model_path(self, agent: str) -> Path:
        """``<agent>.zip``: the final model of a learner."""
        return self.path / f"{agent}.zip"

    def snapshot_path(self, agent: str, episodes: int) -> Path:
        """``snapshots/ep<episodes>_<agent>.zip``: a learner's model after ``episodes``."""
        return self.path / "snapshots" / f"ep{episodes}_{agent}.zip"

    def best_model_path(self, agent: str) -> Path:
        """``best/<agent>.zip``: the learner's best validated model so far."""
        return self.path / "best" / f"{agent}.zip"

    def average_model_path(self, agent: str, episodes: int) -> Path:
        """``average/ep<episodes>_<agent>.zip``: a learner's model after ``episodes``, kept to
        be averaged (``select="average"``)."""
        return self.path / "average" / f"ep{episodes}_{agent}.zip"

    def averaged_model_path(self, agent: str) -> Path:
        """``average/averaged_<agent>.zip``: the weight average, kept there where
        ``select="validated-average"`` chose another model as the run's."""
        return self.path / "average" / f"averaged_{agent}.zip"

    @property
    def selection_path(self) -> Path:
        """``selection.json``: how ``select="validated-average"`` chose the run's model."""
        return self.path / "selection.json"

    def final_model_path(self, agent: str) -> Path:
        """``final/<agent>.zip``: the learner's final model, where another was selected."""
        return self.path / "final" / f"{agent}.zip"

    def append_validation(self, episode: int, metrics: Mapping[str, Any], best: bool) -> None:
        """Add a row to validation.csv (its header first)."""
        path = self.path / "validation.csv"
        new = not path.is_file()
        with path.open("a", newline="", encoding="utf-8") as handle:
            writer = csv.writer(handle)
            if new:
                writer.writerow(VALIDATION_COLUMNS)
            values = [metrics.get(column) for column in VALIDATION_COLUMNS[1:-1]]
            writer.writerow(
                [episode, *("" if v is None else repr(float(v)) for v in values), int(best)]
            )

    def episode_log_path(self, agent: str) -> Path:
        """``<agent>_log.csv``: a learner's per-episode log."""
        return self.path / f"{agent}_log.csv"

    # ------------------------------------------------------------ records

    def read_config(self) -> dict[str, Any] | None:
        """config.json, or None."""
        return read_json(self.config_path)

    def write_config(self, config: Mapping[str, Any]) -> None:
        """Write config.json."""
        self.path.mkdir(parents=True, exist_ok=True)
        write_json(self.config_path, dict(config))

    def read_status(self) -> dict[str, Any] | None:
        """status.json, or None."""
        return read_json(self.status_path)

    def write_status(self, episodes_done: int, episodes: int, finished: bool, **extra: Any) -> None:
        """Write status.json: ``episodes_done`` of ``episodes``, whether the run ``finished``,
        and the trainer's ``extra`` fields (its name, timesteps, training time, checkpoint)."""
        self.path.mkdir(parents=True, exist_ok=True)
        write_json(
            self.status_path,
            {
                "episodes_done": int(episodes_done),
                "episodes": int(episodes),
                "finished": bool(finished),
                **extra,
            },
        )

    def write_eval(self, evaluation: Mapping[str, Any]) -> None:
        """Write eval.json (``EvaluationResult.to_dict()``)."""
        write_json(self.eval_path, dict(evaluation))

    def finished_eval(self) -> dict[str, Any] | None:
        """eval.json of a run whose status.json says finished, else None."""
        status = self.read_status()
        if status and status.get("finished"):
            return read_json(self.eval_path)
        return None

    def read_result(self) -> dict[str, Any] | None:
        """result.json, or None when it has none (or an unreadable one). A record without
        ``train_seconds`` / ``trained_until`` gets them from status.json
        (:meth:`training_time`)."""
        record = read_json(self.result_path)
        if record is None:
            return None
        if "train_seconds" not in record or "trained_until" not in record:
            record.update(self.training_time())
        return record

    def write_result(self, record: Mapping[str, Any]) -> None:
        """Write result.json."""
        write_json(self.result_path, dict(record))

    def training_time(self) -> dict[str, float | None]:
        """The trainer's own time for the run, from status.json.

        ``train_seconds``: for the fleet, the time of the whole fleet the run was part of,
        over all its sessions; for the SB3 trainer, its last session's. ``trained_until``: the
        fleet's end of training (epoch seconds); a fleet record without it takes the time its
        logs were last written, as its fleet closed them at the end of training. None where
        the run has no such record.
        """
        status = self.read_status() or {}
        seconds = status.get("train_seconds", status.get("last_session_seconds"))
        until = status.get("trained_until")
        if until is None and seconds is not None and status.get("trainer") == "fleet":
            logs = [path.stat().st_mtime for path in self.path.glob("*_log.csv")]
            until = max(logs) if logs else None
        return {
            "train_seconds": None if seconds is None else float(seconds),
            "trained_until": None if until is None else float(until),
        }

    # ------------------------------------------------------------ overwrite rules

    def holds_training(self) -> bool:
        """Whether a training has written here (status.json or config.json)."""
        return self.status_path.is_file() or self.config_path.exists()

    def has_checkpoint(self) -> bool:
        """Whether :func:`~highway_crosswalk.training.train`'s checkpoint is here."""
        return self.checkpoint_path.is_file()

    def prepare(self, resume: bool, overwrite: bool) -> bool:
        """Create the directory and check what it holds against ``resume`` / ``overwrite``;
        returns whether to resume.

        :raises ValueError: for both flags at once, a resume without a checkpoint, or a run
            that is there and neither flag given.
        """
        if resume and overwrite:
            raise ValueError("resume and overwrite exclude each other: pick one.")
        self.path.mkdir(parents=True, exist_ok=True)
        if not self.holds_training():
            if resume:
                raise ValueError(
                    f"Cannot resume: {str(self.path)!r} holds no training run (no status.json)."
                )
            return False
        if overwrite:
            for name in TRAINING_ENTRIES:
                entry = self.path / name
                if entry.is_dir():
                    shutil.rmtree(entry)
                elif entry.exists():
                    entry.unlink()
                # a write killed before its os.replace leaves its temporary file (atomic_path)
                for leftover in self.path.glob(f".{name}.*.tmp"):
                    leftover.unlink()
            return False
        status = self.read_status()
        if resume:
            if status and status.get("finished"):  # (its checkpoint was deleted at the end)
                raise ValueError(
                    f"Cannot resume {str(self.path)!r}: it already finished its "
                    f"{status.get('episodes_done')} episodes (pass overwrite to train it again)."
                )
            if not self.has_checkpoint():
                raise ValueError(
                    f"Cannot resume {str(self.path)!r}: it has no checkpoint yet; "
                    "start it again with overwrite (--overwrite)."
                )
            return True
        if status and status.get("finished"):
            raise ValueError(
                f"{str(self.path)!r} holds a finished training run; refusing to overwrite "
                "it (pass overwrite / --overwrite to replace it)."
            )
        raise ValueError(
            f"{str(self.path)!r} holds an unfinished training run; pass resume (--resume) "
            "to continue it or overwrite (--overwrite) to start over."
        )

    # ------------------------------------------------------------ episode logs

    def open_episode_logs(
        self, agents: tuple[str, ...], keep: int | None = None
    ) -> dict[str, EpisodeLog]:
        """Open each learner's CSV log for writing.

        :param agents: the learners.
        :param keep: None starts each log afresh (its header only); a number keeps the header
            and the first ``keep`` episodes of the log there (a resumed run cut back to its
            checkpoint).
        :raises ValueError: if a log holds fewer than ``keep`` episodes.
        """
        logs = {}
        for agent in agents:
            path = self.episode_log_path(agent)
            rows: list[list[str]] = [list(LOG_COLUMNS)]
            if keep is not None:
                with path.open(newline="", encoding="utf-8") as handle:
                    rows = list(csv.reader(handle))
                if len(rows) < 1 + keep:
                    raise ValueError(
                        f"{str(path)!r} holds {len(rows) - 1} episodes, fewer than the "
                        f"checkpoint's {keep}: the run directory was changed."
                    )
            handle = path.open("w", newline="", encoding="utf-8")
            csv.writer(handle).writerows(rows[: 1 + keep] if keep is not None else rows)
            logs[agent] = EpisodeLog(handle)
        return logs


def training_config(
    setting: Setting,
    ped_noise: float,
    av_noise: float,
    seed: int,
    seeds: Mapping[str, int],
    episodes: int,
    hyperparameters: Mapping[str, Any],
    env_config: Mapping[str, Any],
    eval_episodes: int,
    torch_threads: int | None,
    trainer: str,
    command: list[str],
    **extra: Any,
) -> dict[str, Any]:
    """The config.json of a training run, whichever trainer writes it.

    :param seeds: the run's seeds by use ('env', 'evaluation', and one per learner).
    :param hyperparameters: the learners' resolved hyperparameters (JSON-safe).
    :param env_config: the training environment's configuration (JSON-safe).
    :param trainer: 'sb3' or 'fleet'.
    :param command: the command line that started the training.
    :param extra: the trainer's own fields (``checkpoint_every``, ``fleet``).
    """
    learners = tuple(setting.learners)
    return {
        "setting": setting.name,
        "description": setting.description,
        "ped_noise": float(ped_noise),
        "av_noise": float(av_noise),
        "seed": int(seed),
        "seeds": {
            k: int(v)
            for k, v in seeds.items()
            if k in ("env", "evaluation", "validation", *learners)
        },
        "episodes": int(episodes),
        "learners": list(learners),
        "hyperparameters": dict(hyperparameters),
        "env_config": dict(env_config),
        "eval_episodes": int(eval_episodes),
        "eval_collision_margin": setting.eval_collision_margin,
        "torch_threads": torch_threads,
        "trainer": trainer,
        **extra,
        "versions": package_versions(),
        "command": list(command),
    }


# ---------------------------------------------------------------- reading a run


@dataclass(frozen=True)
class RunInfo:
    """A run's setting, noise levels, seed and model files."""

    path: Path
    setting: Setting
    ped_noise: float
    av_noise: float
    seed: int
    av_model: Path | None
    """RUN/av.zip when the AV learns in the run's setting, else None (it follows its rule)."""
    ped_model: Path | None
    """RUN/pedestrian.zip in setting 2, else None."""
    env_options: dict[str, Any] = field(default_factory=dict)
    """The environment keys the run trained with beyond the defaults (config.json's
    ``env_options``; none in a run written before it existed)."""

    @property
    def evaluation_options(self) -> dict[str, Any]:
        """:attr:`env_options` as the run's evaluations have them (without the keys that shape
        a training only, :data:`~highway_crosswalk.envs.config.TRAINING_ONLY_KEYS`)."""
        return evaluation_options(self.env_options)


def read_run(run_dir: str | os.PathLike[str]) -> RunInfo:
    """Read ``run_dir``: a training run (config.json) or a sweep run (result.json).

    :raises ValueError: naming the directory and what is missing (the directory, its
        config.json / result.json, a key, or the model of a learner: a model is written when
        the training finishes).
    """
    run = RunDir(run_dir)
    if not run.path.is_dir():
        raise ValueError(f"Run directory {str(run.path)!r} does not exist.")
    source = run.config_path if run.config_path.is_file() else run.result_path
    if not source.is_file():
        raise ValueError(
            f"{str(run.path)!r} is not a run directory: it has no config.json or result.json."
        )
    data = read_json(source)
    if not isinstance(data, dict):
        raise ValueError(f"{str(source)!r} is not a JSON object.")
    try:
        setting = get_setting(data["setting"])
        ped_noise, av_noise, seed = (
            float(data["ped_noise"]),
            float(data["av_noise"]),
            int(data["seed"]),
        )
    except KeyError as error:
        raise ValueError(f"{str(source)!r} lacks the key {error.args[0]!r}.") from None
    models: dict[str, Path | None] = {"av": None, "pedestrian": None}
    for agent in setting.learners:
        model = run.model_path(agent)
        if not model.is_file():
            raise ValueError(
                f"{str(run.path)!r} is a setting-{setting.name} run without {model.name} "
                "(a model is written when the training finishes)."
            )
        models[agent] = model
    env_options = data.get("env_options")
    if env_options is None:  # a sweep run's result.json keeps them among its train options
        env_options = (data.get("train_options") or {}).get("env_options") or {}
    if not isinstance(env_options, dict):
        raise ValueError(f"{str(source)!r}: env_options is not a JSON object.")
    return RunInfo(
        run.path,
        setting,
        ped_noise,
        av_noise,
        seed,
        models["av"],
        models["pedestrian"],
        env_options,
    )
