"""A ``validated-average`` sweep's choices checked again on more validation episodes, changing
nothing.

A run trained with ``select="validated-average"`` kept one of its candidates (the weight
average, or one of the averaged models 'ep6000', ..., 'final') after validating each on
``validation_episodes`` episodes (500 by default). :func:`recheck_selection` asks whether that
choice is limited by so few episodes: it validates every candidate of every such run again,
on the run's own validation episodes (disjoint from its final evaluation's; on the run's own
evaluation engine, the default, the first N are those the run used), and applies the same
rule (:func:`~highway_crosswalk.training.common.validated_choice`) at the new size. The run
directories are only read; the CSV file has a row per run and candidate.
"""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from highway_crosswalk.agents import load_agent
from highway_crosswalk.common.checks import check_choice, check_positive_int
from highway_crosswalk.common.rundir import RunDir
from highway_crosswalk.envs.settings import get_setting
from highway_crosswalk.evaluation.evaluator import DEFAULT_ENGINE, ENGINES
from highway_crosswalk.training.common import average_candidates, validate, validated_choice

#: The validation metrics written per candidate.
METRICS = ("collision_rate", "timeout_rate", "av_duration_mean")


def candidate_paths(
    rundir: RunDir, config: dict[str, Any]
) -> tuple[str, dict[str, dict[str, Path]]]:
    """The run's recorded choice and its candidates' model paths. Where the run kept another
    model than the average, its model is that one, and the average is in RUN/average/."""
    agents = tuple(get_setting(config["setting"]).learners)
    kept = json.loads(rundir.selection_path.read_text(encoding="utf-8"))["chosen"]
    candidates = average_candidates(rundir, agents, int(config["episodes"]))
    if kept != "average":
        candidates["average"] = {a: rundir.averaged_model_path(a) for a in agents}
    return kept, candidates


def recheck_run(rundir: RunDir, episodes: int, engine: str | None = None) -> list[dict[str, Any]]:
    """A row per candidate of one run: its validation on ``episodes`` episodes (on ``engine``,
    by default the run's own), the run's recorded choice and the rule's choice at that size."""
    config = json.loads(rundir.config_path.read_text(encoding="utf-8"))
    setting = get_setting(config["setting"])
    kept, candidates = candidate_paths(rundir, config)
    metrics = {
        name: validate(
            setting,
            float(config["ped_noise"]),
            float(config["av_noise"]),
            int(config["seed"]),
            {a: load_agent(path, agent=a) for a, path in paths.items()},
            episodes,
            config.get("env_options") or {},
            engine or config.get("eval_engine", DEFAULT_ENGINE),
        )
        for name, paths in candidates.items()
    }
    chosen = validated_choice(metrics, episodes)
    return [
        {
            "run_id": rundir.path.name,
            "setting": config["setting"],
            "ped_noise": config["ped_noise"],
            "seed": config["seed"],
            "candidate": name,
            "validation_episodes": episodes,
            **{k: m[k] for k in METRICS},
            "kept": kept,
            "chosen": chosen,
        }
        for name, m in metrics.items()
    ]


def selected_runs(sweep: str | os.PathLike[str]) -> list[Path]:
    """The run directories of SWEEP/runs that recorded a validated-average choice
    (selection.json), sorted.

    :raises ValueError: where there is none.
    """
    root = Path(sweep) / "runs"
    runs = (
        []
        if not root.is_dir()
        else [p for p in root.iterdir() if RunDir(p).selection_path.is_file()]
    )
    if not runs:
        raise ValueError(f"{str(root)!r} holds no run with a selection.json")
    return sorted(runs)


def recheck_selection(
    sweep: str | os.PathLike[str],
    validation_episodes: int,
    out: str | os.PathLike[str],
    engine: str | None = None,
    progress: bool = True,
) -> list[dict[str, Any]]:
    """Validate the candidates of the sweep's validated-average runs again and write the rows
    (:func:`recheck_run`) to the CSV file ``out``; returns them.

    :param sweep: a sweep directory of runs trained with ``select="validated-average"``.
    :param validation_episodes: validation episodes per candidate.
    :param out: the CSV file to write (its folder created if needed).
    :param engine: the evaluation engine, 'reference' or 'vector' (default: each run's own).
    :param progress: show a progress bar over the runs.
    :raises ValueError: for a bad number of episodes or engine, or a sweep without such runs.
    """
    validation_episodes = check_positive_int("validation_episodes", validation_episodes)
    if engine is not None:
        check_choice("engine", engine, ENGINES)
    rows: list[dict[str, Any]] = []
    for path in tqdm(selected_runs(sweep), desc="runs", unit="run", disable=not progress):
        rows += recheck_run(RunDir(path), validation_episodes, engine)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(out, "w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    return rows


def changed_choices(rows: list[dict[str, Any]]) -> list[tuple[str, str, str]]:
    """(run id, recorded choice, choice at the new size) of each run whose choice changes."""
    return sorted({(r["run_id"], r["kept"], r["chosen"]) for r in rows if r["kept"] != r["chosen"]})
