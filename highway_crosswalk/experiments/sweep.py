"""The paper's noise sweep: settings x alpha_ped x seeds, each a run, executed in parallel.

A run is one (setting, alpha_ped, seed): trained (settings 1, 2) with
:func:`highway_crosswalk.training.sb3.train`, then evaluated, or only evaluated (setting X).
:func:`execute_run` is the whole run and is the same code whichever backend executes it: a local
process pool (:mod:`concurrent.futures`) or Ray. A sweep directory holds::

    sweep.json                 the sweep's parameters (settings, noise levels, seeds, episodes)
    fleets/<fleet id>.ckpt     while the fleet trainer runs: each fleet's checkpoint (.json:
                               its runs), so that an interrupted fleet resumes where it was
    runs/<run id>/             one directory per run: its training files (settings 1, 2),
                               run.log (everything the run printed) and result.json
    results.csv                one row per run: parameters, metrics, wall time, versions, status
    summary.csv                per (setting, alpha_ped): median, 10 % and 90 % quantiles

Every file is written atomically (a temporary file, then :func:`os.replace`). Running the same
sweep again skips runs whose result.json says ``ok`` and runs (or resumes) the others; a run
that raises is recorded with status ``failed`` and its error, and the others go on.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import json
import logging
import math
import os
import time
import traceback
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from highway_crosswalk.common.interrupts import deferred_interrupt
from highway_crosswalk.envs.settings import get_setting

logger = logging.getLogger(__name__)

#: The paper's alpha_ped grid.
PAPER_PED_NOISES = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5)
#: The metrics summarised across seeds, and their columns in results.csv: the paper's four, then
#: the shares of episodes in which each agent arrived (which agent a timeout left on its way).
METRICS = ("collision_rate", "timeout_rate", "av_duration_mean", "ped_duration_mean",
           "av_arrival_rate", "ped_arrival_rate")
#: Quantiles of the band (the paper's 80 % interval) and the median.
QUANTILES = {"median": 0.5, "q10": 0.1, "q90": 0.9}
BACKENDS = ("local", "ray")
#: The error recorded for a run stopped by Ctrl-C (its checkpoint kept).
INTERRUPTED = "interrupted (Ctrl-C); run the same sweep again to resume it from its checkpoint"

RESULT_COLUMNS = (
    "run_id", "setting", "av_noise", "ped_noise", "seed", "episodes", "eval_episodes", "trainer",
    "status", *METRICS, "collisions", "eval_episodes_run", "wall_time", "train_seconds", "trained_until",
    "error", "versions",
)


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep.

    :param setting: '1', '2' or 'X'.
    :param ped_noise: alpha_ped, in training and evaluation (the paper trains at the level it evaluates).
    :param av_noise: alpha_AV (the paper's 0.05).
    :param seed: the run's seed (training and evaluation seeds derive from it).
    :param episodes: training episodes (settings 1, 2; the paper's 8,000).
    :param eval_episodes: evaluation episodes (the paper's 10,000).
    :param trainer: which trainer trains settings 1 and 2 (see :data:`TRAINERS`).
    :param train_options: extra keyword arguments of the trainer (hyperparameters, ...).
    """

    setting: str
    ped_noise: float
    av_noise: float = 0.05
    seed: int = 0
    episodes: int = 8000
    eval_episodes: int = 10_000
    trainer: str = "fleet"
    train_options: tuple[tuple[str, Any], ...] = ()

    @property
    def run_id(self) -> str:
        """The run's directory name, e.g. ``setting-1_ped-0.30_av-0.05_seed-3``."""
        return f"setting-{self.setting}_ped-{self.ped_noise:.2f}_av-{self.av_noise:.2f}_seed-{self.seed}"


def _versions() -> dict[str, str]:
    names = ("highway-crosswalk", "highway-env", "gymnasium", "stable-baselines3", "torch", "numpy")
    found = {}
    for name in names:
        try:
            found[name] = version(name)
        except PackageNotFoundError:
            found[name] = "not installed"
    return found


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` so that readers see the old or the new file, never a part."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def read_result(run_dir: Path) -> dict[str, Any] | None:
    """The run's result.json, or None when it has none (or an unreadable one). A record
    written before ``train_seconds`` / ``trained_until`` existed gets them from the run's
    status.json."""
    try:
        record = json.loads((run_dir / "result.json").read_text(encoding="utf-8"))
    except (FileNotFoundError, json.JSONDecodeError):
        return None
    if "train_seconds" not in record or "trained_until" not in record:
        record.update(_training_time(run_dir))
    return record


def _training_time(run_dir: Path) -> dict[str, float | None]:
    """The trainer's own time for the run from its status.json: ``train_seconds`` (for the
    fleet, the time of the whole fleet the run was part of, over all its sessions; for the SB3
    trainer, its last session's) and ``trained_until`` (the fleet's: when its training ended,
    epoch seconds; for a fleet run recorded before that existed, when its logs were last
    written, as its fleet closed them); None where the run has no such record."""
    try:
        status = json.loads((run_dir / "status.json").read_text(encoding="utf-8"))
    except (FileNotFoundError, json.JSONDecodeError):
        status = {}
    seconds = status.get("train_seconds", status.get("last_session_seconds"))
    until = status.get("trained_until")
    if until is None and seconds is not None and status.get("trainer") == "fleet":
        # recorded before trained_until existed: its logs were last written when its fleet
        # closed them, at the end of the fleet's training
        logs = [path.stat().st_mtime for path in run_dir.glob("*_log.csv")]
        until = max(logs) if logs else None
    return {"train_seconds": None if seconds is None else float(seconds),
            "trained_until": None if until is None else float(until)}


# ----------------------------------------------------------------- one run


def _finished_eval(run_dir: Path) -> dict[str, Any] | None:
    """eval.json of a run whose status.json says finished, else None."""
    status_path = run_dir / "status.json"
    status = json.loads(status_path.read_text(encoding="utf-8")) if status_path.is_file() else None
    if status and status.get("finished") and (run_dir / "eval.json").is_file():
        return json.loads((run_dir / "eval.json").read_text(encoding="utf-8"))
    return None


def _train_sb3(spec: RunSpec, run_dir: Path) -> dict[str, Any]:
    """Train with the agents issue's SB3 trainer (resuming a checkpointed run), return eval.json."""
    found = _finished_eval(run_dir)
    if found is not None:
        return found
    from highway_crosswalk.training.sb3 import train

    has_checkpoint = (run_dir / "checkpoints" / "state.json").is_file()
    has_anything = (run_dir / "status.json").is_file() or (run_dir / "config.json").exists()
    train(
        spec.setting,
        ped_noise=spec.ped_noise,
        av_noise=spec.av_noise,
        seed=spec.seed,
        episodes=spec.episodes,
        out=run_dir,
        resume=has_checkpoint,
        overwrite=has_anything and not has_checkpoint,
        progress=False,
        eval_episodes=spec.eval_episodes,
        **dict(spec.train_options),
    )
    return json.loads((run_dir / "eval.json").read_text(encoding="utf-8"))


def _fleet_run(spec: RunSpec, run_dir: Path) -> Any:
    from highway_crosswalk.training.fleet.trainer import FleetRun

    return FleetRun(spec.setting, spec.ped_noise, spec.av_noise, spec.seed, run_dir, spec.episodes)


def _train_fleet(spec: RunSpec, run_dir: Path) -> dict[str, Any]:
    """The fleet trainer (:mod:`highway_crosswalk.training.fleet.trainer`): :func:`run_sweep` trains all
    pending fleet runs together first; a run found unfinished here (its fleet failed, or it is
    run outside a sweep) is trained alone, a fleet of one, started over. Returns eval.json."""
    found = _finished_eval(run_dir)
    if found is not None:
        return found
    from highway_crosswalk.training.fleet.trainer import train_fleet

    has_anything = (run_dir / "status.json").is_file() or (run_dir / "config.json").exists()
    train_fleet([_fleet_run(spec, run_dir)], episodes=spec.episodes, eval_episodes=spec.eval_episodes,
                progress=False, overwrite=has_anything, **dict(spec.train_options))
    return json.loads((run_dir / "eval.json").read_text(encoding="utf-8"))


#: Trainers by name: each trains the run's learners into ``run_dir`` and returns the metrics of
#: its final evaluation (the schema of ``evaluate --json``).
TRAINERS: dict[str, Callable[[RunSpec, Path], dict[str, Any]]] = {"sb3": _train_sb3, "fleet": _train_fleet}


def _learners(spec: RunSpec) -> int:
    return len(get_setting(spec.setting).learners)


def shard_runs(specs: Sequence[RunSpec], shards: int) -> list[list[RunSpec]]:
    """Split ``specs`` into at most ``shards`` fleets of about equal work: by learners (a
    setting-2 run has two), largest first, each into the lightest fleet so far; order kept
    within a fleet."""
    loads = [0] * max(1, min(shards, len(specs)))
    groups: list[list[RunSpec]] = [[] for _ in loads]
    for spec in sorted(specs, key=_learners, reverse=True):  # stable: ties keep their order
        lightest = loads.index(min(loads))
        groups[lightest].append(spec)
        loads[lightest] += _learners(spec)
    order = {spec.run_id: i for i, spec in enumerate(specs)}
    return [sorted(group, key=lambda spec: order[spec.run_id]) for group in groups if group]


def default_fleet_device() -> str:
    """The fleet trainer's device where none is asked for: 'cuda' where torch sees a GPU,
    else 'cpu'."""
    import torch

    return "cuda" if torch.cuda.is_available() else "cpu"


#: Seconds of training between a sweep fleet's checkpoints (OUT/fleets/<fleet id>.ckpt).
FLEET_CHECKPOINT_SECONDS = 600.0


def fleet_id(specs: Sequence[RunSpec]) -> str:
    """A fleet's name in OUT/fleets/: a digest of its members' run ids (sorted)."""
    return hashlib.sha1("\n".join(sorted(spec.run_id for spec in specs)).encode()).hexdigest()[:12]


def _on_pool(calls: Sequence[tuple[Callable[..., Any], tuple[Any, ...]]], workers: int,
             ended: Callable[[int, Any, BaseException | None], None]) -> bool:
    """Run ``calls`` (function, arguments) on a pool of ``workers`` fresh processes, at most
    ``workers`` at a time, calling ``ended(index, result, error)`` in this process as each ends.
    Returns whether the pool was interrupted.

    Ctrl-C reaches the workers too (they share the terminal's process group): each running call
    checkpoints and stops. Then no other call starts, which is why calls are handed to the pool
    one per free worker (a pool's own queue starts the next ones). A call ending in
    KeyboardInterrupt alone (its worker signalled) stops the pool the same way.
    """
    import multiprocessing

    waiting = list(range(len(calls)))[::-1]
    running: dict[Future, int] = {}
    # "spawn": workers start clean, without the parent's torch threads or open files.
    with deferred_interrupt() as interrupted, ProcessPoolExecutor(
        max_workers=max(1, min(workers, len(calls))), mp_context=multiprocessing.get_context("spawn")
    ) as pool:
        while waiting or running:
            while waiting and len(running) < workers and not interrupted[0]:
                index = waiting.pop()
                function, arguments = calls[index]
                running[pool.submit(function, *arguments)] = index
            if not running:
                break
            done, _ = wait(running, timeout=0.5, return_when=FIRST_COMPLETED)
            for future in done:
                error = future.exception()
                if isinstance(error, KeyboardInterrupt):
                    interrupted[0] = True
                ended(running.pop(future), None if error else future.result(), error)
        return interrupted[0]


def _train_fleet_shard(specs: Sequence[dict[str, Any]], runs_dir: str, device: str, progress: bool,
                       position: int, checkpoint: str | None = None) -> None:
    """Train one fleet of a sweep (picklable, for a worker process): from its checkpoint where
    one is there, else afresh (an unfinished run of the fleet is started over)."""
    from highway_crosswalk.training.fleet.trainer import CheckpointMismatch, train_fleet

    members = [_spec_from_dict(spec) for spec in specs]
    runs = [_fleet_run(spec, Path(runs_dir) / spec.run_id) for spec in members]

    def train(resume: bool) -> None:
        train_fleet(runs, episodes=max(s.episodes for s in members), eval_episodes=members[0].eval_episodes,
                    device=device, progress=progress, overwrite=not resume, progress_position=position,
                    checkpoint=checkpoint, checkpoint_every=FLEET_CHECKPOINT_SECONDS, resume=resume,
                    **dict(members[0].train_options))

    if checkpoint is not None and Path(checkpoint).is_file():
        try:
            train(resume=True)
            return
        except CheckpointMismatch as error:  # e.g. the sweep asks for other episodes now
            logger.warning("fleet %s starts over: %s", Path(checkpoint).stem, error)
    train(resume=False)


def _plan_fleets(groups: Mapping[Any, list[RunSpec]], fleets_dir: Path, workers: int
                 ) -> list[list[RunSpec]]:
    """The fleets to train: first each checkpointed fleet whose runs are all still pending in
    one group (resumed as it was), then the group's other runs split into ``workers`` fleets
    (:func:`shard_runs`). A checkpoint no longer matching the pending runs is deleted.

    The other runs get ``workers`` fleets even beside resumed ones: the pool starts them as
    resumed fleets end, and one fleet for all would train them on a single core."""
    plans: list[list[RunSpec]] = []
    left = {key: list(members) for key, members in groups.items()}
    for meta in sorted(fleets_dir.glob("*.json")) if fleets_dir.is_dir() else []:
        ids = json.loads(meta.read_text(encoding="utf-8")).get("runs", [])
        checkpoint = meta.with_suffix(".ckpt")
        for key, members in left.items():
            by_id = {spec.run_id: spec for spec in members}
            if checkpoint.is_file() and ids and all(run_id in by_id for run_id in ids):
                plans.append([by_id[run_id] for run_id in ids])
                left[key] = [spec for spec in members if spec.run_id not in set(ids)]
                break
        else:
            logger.warning("dropping fleet checkpoint %s: its runs are no longer all pending", meta.stem)
            checkpoint.unlink(missing_ok=True)
            meta.unlink()
    for members in left.values():
        if members:
            plans += shard_runs(members, workers)
    return plans


def _train_fleets(specs: Sequence[RunSpec], runs_dir: Path, device: str, progress: bool,
                  workers: int = 1) -> tuple[dict[str, str], bool]:
    """Train the pending fleet runs of a sweep, one fleet per set of (train_options,
    eval_episodes), before the other runs; returns the error of each run whose fleet failed
    (or was interrupted), and whether the sweep was interrupted (Ctrl-C).

    On the CPU the runs of a set are split into ``workers`` fleets (:func:`shard_runs`) trained
    side by side in worker processes, one core each; on CUDA a set is one fleet in this process.
    Each fleet keeps a checkpoint in OUT/fleets/ (every :data:`FLEET_CHECKPOINT_SECONDS`), so
    that a sweep started again resumes an interrupted fleet where it was.
    """
    groups: dict[tuple[str, int], list[RunSpec]] = {}  # options may hold lists: keyed by repr
    for spec in specs:
        if _finished_eval(runs_dir / spec.run_id) is None:
            (runs_dir / spec.run_id).mkdir(parents=True, exist_ok=True)
            groups.setdefault((repr(spec.train_options), spec.eval_episodes), []).append(spec)
    fleets_dir = runs_dir.parent / "fleets"
    fleets = _plan_fleets(groups, fleets_dir, workers if device == "cpu" else 1)
    jobs = []
    for i, shard in enumerate(fleets):
        name = fleet_id(shard)
        fleets_dir.mkdir(parents=True, exist_ok=True)
        write_atomic(fleets_dir / f"{name}.json", json.dumps({"runs": [spec.run_id for spec in shard]}, indent=2))
        jobs.append(([asdict(spec) for spec in shard], str(runs_dir), device, progress, i % workers,  # bar line
                     str(fleets_dir / f"{name}.ckpt")))
    errors: dict[str, str] = {}

    def done(shard: Sequence[RunSpec]) -> None:
        (fleets_dir / f"{fleet_id(shard)}.json").unlink(missing_ok=True)

    def failed(shard: Sequence[RunSpec], error: BaseException) -> None:
        logger.error("fleet of %d runs failed: %s: %s", len(shard), type(error).__name__, error)
        trace = "".join(traceback.format_exception(error))  # a worker's includes its remote traceback
        for spec in shard:
            errors[spec.run_id] = f"fleet failed: {type(error).__name__}: {error}"
            with open(runs_dir / spec.run_id / "run.log", "a", encoding="utf-8") as log:
                log.write(f"--- {time.strftime('%Y-%m-%d %H:%M:%S')} fleet of {len(shard)} runs failed\n{trace}")

    if len(jobs) <= 1 or workers == 1:
        for shard, job in zip(fleets, jobs, strict=True):
            try:
                _train_fleet_shard(*job)
                done(shard)
            except KeyboardInterrupt:  # the fleet checkpointed first
                errors.update(dict.fromkeys((spec.run_id for spec in shard), INTERRUPTED))
                return errors, True
            except Exception as error:  # noqa: BLE001 - recorded per run, the other fleets go on
                failed(shard, error)
        return errors, False

    def ended(index: int, result: Any, error: BaseException | None) -> None:
        if error is None:
            done(fleets[index])
        elif isinstance(error, KeyboardInterrupt):
            errors.update(dict.fromkeys((spec.run_id for spec in fleets[index]), INTERRUPTED))
        else:
            failed(fleets[index], error)

    interrupted = _on_pool([(_train_fleet_shard, job) for job in jobs], workers, ended)
    return errors, interrupted


def _evaluate_rules(spec: RunSpec) -> dict[str, Any]:
    from highway_crosswalk.evaluation.evaluator import evaluate

    return evaluate(
        spec.setting,
        ped_noise=spec.ped_noise,
        av_noise=spec.av_noise,
        episodes=spec.eval_episodes,
        seed=spec.seed,
        progress=False,
    ).to_dict()


def execute_run(spec: RunSpec, run_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """Run ``spec`` in ``run_dir`` and record it there as result.json; returns that record.

    Everything the run prints goes to ``run_dir/run.log``. An exception is caught and recorded
    (status ``failed``, the error and its traceback in the log), so one bad run never stops a
    sweep. The same function runs in a local worker process or a Ray task.
    """
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    record: dict[str, Any] = {**asdict(spec), "run_id": spec.run_id, "train_options": dict(spec.train_options)}
    with open(run_dir / "run.log", "a", encoding="utf-8") as log, contextlib.redirect_stdout(
        log
    ), contextlib.redirect_stderr(log):
        print(f"--- {time.strftime('%Y-%m-%d %H:%M:%S')} run {spec.run_id}", flush=True)
        try:
            setting = get_setting(spec.setting)
            if setting.trains:
                if spec.trainer not in TRAINERS:
                    raise ValueError(f"Unknown trainer {spec.trainer!r}; allowed: {sorted(TRAINERS)}.")
                metrics = TRAINERS[spec.trainer](spec, run_dir)
            else:
                metrics = _evaluate_rules(spec)
            record.update(status="ok", metrics=metrics, error="")
        except Exception as error:  # noqa: BLE001 - a sweep records every failure and goes on
            traceback.print_exc(file=log)
            record.update(status="failed", metrics={}, error=f"{type(error).__name__}: {error}")
        record.update(wall_time=time.perf_counter() - start, **_training_time(run_dir),
                      versions=_versions())
        print(f"--- status {record['status']} after {record['wall_time']:.1f} s", flush=True)
    write_atomic(run_dir / "result.json", json.dumps(record, indent=2, allow_nan=False))
    return record


def _spec_from_dict(spec: Mapping[str, Any]) -> RunSpec:
    """``RunSpec`` from plain data (``asdict`` output, whose train_options pickle as lists)."""
    return RunSpec(**{**spec, "train_options": tuple(tuple(item) for item in spec.get("train_options", ()))})


def _execute_run_from_dict(spec: dict[str, Any], run_dir: str) -> dict[str, Any]:
    """Picklable entry point for workers: ``RunSpec`` from plain data."""
    return execute_run(_spec_from_dict(spec), run_dir)


# ----------------------------------------------------------------- a sweep


def make_specs(
    settings: Sequence[str],
    ped_noises: Sequence[float],
    seeds: int | Sequence[int],
    av_noise: float = 0.05,
    episodes: int = 8000,
    eval_episodes: int = 10_000,
    trainer: str = "fleet",
    train_options: Mapping[str, Any] | None = None,
) -> list[RunSpec]:
    """The runs of a sweep: every setting x alpha_ped x seed (``seeds``: a count or a list)."""
    seed_list = list(range(seeds)) if isinstance(seeds, int) else list(seeds)
    if not seed_list:
        raise ValueError("A sweep needs at least one seed.")
    if any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in seed_list):
        raise ValueError(f"Seeds must be non-negative integers; got {seed_list}.")
    for noise in (*ped_noises, av_noise):
        if not (isinstance(noise, (int, float)) and math.isfinite(noise) and noise >= 0):
            raise ValueError(f"Noise levels must be finite numbers >= 0; got {noise!r}.")
    for count, name in ((episodes, "episodes"), (eval_episodes, "eval_episodes")):
        if not isinstance(count, int) or count <= 0:
            raise ValueError(f"{name} must be a positive integer; got {count!r}.")
    names = [get_setting(s).name for s in settings]
    if trainer not in TRAINERS:
        raise ValueError(f"Unknown trainer {trainer!r}; allowed: {sorted(TRAINERS)}.")
    options = tuple(sorted((train_options or {}).items()))
    return [
        RunSpec(name, float(noise), float(av_noise), seed, episodes, eval_episodes, trainer, options)
        for name in dict.fromkeys(names)
        for noise in dict.fromkeys(ped_noises)
        for seed in seed_list
    ]


def _row(record: Mapping[str, Any]) -> dict[str, Any]:
    metrics = record.get("metrics") or {}
    row = {column: record.get(column, "") for column in RESULT_COLUMNS}
    for metric in METRICS:
        value = metrics.get(metric)
        if value is None and metric.endswith("_arrival_rate") and metrics.get("episodes"):
            # records written before the arrival rates were metrics still hold the counts
            arrivals = metrics.get(metric.replace("_arrival_rate", "_arrivals"))
            value = None if arrivals is None else arrivals / metrics["episodes"]
        row[metric] = "" if value is None else value
    row["collisions"] = metrics.get("collisions", "")
    row["eval_episodes_run"] = metrics.get("episodes", "")
    row["versions"] = json.dumps(record.get("versions", {}), sort_keys=True)
    return row


def write_results(out: Path, records: Iterable[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Write results.csv (one row per run, sorted by setting, alpha_ped, seed); returns the rows."""
    rows = sorted(
        (_row(r) for r in records), key=lambda r: (str(r["setting"]), float(r["ped_noise"]), int(r["seed"]))
    )
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=RESULT_COLUMNS)
    writer.writeheader()
    writer.writerows(rows)
    write_atomic(out / "results.csv", buffer.getvalue())
    return rows


def summarise(rows: Iterable[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per (setting, alpha_AV, alpha_ped): the median and 10 % / 90 % quantiles of each metric
    over the runs with status ``ok`` (numpy's default linear interpolation; durations that a run
    could not measure are left out)."""
    groups: dict[tuple[str, float, float], list[Mapping[str, Any]]] = {}
    for row in rows:
        if row["status"] != "ok":
            continue
        key = (str(row["setting"]), float(row["av_noise"]), float(row["ped_noise"]))
        groups.setdefault(key, []).append(row)
    summary = []
    for (setting, av_noise, ped_noise), members in sorted(groups.items()):
        entry: dict[str, Any] = {
            "setting": setting, "av_noise": av_noise, "ped_noise": ped_noise, "runs": len(members),
        }
        for metric in METRICS:
            values = np.array([float(m[metric]) for m in members if m.get(metric) not in ("", None)])
            for suffix, q in QUANTILES.items():
                entry[f"{metric}_{suffix}"] = float(np.quantile(values, q)) if values.size else ""
        summary.append(entry)
    return summary


def write_summary(out: Path, summary: Sequence[Mapping[str, Any]]) -> None:
    """Write summary.csv from :func:`summarise`'s rows."""
    columns = ["setting", "av_noise", "ped_noise", "runs"] + [
        f"{metric}_{suffix}" for metric in METRICS for suffix in QUANTILES
    ]
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns)
    writer.writeheader()
    writer.writerows(summary)
    write_atomic(out / "summary.csv", buffer.getvalue())


@dataclass
class SweepOutcome:
    """What a call of :func:`run_sweep` did."""

    records: list[dict[str, Any]]
    """result.json of every run of the sweep."""
    executed: list[str]
    """Run ids executed by this call."""
    skipped: list[str]
    """Run ids that were already finished and were skipped."""

    @property
    def failed(self) -> list[str]:
        """Run ids whose status is ``failed``."""
        return [r["run_id"] for r in self.records if r.get("status") != "ok"]


def run_sweep(
    specs: Sequence[RunSpec],
    out: str | os.PathLike[str],
    workers: int | None = None,
    backend: str = "local",
    ray_address: str | None = None,
    progress: bool = True,
    run: Callable[[dict[str, Any], str], dict[str, Any]] = _execute_run_from_dict,
    device: str = "cpu",
) -> SweepOutcome:
    """Execute the runs of ``specs`` that are not finished in ``out``, in parallel, and write
    results.csv and summary.csv (after every finished run, so a killed sweep keeps its rows).

    :param specs: the runs (see :func:`make_specs`).
    :param out: the sweep directory.
    :param workers: parallel runs (default: the machine's cores, ``os.cpu_count()``).
    :param backend: 'local' (a process pool) or 'ray' (Ray tasks, one CPU each).
    :param ray_address: the Ray cluster to join (``ray.init(address=...)``); None starts a
        local Ray with ``workers`` CPUs.
    :param progress: an overall tqdm bar (runs done of total, ETA) on stderr.
    :param run: the function executing one run (default :func:`execute_run`); a picklable
        module-level function of (spec as dict, run dir).
    :param device: torch device of the fleet trainer (``trainer="fleet"``; default 'cpu'). Its
        pending setting-1/2 runs are trained first: on the CPU as ``workers`` fleets side by side
        (one process and core each, :func:`shard_runs`), on CUDA as one fleet in this process;
        then each is recorded (result.json) by ``run`` as the other runs are.
    """
    if backend not in BACKENDS:
        raise ValueError(f"Unknown backend {backend!r}; allowed: {list(BACKENDS)}.")
    if device not in ("cpu", "cuda"):
        raise ValueError(f"Unknown device {device!r}; allowed: ['cpu', 'cuda'].")
    workers = workers or os.cpu_count() or 1
    if workers < 1:
        raise ValueError(f"workers must be a positive integer; got {workers!r}.")
    out = Path(out)
    runs_dir = out / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    write_atomic(
        out / "sweep.json",
        json.dumps({"runs": [asdict(s) | {"run_id": s.run_id} for s in specs], "versions": _versions()}, indent=2),
    )
    records: dict[str, dict[str, Any]] = {}
    todo: list[RunSpec] = []
    for spec in specs:
        previous = read_result(runs_dir / spec.run_id)
        if previous is not None and previous.get("status") == "ok":
            records[spec.run_id] = previous
        else:
            todo.append(spec)
    skipped = list(records)
    bar = tqdm(total=len(specs), initial=len(skipped), desc="sweep runs", unit="run", disable=not progress)

    def finished(record: dict[str, Any]) -> None:
        records[record["run_id"]] = record
        rows = write_results(out, records.values())
        write_summary(out, summarise(rows))
        bar.update(1)
        failed = sum(r.get("status") != "ok" for r in records.values())
        bar.set_postfix(failed=failed)

    fleet_specs = [s for s in todo if s.trainer == "fleet" and get_setting(s.setting).trains]
    fleet_errors, interrupted = (_train_fleets(fleet_specs, runs_dir, device, progress, workers)
                                 if fleet_specs else ({}, False))
    jobs = [(asdict(spec), str(runs_dir / spec.run_id)) for spec in todo if spec.run_id not in fleet_errors]
    try:
        for spec in todo:
            if spec.run_id in fleet_errors:
                record = _failed_record(asdict(spec), fleet_errors[spec.run_id])
                write_atomic(runs_dir / spec.run_id / "result.json", json.dumps(record, indent=2, allow_nan=False))
                finished(record)
        if interrupted:  # the fleets kept their checkpoints; the other runs wait for the next sweep
            raise KeyboardInterrupt
        if not jobs:
            pass
        elif backend == "ray":
            _run_on_ray(jobs, workers, ray_address, run, finished)
        elif workers == 1:
            for job in jobs:
                finished(run(*job))
        else:
            _run_on_pool(jobs, workers, run, finished)
    finally:
        bar.close()
    rows = write_results(out, records.values())
    write_summary(out, summarise(rows))
    return SweepOutcome(
        records=[records[s.run_id] for s in specs if s.run_id in records],
        executed=[s.run_id for s in todo],
        skipped=skipped,
    )


def _run_on_pool(
    jobs: list[tuple[dict[str, Any], str]],
    workers: int,
    run: Callable[[dict[str, Any], str], dict[str, Any]],
    finished: Callable[[dict[str, Any]], None],
) -> None:
    def ended(index: int, result: Any, error: BaseException | None) -> None:
        if error is None:
            finished(result)
        elif isinstance(error, KeyboardInterrupt):
            finished(_failed_record(jobs[index][0], INTERRUPTED))
        else:
            finished(_failed_record(jobs[index][0], f"worker died: {type(error).__name__}: {error}"))

    if _on_pool([(run, job) for job in jobs], workers, ended):
        raise KeyboardInterrupt


def _failed_record(spec: dict[str, Any], error: str) -> dict[str, Any]:
    """The record of a run whose worker died before it could write its own."""
    return {
        **spec,
        "run_id": _spec_from_dict(spec).run_id,
        "status": "failed",
        "metrics": {},
        "error": error,
        "wall_time": 0.0,
        "train_seconds": None,
        "trained_until": None,
        "versions": _versions(),
    }


def _run_on_ray(
    jobs: list[tuple[dict[str, Any], str]],
    workers: int,
    ray_address: str | None,
    run: Callable[[dict[str, Any], str], dict[str, Any]],
    finished: Callable[[dict[str, Any]], None],
) -> None:
    try:
        import ray
    except ImportError as error:
        raise RuntimeError(
            "The Ray backend needs Ray: pip install 'highway-crosswalk[ray]'."
        ) from error
    started_here = not ray.is_initialized()
    if started_here:
        if ray_address:
            ray.init(address=ray_address, log_to_driver=False)
        else:
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
    try:
        task = ray.remote(num_cpus=1, max_retries=0)(run)
        pending = {task.remote(*job): job for job in jobs}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                spec, _ = pending.pop(ref)
                try:
                    record = ray.get(ref)
                except Exception as error:  # noqa: BLE001 - a lost worker fails its run only
                    record = _failed_record(spec, f"ray task failed: {type(error).__name__}: {error}")
                finished(record)
    finally:
        if started_here:
            ray.shutdown()
