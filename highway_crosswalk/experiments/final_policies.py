"""The final policies of a sweep whose runs kept another model (``select="best"``,
``"average"`` or ``"validated-average"``), evaluated as the paper evaluates its final ones.

A run that selects keeps its final models, those after its last training episode, in
RUN/final/; the selection does not change the training, so they are the models that the same
run with ``select="final"`` ends with. :func:`evaluate_final_policies` evaluates them as the
trainers evaluate a run's model (the run's evaluation episodes and seed, eta = 0.5 m, its
environment keys, the engine of its own evaluations) into RUN/final/eval.json, then writes
SWEEP/final/, a sweep's tables of their own for ``highway-crosswalk report`` and
:mod:`~highway_crosswalk.experiments.merging`: results.csv and summary.csv of the final
policies (the runs' options with select final) and sweep.json (those runs, the command
that made it). A run whose RUN/final/eval.json exists is not evaluated again, so a second call
resumes the first.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from highway_crosswalk.common.checks import check_positive_int
from highway_crosswalk.common.files import package_versions, read_json, write_json
from highway_crosswalk.common.rundir import RunDir
from highway_crosswalk.envs.settings import get_setting
from highway_crosswalk.experiments.backends import on_pool
from highway_crosswalk.experiments.results import write_tables
from highway_crosswalk.experiments.specs import RunSpec, spec_from_dict
from highway_crosswalk.training.common import final_evaluation
from highway_crosswalk.training.options import OPTIONS

#: The options that choose which model a run keeps, and their values for the final models.
FINAL_SELECTION = {
    "select": "final",
    "validate_every": OPTIONS["validate_every"].default,
    "validation_episodes": OPTIONS["validation_episodes"].default,
}
#: The command recorded in SWEEP/final/sweep.json, for the sweep's folder name.
COMMAND = "highway-crosswalk final-policies --sweep {name}"


def final_spec(entry: Mapping[str, Any]) -> RunSpec:
    """The run of a sweep.json or result.json entry (of any layout, :func:`~highway_crosswalk.
    experiments.specs.spec_from_dict`) as the same run with ``select="final"``: the options of
    model selection at :data:`FINAL_SELECTION`, the others the run's own."""
    return replace(spec_from_dict(entry), **FINAL_SELECTION)


def final_entry(entry: Mapping[str, Any]) -> dict[str, Any]:
    """A run's sweep.json or result.json entry for its final policies: :func:`final_spec`'s
    options (and ``train_options``, those that differ from the defaults), the run id of the
    run whose RUN/final/ holds them."""
    spec = final_spec(entry)
    return {
        **entry,
        **spec.to_dict(),
        "run_id": entry["run_id"],
        "train_options": spec.train_options,
    }


def evaluate_final(run_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """RUN/final/eval.json, made where it is missing; returns it."""
    rundir = RunDir(run_dir)
    path = rundir.path / "final" / "eval.json"
    if path.is_file():
        return json.loads(path.read_text(encoding="utf-8"))
    config = json.loads(rundir.config_path.read_text(encoding="utf-8"))
    setting = get_setting(config["setting"])
    models = {agent: rundir.final_model_path(agent) for agent in setting.learners}
    evaluation = final_evaluation(
        setting,
        float(config["ped_noise"]),
        float(config["av_noise"]),
        int(config["seed"]),
        models,
        int(config["eval_episodes"]),
        False,
        config.get("env_options") or {},
        # the engine of the run's own evaluations, so that its final and kept models compare
        config.get("eval_engine", "reference"),
    )
    write_json(path, evaluation)
    return evaluation


def _selecting_runs(sweep: Path) -> tuple[dict[str, Any], list[tuple[dict, dict]]]:
    """The sweep's sweep.json and its finished runs of setting 1 or 2 with their result.json.

    :raises ValueError: for a folder without a sweep, a finished run without RUN/final/, or no
        finished run of setting 1 or 2.
    """
    recorded = read_json(sweep / "sweep.json")
    if not isinstance(recorded, dict) or "runs" not in recorded:
        raise ValueError(f"{str(sweep)!r} holds no sweep (no sweep.json with its runs)")
    selecting = []
    for run in recorded["runs"]:
        if run["setting"] == "X":  # no learner, no final policy
            continue
        rundir = RunDir(sweep / "runs" / run["run_id"])
        result = rundir.read_result()
        if result is None or result.get("status") != "ok":
            continue
        if not (rundir.path / "final").is_dir():
            raise ValueError(
                f"run {run['run_id']} has no RUN/final/: it was trained with --select final, "
                "so its own results are those of its final policies"
            )
        selecting.append((run, result))
    if not selecting:
        raise ValueError(f"{str(sweep)!r} has no finished run of setting 1 or 2")
    return recorded, selecting


def evaluate_final_policies(
    sweep: str | os.PathLike[str], workers: int = 2, progress: bool = True
) -> Path:
    """Evaluate the final policies of the sweep ``sweep`` and write SWEEP/final/; returns it.

    :param sweep: a sweep directory whose runs selected a model (they keep RUN/final/).
    :param workers: evaluations side by side, each in a process of its own.
    :param progress: show a progress bar over the runs.
    :raises ValueError: for a folder without a sweep, a finished run that kept no final models
        of its own (trained with ``select="final"``), or no finished run of setting 1 or 2.
    """
    workers = check_positive_int("workers", workers)
    sweep = Path(sweep)
    recorded, selecting = _selecting_runs(sweep)
    folders = [str(sweep / "runs" / run["run_id"]) for run, _ in selecting]
    evaluations: dict[int, dict[str, Any]] = {}
    with tqdm(total=len(folders), desc="final policies", disable=not progress) as bar:

        def ended(index: int, evaluation: Any, error: BaseException | None) -> None:
            if error is not None and not isinstance(error, KeyboardInterrupt):
                raise error
            if error is None:
                evaluations[index] = evaluation
                bar.update()

        # the evaluations already written stay, so that the same call resumes
        if on_pool([(evaluate_final, (folder,)) for folder in folders], workers, ended):
            raise KeyboardInterrupt
    records = [
        {**final_entry(result), "metrics": evaluations[index]}
        for index, (_, result) in enumerate(selecting)
    ]
    out = sweep / "final"
    out.mkdir(exist_ok=True)
    write_tables(out, records)
    name = sweep.resolve().name
    write_json(
        out / "sweep.json",
        {
            "runs": [final_entry(run) for run, _ in selecting],
            "versions": package_versions(),
            "final_policies_of": name,
            "command": COMMAND.format(name=name),
            "training_wall_seconds": recorded.get("training_wall_seconds", 0.0),
            "training_intervals": recorded.get("training_intervals", []),
        },
    )
    return out


def describe(out: str | os.PathLike[str]) -> str:
    """One line on the final policies' tables in ``out``."""
    recorded = json.loads((Path(out) / "sweep.json").read_text(encoding="utf-8"))
    return f"{Path(out) / 'results.csv'}: the final policies of {len(recorded['runs'])} runs"
