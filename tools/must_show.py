"""Check a sweep's results against the agents issue's per-run bounds (10,000 evaluation
episodes, eta = 0.5 m), and print a Markdown table: each bound, what the runs give, met or not.

    python tools/must_show.py --results results/setting-1/results.csv \\
        [--results results/setting-2/results.csv] [--setting-x results/setting-x/results.csv]

The bounds (issue 17, "Must show"):
- setting 1: at alpha_ped <= 0.1 every seed collides in <= 0.05 % of the episodes; the median
  collision rate is <= 0.05 % at 0.3 and <= 0.15 % at 0.5; every run times out in <= 0.5 %;
  the median AV time to goal at alpha_ped 0 is <= 4.8 s;
- setting 2: at alpha_ped <= 0.1 every seed <= 0.05 % collisions; the median collision rate
  <= 0.15 % at every level; the median timeout rate <= 1 %, every run <= 5 %;
- at alpha_ped 0.5 the median collision rate of settings 1 and 2 is below setting X's.

With ``--table LABEL=RESULTS.csv`` (repeatable) it prints instead a row per noise level and
source, in the columns of docs/agents.md's grid tables (median and worst collision rate, runs
within 0.05 %, median and worst timeout rate, runs within the setting's per-run timeout bound,
median AV / pedestrian time to goal), the values within a bound of the issue in bold:

    python tools/must_show.py --setting 2 \\
        --table "paper's defaults, final policies=results/setting-2-fleet/results.csv" \\
        --table "floor, validated-average=results/setting-2/results.csv"
"""

from __future__ import annotations

import argparse
import csv
import statistics
from collections.abc import Callable, Sequence
from pathlib import Path

from highway_crosswalk.cli.common import seeds as seeds_type

Row = dict[str, str]

#: The issue's bounds, as rates. Every run at alpha_ped <= 0.1 (both settings) collides in at most:
PER_RUN_COLLISIONS = 0.0005
#: Each setting's per-run timeout bound.
RUN_TIMEOUT_BOUND = {"1": 0.005, "2": 0.05}
#: The median timeout bound, per setting (setting 1 has none).
MEDIAN_TIMEOUTS = {"2": 0.01}
#: The median collision bound: setting 1 at some levels, setting 2 at every level.
MEDIAN_COLLISIONS_SETTING_1 = {0.3: 0.0005, 0.5: 0.0015}
MEDIAN_COLLISIONS_SETTING_2 = 0.0015


def _rows(paths: Sequence[Path]) -> list[Row]:
    rows: list[Row] = []
    for path in paths:
        with path.open(newline="", encoding="utf-8") as handle:
            rows += [row for row in csv.DictReader(handle) if row["status"] == "ok"]
    return rows


def _of(rows: list[Row], setting: str, noise: Callable[[float], bool]) -> list[Row]:
    return [r for r in rows if r["setting"] == setting and r["status"] == "ok"
            and noise(float(r["ped_noise"]))]  # fmt: skip


def _pct(value: float) -> str:
    return f"{100 * value:.3f} %"


def checks(rows: list[Row]) -> list[tuple[str, str, bool]]:
    """(bound, what the runs give, met) for each bound whose runs are in ``rows``."""
    out: list[tuple[str, str, bool]] = []

    def every(setting: str, noise, key: str, limit: float, words: str) -> None:
        runs = _of(rows, setting, noise)
        if runs:
            worst = max(runs, key=lambda r: float(r[key]))
            value = float(worst[key])
            given = f"worst {_pct(value)} (α_ped {worst['ped_noise']}, seed {worst['seed']}; "
            given += f"{sum(float(r[key]) <= limit for r in runs)} of {len(runs)} runs within)"
            out.append((f"setting {setting}: {words}", given, value <= limit))

    def median(setting: str, level: float, key: str, limit: float, words: str) -> None:
        runs = _of(rows, setting, lambda a, level=level: abs(a - level) < 1e-9)
        if runs:
            value = statistics.median(float(r[key]) for r in runs)
            shown = f"{value:.3f} s" if key == "av_duration_mean" else _pct(value)
            out.append(
                (f"setting {setting}: {words}", f"{shown} ({len(runs)} runs)", value <= limit)
            )

    def words(rate: float) -> str:
        return f"{100 * rate:g} %"

    low_noise = f"every run at α_ped ≤ 0.1 collides ≤ {words(PER_RUN_COLLISIONS)}"
    every("1", lambda a: a <= 0.1 + 1e-9, "collision_rate", PER_RUN_COLLISIONS, low_noise)
    for level, limit in MEDIAN_COLLISIONS_SETTING_1.items():
        median("1", level, "collision_rate", limit,
               f"median collisions at α_ped {level:g} ≤ {words(limit)}")  # fmt: skip
    limit = RUN_TIMEOUT_BOUND["1"]
    every("1", lambda a: True, "timeout_rate", limit, f"every run times out ≤ {words(limit)}")
    median("1", 0.0, "av_duration_mean", 4.8, "median AV time to goal at α_ped 0 ≤ 4.8 s")
    every("2", lambda a: a <= 0.1 + 1e-9, "collision_rate", PER_RUN_COLLISIONS, low_noise)
    levels = sorted({float(r["ped_noise"]) for r in _of(rows, "2", lambda a: True)})
    for level in levels:
        limit = MEDIAN_COLLISIONS_SETTING_2
        median("2", level, "collision_rate", limit,
               f"median collisions at α_ped {level:g} ≤ {words(limit)}")  # fmt: skip
        limit = MEDIAN_TIMEOUTS["2"]
        median("2", level, "timeout_rate", limit,
               f"median timeouts at α_ped {level:g} ≤ {words(limit)}")  # fmt: skip
    limit = RUN_TIMEOUT_BOUND["2"]
    every("2", lambda a: True, "timeout_rate", limit, f"every run times out ≤ {words(limit)}")
    x = _of(rows, "X", lambda a: abs(a - 0.5) < 1e-9)
    for setting in ("1", "2"):
        runs = _of(rows, setting, lambda a: abs(a - 0.5) < 1e-9)
        if runs and x:
            ours = statistics.median(float(r["collision_rate"]) for r in runs)
            theirs = statistics.median(float(r["collision_rate"]) for r in x)
            out.append((
                f"setting {setting}: median collisions at α_ped 0.5 below setting X's",
                f"{_pct(ours)} against {_pct(theirs)}",
                ours < theirs,
            ))  # fmt: skip
    return out


def _median_collision_bound(setting: str, level: float) -> float | None:
    """The issue's bound on the median collision rate at ``level``, None where it sets none."""
    if setting == "2":
        return MEDIAN_COLLISIONS_SETTING_2
    return MEDIAN_COLLISIONS_SETTING_1.get(round(level, 6))


def _shown(value: float, digits: int, bound: float | None) -> str:
    text = f"{100 * value:.{digits}f} %"
    return f"**{text}**" if bound is not None and value <= bound + 1e-12 else text


def level_table(sources: Sequence[tuple[str, list[Row]]], setting: str) -> list[str]:
    """Markdown rows, a row per noise level and source (in the order given) of ``setting``,
    for the levels that every source has; bold where a bound of the issue holds."""
    by_source = [(label, _of(rows, setting, lambda a: True)) for label, rows in sources]
    levels = sorted(set.intersection(*({float(r["ped_noise"]) for r in runs}
                                       for _, runs in by_source)))  # fmt: skip
    if not levels:
        raise SystemExit(f"No noise level of setting {setting} is in every --table source.")
    run_timeouts = RUN_TIMEOUT_BOUND[setting]
    median_timeouts = MEDIAN_TIMEOUTS.get(setting)
    lines = [
        "| α_ped | median collisions | worst collisions | runs ≤ 0.05 % collisions | median "
        f"timeouts | worst timeouts | runs ≤ {100 * run_timeouts:g} % timeouts | median AV / "
        "pedestrian time to goal [s] |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for level in levels:
        for label, runs in by_source:
            at = [r for r in runs if abs(float(r["ped_noise"]) - level) < 1e-9]
            collisions = [float(r["collision_rate"]) for r in at]
            timeouts = [float(r["timeout_rate"]) for r in at]
            per_run_collisions = PER_RUN_COLLISIONS if level <= 0.1 + 1e-9 else None
            cells = [
                f"{level:g}: {label}",
                _shown(statistics.median(collisions), 3, _median_collision_bound(setting, level)),
                _shown(max(collisions), 2, per_run_collisions),
                f"{sum(c <= PER_RUN_COLLISIONS + 1e-12 for c in collisions)} of {len(at)}",
                _shown(statistics.median(timeouts), 2, median_timeouts),
                _shown(max(timeouts), 2, run_timeouts),
                f"{sum(t <= run_timeouts + 1e-12 for t in timeouts)} of {len(at)}",
                f"{statistics.median(float(r['av_duration_mean']) for r in at):.2f} / "
                f"{statistics.median(float(r['ped_duration_mean']) for r in at):.2f}",
            ]
            lines.append("| " + " | ".join(cells) + " |")
    return lines


def _source(text: str) -> tuple[str, list[Row]]:
    label, sep, path = text.rpartition("=")
    if not sep or not label:
        raise argparse.ArgumentTypeError(f"--table takes LABEL=RESULTS.csv; got {text!r}.")
    return label, _rows([Path(path)])


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--results", type=Path, action="append", default=[],
                        help="a sweep's results.csv (repeatable)")  # fmt: skip
    parser.add_argument("--setting-x", type=Path, default=None,
                        help="setting X results.csv (for α_ped 0.5)")  # fmt: skip
    parser.add_argument("--table", type=_source, action="append", default=[],
                        metavar="LABEL=RESULTS.csv",
                        help="print the grid table's rows of this source (repeatable)")  # fmt: skip
    parser.add_argument("--setting", choices=sorted(RUN_TIMEOUT_BOUND), default="2",
                        help="the setting of --table's rows (default: 2)")  # fmt: skip
    parser.add_argument("--seeds", type=seeds_type, default=None,
                        help="--table: only these seeds, N (0..N-1) or A-B as sweep "
                        "takes them (default: every seed)")  # fmt: skip
    args = parser.parse_args()
    if args.table:
        sources = args.table
        if args.seeds is not None:
            kept = {
                str(s) for s in (range(args.seeds) if isinstance(args.seeds, int) else args.seeds)
            }
            sources = [(label, [r for r in rows if r["seed"] in kept]) for label, rows in sources]
        print("\n".join(level_table(sources, args.setting)))
        return
    if not args.results:
        parser.error("give --results (the bounds) or --table (the grid table's rows)")
    rows = _rows([*args.results, *([args.setting_x] if args.setting_x else [])])
    print("| bound | our runs | met |")
    print("| --- | --- | --- |")
    for bound, given, met in checks(rows):
        print(f"| {bound} | {given} | {'yes' if met else 'no'} |")


if __name__ == "__main__":
    main()
