"""Apply ``select="validated-average"`` afterwards to a sweep trained with ``--select average``.

    python research/validated_average.py --sweep DIR [--validation-episodes 500]

For each finished run of DIR/runs (its averaged models in RUN/average/ and RUN/final/), this
does what the trainers do at the end of a ``validated-average`` run
(:func:`highway_crosswalk.training.common.keep_validated_average`): it validates the average
and each averaged model on the run's validation episodes, keeps the chosen one as the run's
model and writes RUN/selection.json; where that is not the average, it evaluates the new
model as the trainers would (10,000 episodes, eta = 0.5 m, the run's evaluation seed) and
rewrites RUN/eval.json. It then writes DIR/validated_results.csv: results.csv with those
runs' metrics replaced and a ``validated_choice`` column. A run with a selection.json is
skipped, so the command resumes.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

from tqdm.auto import tqdm

from highway_crosswalk.common.rundir import RunDir
from highway_crosswalk.envs.settings import get_setting
from highway_crosswalk.training.common import (
    DEFAULT_VALIDATION_EPISODES,
    final_evaluation,
    keep_validated_average,
)

#: results.csv columns taken from a re-evaluation.
METRICS = ("collision_rate", "timeout_rate", "av_duration_mean", "ped_duration_mean",
           "av_arrival_rate", "ped_arrival_rate", "collisions")  # fmt: skip


def validate_run(rundir: RunDir, validation_episodes: int) -> dict:
    """The run's selection.json, made where it is missing (re-evaluating a switched run)."""
    if rundir.selection_path.is_file():
        return json.loads(rundir.selection_path.read_text(encoding="utf-8"))
    config = json.loads(rundir.config_path.read_text(encoding="utf-8"))
    setting = get_setting(config["setting"])
    ped, av, seed = float(config["ped_noise"]), float(config["av_noise"]), int(config["seed"])
    env_options = config.get("env_options") or {}
    record = keep_validated_average(
        rundir, setting, ped, av, seed, int(config["episodes"]), validation_episodes, env_options
    )
    if record["chosen"] != "average":
        models = {a: rundir.model_path(a) for a in setting.learners}
        evaluation = final_evaluation(
            setting, ped, av, seed, models, int(config["eval_episodes"]), False, env_options
        )
        rundir.write_eval(evaluation)
    return record


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sweep", type=Path, required=True, help="a sweep directory")
    parser.add_argument("--validation-episodes", type=int, default=DEFAULT_VALIDATION_EPISODES)
    args = parser.parse_args()
    with open(args.sweep / "results.csv", newline="", encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    out = []
    for row in tqdm(rows, desc="runs", unit="run"):
        rundir = RunDir(args.sweep / "runs" / row["run_id"])
        if row["status"] != "ok" or not (rundir.path / "average").is_dir():
            out.append({**row, "validated_choice": ""})
            continue
        record = validate_run(rundir, args.validation_episodes)
        if record["chosen"] != "average":
            evaluation = json.loads((rundir.path / "eval.json").read_text(encoding="utf-8"))
            row = {**row, **{k: evaluation[k] for k in METRICS if k in evaluation}}
        out.append({**row, "validated_choice": record["chosen"]})
    with open(args.sweep / "validated_results.csv", "w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(out[0]))
        writer.writeheader()
        writer.writerows(out)
    switched = [(r["run_id"], r["validated_choice"]) for r in out
                if r["validated_choice"] not in ("", "average")]  # fmt: skip
    print(f"{args.sweep / 'validated_results.csv'}: {len(switched)} of {len(out)} runs switched")
    for run_id, chosen in switched:
        print(f"  {run_id}: {chosen}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
