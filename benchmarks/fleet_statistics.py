"""Do two training variants learn alike? Setting 1, alpha_ped 0.0 and 0.3, seeds against seeds.

Trains (or, where a sweep directory already holds them, reads) the same runs in two arms that
differ in one option: ``--compare precision`` (default: fleets in fp32 against fleets in bf16:
does bf16 learn as well?) or ``env-engine`` (the reference env engine against the vector one),
by default 4 seeds x 3,000 episodes each, every run evaluated on 10,000 episodes with eta =
0.5 m. Then, per alpha_ped and metric (collision rate, time-out rate, mean AV and pedestrian
durations), it compares the two sets of seeds: each arm's seed range [min, max] and median,
and whether each arm's median lies inside the other's seed range ("within each other's seed
spread"). Float rounding that differs between the arms sends a run of the same seed down
another path, so the comparison is statistical.

(The comparison of the fleet with the hand-driven SB3 loop it replaced, made with this script's
former ``trainer`` arm, is recorded in results/fleet-vs-sb3/; that loop now lives in
tests/reference_loop.py, which the fleet is tested against step for step.)

Usage::

    .venv/bin/python benchmarks/fleet_statistics.py --out sweeps/bf16-stats [--seeds 4]
        [--episodes 3000] [--eval-episodes 10000] [--workers 2]
        [--compare precision|env-engine] [--eval-engine reference|vector]

The runs go to OUT/<arm> for each arm (two ordinary sweep directories: ``plot``, ``report``
and ``analyse`` read them); the comparison is printed, written to OUT/comparison.json, and its
last line is that JSON object.
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path
from typing import Any

from highway_crosswalk.experiments.results import METRICS
from highway_crosswalk.experiments.specs import make_specs
from highway_crosswalk.experiments.sweep import run_sweep

#: The two arms of each comparison: name -> the options that differ.
ARMS: dict[str, dict[str, dict[str, Any]]] = {
    "precision": {"fp32": {}, "bf16": {"precision": "bf16"}},
    "env-engine": {"reference": {}, "vector": {"env_engine": "vector"}},
}


def compare(
    records: dict[str, list[dict[str, Any]]],
    ped_noises: list[float],
    arms: tuple[str, str] = ("fp32", "bf16"),
) -> list[dict[str, Any]]:
    """One row per (alpha_ped, metric): each arm's seed values, median and range, and whether
    each median lies in the other arm's range (``<a>_median_in_<b>_range``)."""
    first, second = arms
    rows = []
    for noise in ped_noises:
        for metric in METRICS:
            row: dict[str, Any] = {"ped_noise": noise, "metric": metric}
            for name in arms:
                values = [
                    r["metrics"][metric]
                    for r in records[name]
                    if r["status"] == "ok"
                    and r["ped_noise"] == noise
                    and r["metrics"].get(metric) is not None
                ]
                row[name] = {
                    "values": values,
                    "median": statistics.median(values) if values else None,
                    "min": min(values, default=None),
                    "max": max(values, default=None),
                }
            a, b = row[first], row[second]
            if a["values"] and b["values"]:
                row[f"{first}_median_in_{second}_range"] = b["min"] <= a["median"] <= b["max"]
                row[f"{second}_median_in_{first}_range"] = a["min"] <= b["median"] <= a["max"]
            rows.append(row)
    return rows


def main() -> None:
    """Run (or read) both sweeps, print the comparison and, last, one JSON line."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, help="parent directory of the two sweeps")
    parser.add_argument(
        "--ped-noise",
        type=float,
        nargs="+",
        default=[0.0, 0.3],
        help="alpha_ped levels (default 0 0.3)",
    )
    parser.add_argument("--seeds", type=int, default=4, help="seeds 0 .. SEEDS-1 (default 4)")
    parser.add_argument(
        "--episodes", type=int, default=3000, help="training episodes (default 3000)"
    )
    parser.add_argument(
        "--eval-episodes", type=int, default=10_000, help="evaluation episodes (default 10000)"
    )
    parser.add_argument(
        "--workers", type=int, default=None, help="sweep workers (default: the cores)"
    )
    parser.add_argument(
        "--compare",
        choices=sorted(ARMS),
        default="precision",
        help="the two arms (default precision)",
    )
    parser.add_argument(
        "--eval-engine",
        choices=("reference", "vector"),
        default="reference",
        help="the runs' evaluation engine (default reference)",
    )
    args = parser.parse_args()
    out = Path(args.out)
    arms = ARMS[args.compare]
    names = tuple(arms)
    assert len(names) == 2
    records = {}
    for name, options in arms.items():
        specs = make_specs(
            ["1"],
            args.ped_noise,
            args.seeds,
            {
                "episodes": args.episodes,
                "eval_episodes": args.eval_episodes,
                "eval_engine": args.eval_engine,
                **options,
            },
        )
        outcome = run_sweep(specs, out / name, workers=args.workers)
        if outcome.failed:
            raise SystemExit(f"{name} runs failed: {outcome.failed} (see their run.log)")
        records[name] = outcome.records
    rows = compare(records, args.ped_noise, (names[0], names[1]))
    print(
        f"setting 1, {args.seeds} seeds x {args.episodes} episodes, "
        f"{args.eval_episodes} evaluation episodes each"
    )
    print(
        f"{'alpha_ped':>9} {'metric':<18} "
        f"{names[0] + ' median [min, max]':<30} {names[1] + ' median [min, max]':<30} within"
    )
    within_keys = (
        f"{names[0]}_median_in_{names[1]}_range",
        f"{names[1]}_median_in_{names[0]}_range",
    )
    for row in rows:
        cells = []
        for name in names:
            s = row[name]
            cells.append(
                f"{s['median']:.4g} [{s['min']:.4g}, {s['max']:.4g}]" if s["values"] else "-"
            )
        within = row.get(within_keys[0]) and row.get(within_keys[1])
        print(
            f"{row['ped_noise']:>9} {row['metric']:<18} "
            f"{cells[0]:<30} {cells[1]:<30} {'yes' if within else 'no'}"
        )
    summary = {
        "compare": args.compare,
        "arms": list(names),
        "seeds": args.seeds,
        "episodes": args.episodes,
        "eval_episodes": args.eval_episodes,
        "all_within": all(
            r.get(within_keys[0]) and r.get(within_keys[1]) for r in rows if within_keys[0] in r
        ),
        "rows": rows,
    }
    (out / "comparison.json").write_text(json.dumps(summary, indent=2), encoding="utf-8")
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
