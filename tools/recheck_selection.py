"""Validate a ``validated-average`` sweep's candidates again, on more episodes, changing nothing.

    python tools/recheck_selection.py --sweep DIR --validation-episodes 5000 --out FILE.csv \
        [--engine reference|vector]

A run trained with ``select="validated-average"`` kept one of its candidates (the weight
average, each averaged model 'ep6000', ..., 'final') after validating each on
``validation_episodes`` episodes (500 by default). This asks whether that choice is limited by
so few episodes: it validates every candidate of every finished run again, on the run's own
validation episodes (disjoint from its final evaluation's; on the run's own evaluation engine,
the default, its first N are those the run used), and applies the same rule
(:func:`highway_crosswalk.training.common.validated_choice`) at the new size. The run
directories are only read. FILE.csv: a row per run and candidate (its collision rate, timeout
rate and AV time to goal), with the run's recorded choice (``kept``) and the choice at the
new size (``chosen``).
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from highway_crosswalk.agents import load_agent
from highway_crosswalk.common.rundir import RunDir
from highway_crosswalk.envs.settings import get_setting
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


def recheck_run(rundir: RunDir, episodes: int, engine: str | None) -> list[dict[str, Any]]:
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
            engine or config.get("eval_engine", "reference"),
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


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sweep", type=Path, required=True, help="a sweep directory")
    parser.add_argument(
        "--validation-episodes", type=int, required=True, help="validation episodes per candidate"
    )
    parser.add_argument("--out", type=Path, required=True, help="the CSV file to write")
    parser.add_argument(
        "--engine",
        choices=("reference", "vector"),
        default=None,
        help="evaluate's engine (default: each run's own, its config.json's eval_engine; "
        "the engines differ only in the random numbers)",
    )
    args = parser.parse_args()
    if args.validation_episodes < 1:
        parser.error(f"--validation-episodes must be at least 1, got {args.validation_episodes}")
    run_root = args.sweep / "runs"
    runs = (
        []
        if not run_root.is_dir()
        else sorted(path for path in run_root.iterdir() if RunDir(path).selection_path.is_file())
    )
    if not runs:
        parser.error(f"{args.sweep}/runs holds no run with a selection.json")
    rows: list[dict[str, Any]] = []
    for path in tqdm(runs, desc="runs", unit="run"):
        rows += recheck_run(RunDir(path), args.validation_episodes, args.engine)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with open(args.out, "w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    changed = sorted(
        {(r["run_id"], r["kept"], r["chosen"]) for r in rows if r["kept"] != r["chosen"]}
    )
    print(f"{args.out}: {len(runs)} runs; {len(changed)} would choose differently")
    for run_id, kept, chosen in changed:
        print(f"  {run_id}: {kept} -> {chosen}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
