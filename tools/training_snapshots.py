"""Train runs as one fleet and keep each learner's model every few hundred episodes, then
evaluate every snapshot: when in training does a run learn, and does a good policy degrade?

    python tools/training_snapshots.py train --out DIR --run 1:0.1:7 --run 2:0.4:6 [--every 500]
    python tools/training_snapshots.py evaluate --out DIR [--episodes 1000]

``--run SETTING:ALPHA_PED:SEED`` (repeatable). ``train`` writes the usual run directory per run
(DIR/<setting>_<alpha>_<seed>/: config.json, logs, final models, eval.json) plus
``snapshots/ep<N>_<agent>.zip``. ``evaluate`` writes DIR/snapshots.csv: one row per run and
snapshot with the evaluation's collision, timeout and arrival rates (eta = 0.5 m, fresh
episodes from the run's evaluation seed).
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

from highway_crosswalk.evaluation.evaluator import evaluate
from highway_crosswalk.training.fleet import FleetRun, train_fleet

COLUMNS = (
    "run",
    "setting",
    "ped_noise",
    "seed",
    "episode",
    "collision_rate",
    "timeout_rate",
    "av_arrival_rate",
    "ped_arrival_rate",
    "av_duration_mean",
    "ped_duration_mean",
)


def _parse_run(text: str) -> tuple[str, float, int]:
    try:
        setting, noise, seed = text.split(":")
        return setting.upper(), float(noise), int(seed)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected SETTING:ALPHA_PED:SEED, got {text!r}") from None


def train(out: Path, runs: list[tuple[str, float, int]], episodes: int, every: int) -> None:
    fleet = [
        FleetRun(s, noise, seed=seed, out=out / f"{s}_{noise:g}_{seed}") for s, noise, seed in runs
    ]
    train_fleet(fleet, episodes=episodes, eval_episodes=1000, snapshot_every=every)


def evaluate_snapshots(out: Path, episodes: int) -> None:
    rows = []
    for config_path in sorted(out.glob("*/config.json")):
        run_dir = config_path.parent
        config = json.loads(config_path.read_text(encoding="utf-8"))
        points = sorted(
            {int(p.name[2:].split("_")[0]) for p in (run_dir / "snapshots").glob("ep*_av.zip")}
        )
        for episode in points:
            ped_model = run_dir / "snapshots" / f"ep{episode}_pedestrian.zip"
            result = evaluate(
                config["setting"],
                ped_noise=config["ped_noise"],
                av_noise=config["av_noise"],
                episodes=episodes,
                seed=config["seeds"]["evaluation"],
                av_model=str(run_dir / "snapshots" / f"ep{episode}_av.zip"),
                ped_model=str(ped_model) if ped_model.is_file() else None,
                progress=False,
            )
            data = result.to_dict()
            rows.append(
                {
                    "run": run_dir.name,
                    "setting": config["setting"],
                    "ped_noise": config["ped_noise"],
                    "seed": config["seed"],
                    "episode": episode,
                    **{key: data[key] for key in COLUMNS[5:]},
                }
            )
            print(
                run_dir.name,
                episode,
                f"collisions {100 * data['collision_rate']:.2f} %",
                f"timeouts {100 * data['timeout_rate']:.2f} %",
                flush=True,
            )
    with (out / "snapshots.csv").open("w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=COLUMNS)
        writer.writeheader()
        writer.writerows(rows)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = parser.add_subparsers(dest="command", required=True)
    t = sub.add_parser("train")
    t.add_argument("--out", type=Path, required=True)
    t.add_argument("--run", type=_parse_run, action="append", required=True, dest="runs")
    t.add_argument("--episodes", type=int, default=8000)
    t.add_argument("--every", type=int, default=500)
    e = sub.add_parser("evaluate")
    e.add_argument("--out", type=Path, required=True)
    e.add_argument("--episodes", type=int, default=1000)
    args = parser.parse_args()
    if args.command == "train":
        train(args.out, args.runs, args.episodes, args.every)
    else:
        evaluate_snapshots(args.out, args.episodes)


if __name__ == "__main__":
    main()
