"""Evaluate the final policies of a sweep whose runs kept another model (``--select best``,
``average`` or ``validated-average``), as the paper evaluates its final ones.

    python tools/final_policies.py --sweep DIR [--workers 2]

A run that selects keeps its final models in RUN/final/ (the models after its last training
episode), and the selection does not change the training: they are the models that the same
run with ``--select final`` ends with (``tests/test_final_policies.py``:
``test_the_final_policies_of_a_selecting_sweep_are_those_of_select_final``). This evaluates them
as the trainers evaluate a run's model (10,000 episodes by default, eta = 0.5 m, the run's
evaluation seed, its environment keys without the training-only ones, the engine of its own
evaluations) into
RUN/final/eval.json, then writes DIR/final/, a sweep directory of its own for
``must_show.py`` and ``highway-crosswalk report``: results.csv and summary.csv of the final
policies (the runs' options without the selection), and sweep.json (the runs so named, and
the command that made it). A run whose RUN/final/eval.json exists is not evaluated again, so
the command resumes.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from highway_crosswalk.common.files import package_versions, read_json, write_json
from highway_crosswalk.common.rundir import RunDir
from highway_crosswalk.envs.settings import get_setting
from highway_crosswalk.experiments.results import write_tables
from highway_crosswalk.training.common import final_evaluation

#: Train options that only choose which model a run keeps; the final policies have none.
SELECTION_KEYS = ("select", "validate_every", "validation_episodes")


def final_options(options: Mapping[str, Any] | Sequence[Sequence[Any]]) -> list[list[Any]]:
    """A run's train options (a mapping, or (key, value) pairs as in sweep.json) without
    those of model selection, as sweep.json's pairs."""
    pairs = options.items() if isinstance(options, Mapping) else options
    return [[key, value] for key, value in pairs if key not in SELECTION_KEYS]


def evaluate_final(run_dir: str) -> dict[str, Any]:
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
        # the engine the run's own evaluations used, so that its final and kept models compare
        config.get("eval_engine", "reference"),
    )
    write_json(path, evaluation)
    return evaluation


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sweep", type=Path, required=True, help="a sweep directory")
    parser.add_argument("--workers", type=int, default=2, help="evaluations side by side")
    args = parser.parse_args()
    recorded = read_json(args.sweep / "sweep.json")
    if not isinstance(recorded, dict) or "runs" not in recorded:
        parser.error(f"{str(args.sweep)!r} holds no sweep (no sweep.json)")
    runs = [r for r in recorded["runs"] if r["setting"] != "X"]
    selecting, records = [], {}
    for run in runs:
        result = RunDir(args.sweep / "runs" / run["run_id"]).read_result()
        if result is None or result.get("status") != "ok":
            continue
        if not (args.sweep / "runs" / run["run_id"] / "final").is_dir():
            parser.error(f"{run['run_id']} kept its final models as the run's (no RUN/final/)")
        selecting.append((run, result))
    if not selecting:
        parser.error(f"{str(args.sweep)!r} has no finished run of setting 1 or 2")
    folders = [str(args.sweep / "runs" / run["run_id"]) for run, _ in selecting]
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        evaluations = list(
            tqdm(pool.map(evaluate_final, folders), total=len(folders), desc="final policies")
        )
    for (run, result), evaluation in zip(selecting, evaluations, strict=True):
        records[run["run_id"]] = {
            **result,
            "train_options": final_options(result.get("train_options") or []),
            "metrics": evaluation,
        }
    out = args.sweep / "final"
    out.mkdir(exist_ok=True)
    write_tables(out, records.values())
    command = f"python tools/final_policies.py --sweep {args.sweep.name}"
    write_json(
        out / "sweep.json",
        {
            "runs": [
                {**run, "train_options": final_options(run["train_options"])}
                for run, _ in selecting
            ],  # fmt: skip
            "versions": package_versions(),
            "final_policies_of": args.sweep.name,
            "command": command,
            "training_wall_seconds": recorded.get("training_wall_seconds", 0.0),
            "training_intervals": recorded.get("training_intervals", []),
        },
    )
    print(f"{out / 'results.csv'}: the final policies of {len(records)} runs")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
