"""The jobs of a sweep, each run in a worker process (or a Ray task): one run, trained as a
fleet of one or evaluated with the rules (:func:`execute_run`), or one fleet of runs
(:func:`train_fleet_job`, timed by :func:`timed_fleet_job`). Each job writes and returns its
runs' records (result.json)."""

from __future__ import annotations

import contextlib
import logging
import os
import time
import traceback
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import IO, Any

from highway_crosswalk.common.files import package_versions
from highway_crosswalk.common.rundir import RunDir
from highway_crosswalk.envs.config import evaluation_options
from highway_crosswalk.evaluation.evaluator import evaluate
from highway_crosswalk.experiments.results import failed_record
from highway_crosswalk.experiments.specs import TRAINER, RunSpec, spec_from_dict

logger = logging.getLogger(__name__)

#: Seconds of training between a sweep fleet's checkpoints (OUT/fleets/<fleet id>.ckpt).
FLEET_CHECKPOINT_SECONDS = 600.0

#: A wall-clock interval: (start, end), ``time.time()`` seconds since the epoch.
Interval = tuple[float, float]
#: The arguments of :func:`train_fleet_job`, in order: specs, run dirs, device, progress,
#: position, checkpoint, slots.
FleetJob = tuple[Sequence[Mapping[str, Any]], Sequence[str], str, bool, int, str | None, int | None]
#: The attribute of an exception raised by :func:`timed_fleet_job` that holds its interval: set
#: on the exception itself, it keeps its type and is pickled with it back from a worker process.
_INTERVAL_ATTRIBUTE = "training_interval"


def run_record(
    spec: RunSpec, run: RunDir, metrics: Mapping[str, Any] | None, error: str, wall_time: float
) -> dict[str, Any]:
    """The run's result.json: its spec, status (failed where there is an ``error``), metrics,
    wall time, the trainer's time (from status.json) and package versions."""
    return {
        **spec.to_dict(),
        "trainer": TRAINER,
        "train_options": spec.train_options,
        "status": "failed" if error else "ok",
        "metrics": dict(metrics or {}),
        "error": error,
        "wall_time": wall_time,
        **run.training_time(),
        "versions": package_versions(),
    }


@contextlib.contextmanager
def _run_log(run: RunDir) -> Iterator[IO[str]]:
    """Everything printed inside goes to the run's run.log (appended)."""
    run.path.mkdir(parents=True, exist_ok=True)
    with (
        open(run.run_log_path, "a", encoding="utf-8") as log,
        contextlib.redirect_stdout(log),
        contextlib.redirect_stderr(log),
    ):
        yield log


def _stamp() -> str:
    return time.strftime("%Y-%m-%d %H:%M:%S")


# ----------------------------------------------------------------- one run


def _evaluate_rules(spec: RunSpec) -> dict[str, Any]:
    return evaluate(
        spec.setting,
        ped_noise=spec.ped_noise,
        av_noise=spec.av_noise,
        episodes=spec.eval_episodes,
        seed=spec.seed,
        progress=False,
        # the sweep's environment keys and evaluation engine, as its trained runs have them
        env_config=evaluation_options(spec.env_options),
        engine=spec.eval_engine,
    ).to_dict()


def execute_run(spec: RunSpec, run_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """Run ``spec`` in ``run_dir`` and record it there as result.json; returns that record.

    Setting X is evaluated with the rules; settings 1 and 2 are trained as a fleet of this
    one run (:func:`train_fleet_job`), checkpointed to ``run_dir/checkpoint.pt`` as
    :func:`~highway_crosswalk.training.train` does, so that a run interrupted (a Ray task
    stopped) resumes where it was. Everything the run
    prints goes to ``run_dir/run.log``. An exception is caught and recorded (status
    ``failed``, the error and its traceback in the log), so one bad run never stops a sweep.
    """
    run = RunDir(run_dir)
    if spec.trains:
        try:
            # RUN/checkpoint.pt, as train() keeps it: an interrupted run resumes from it
            job = ([spec.to_dict()], [str(run.path)], "cpu", False, 0, str(run.checkpoint_path))
            return train_fleet_job(*job)[0]
        except Exception as caught:  # noqa: BLE001 - recorded as the sweep records a fleet's
            with _run_log(run) as log:
                traceback.print_exc(file=log)
            record = failed_record(
                spec.to_dict(), f"fleet failed: {type(caught).__name__}: {caught}"
            )
            run.write_result(record)
            return record
    start = time.perf_counter()
    metrics, error = None, ""
    with _run_log(run) as log:
        print(f"--- {_stamp()} run {spec.run_id}", flush=True)
        try:
            metrics = _evaluate_rules(spec)
        except Exception as caught:  # noqa: BLE001 - a sweep records every failure and goes on
            traceback.print_exc(file=log)
            error = f"{type(caught).__name__}: {caught}"
        record = run_record(spec, run, metrics, error, time.perf_counter() - start)
        print(f"--- status {record['status']} after {record['wall_time']:.1f} s", flush=True)
    run.write_result(record)
    return record


def execute_run_from_dict(spec: dict[str, Any], run_dir: str) -> dict[str, Any]:
    """Picklable entry point for workers: :func:`execute_run` of a spec as plain data."""
    return execute_run(spec_from_dict(spec), run_dir)


# ----------------------------------------------------------------- a fleet of runs


def fleet_options(spec: RunSpec) -> dict[str, Any]:
    """The spec's options that are the fleet's own, shared by a fleet (not its runs' noise,
    length and hyperparameters)."""
    options = spec.trainer_options
    for name in ("av_noise", "episodes", "eval_episodes"):
        options.pop(name)
    return options


def train_fleet_job(
    specs: Sequence[Mapping[str, Any]],
    run_dirs: Sequence[str],
    device: str,
    progress: bool,
    position: int,
    checkpoint: str | None = None,
    slots: int | None = None,
) -> list[dict[str, Any]]:
    """Train one fleet of a sweep's runs and record each run (result.json); returns the
    records, in order. Picklable, for a worker process.

    The fleet resumes from ``checkpoint`` where that file is there (and matches), else it
    starts afresh (an unfinished run of it is started over). A fleet that fails raises: its
    runs cannot be recorded one by one.

    :param specs: the runs (``asdict`` of :class:`RunSpec`), with the same trainer options
        (:func:`fleet_options`) and evaluation episodes; their hyperparameters may differ.
    :param run_dirs: each run's directory.
    :param device: torch device.
    :param progress: the fleet's progress bar, on line ``position``.
    :param checkpoint: the fleet's checkpoint file (None: none).
    :param slots: the fleet's runs training at once (FleetTrainer's ``slots``; None: all).
    """
    from highway_crosswalk.training.fleet import CheckpointMismatch, FleetRun, train_fleet

    members = [spec_from_dict(spec) for spec in specs]
    runs = [RunDir(path) for path in run_dirs]
    fleet = [
        FleetRun(
            spec.setting,
            spec.ped_noise,
            spec.av_noise,
            spec.seed,
            run.path,
            spec.episodes,
            hyperparams=spec.hyperparameters,
        )
        for spec, run in zip(members, runs, strict=True)
    ]
    start = time.perf_counter()
    at_once = "" if slots is None or slots >= len(members) else f", {slots} at a time"
    for run, spec in zip(runs, members, strict=True):
        with _run_log(run):
            print(
                f"--- {_stamp()} run {spec.run_id}: trained in a fleet of {len(members)} runs"
                f"{at_once}",
                flush=True,
            )

    def train(resume: bool) -> list[Any]:
        return train_fleet(
            fleet,
            episodes=max(s.episodes for s in members),
            eval_episodes=members[0].eval_episodes,
            device=device,
            progress=progress,
            overwrite=not resume,
            progress_position=position,
            checkpoint=checkpoint,
            checkpoint_every=FLEET_CHECKPOINT_SECONDS,
            resume=resume,
            slots=slots,
            **fleet_options(members[0]),
        )

    results = None
    if checkpoint is not None and Path(checkpoint).is_file():
        try:
            results = train(resume=True)
        except CheckpointMismatch as error:  # e.g. the sweep asks for other episodes now
            logger.warning("fleet %s starts over: %s", Path(checkpoint).stem, error)
    if results is None:
        results = train(resume=False)
    wall_time = time.perf_counter() - start
    records = []
    for run, spec, result in zip(runs, members, results, strict=True):
        record = run_record(spec, run, result.evaluation, "", wall_time)
        with _run_log(run):
            print(
                f"--- {_stamp()} status ok after {wall_time:.1f} s (the fleet's time)", flush=True
            )
        run.write_result(record)
        records.append(record)
    return records


def timed_fleet_job(job: FleetJob) -> tuple[list[dict[str, Any]], Interval]:
    """:func:`train_fleet_job` of ``job``, and the wall-clock interval it ran in: its runs'
    records and (start, end). Picklable, for a worker process.

    The interval spans the whole job: building the fleet, loading its checkpoint, training,
    the final evaluations (with slots a run is evaluated while the others train on, so they
    could not be told apart) and writing the records; it is the time the fleet held its core.
    An exception the job raises (KeyboardInterrupt after Ctrl-C, once the fleet has
    checkpointed, or a failure) carries the interval up to then: :func:`raised_interval`.

    :param job: the arguments of :func:`train_fleet_job`.
    """
    start = time.time()
    try:
        records = train_fleet_job(*job)
    except BaseException as error:
        setattr(error, _INTERVAL_ATTRIBUTE, (start, time.time()))
        raise
    return records, (start, time.time())


def raised_interval(error: BaseException) -> Interval | None:
    """The interval that :func:`timed_fleet_job` ran in until it raised ``error``; None where
    ``error`` did not come from it (e.g. a worker that died).

    :param error: the exception.
    """
    interval = getattr(error, _INTERVAL_ATTRIBUTE, None)
    return None if interval is None else (float(interval[0]), float(interval[1]))
