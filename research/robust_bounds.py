"""Check robust AVs against the robustness issue's bounds, from cross-play files.

    python research/robust_bounds.py --seeds results/robust/seeds \
        --baseline results/crossplay --out results/robust/bounds.md

``--seeds`` is a cross-play of the runs to judge, each at its own alpha_ped
(``highway-crosswalk crossplay --avs SWEEP/runs --own-level ...``); ``--baseline`` one that holds
the paper's setting-1 AVs (``setting-1_ped-A``) against ``ttc-3s`` at the same levels (the
scorecard of the shipped AVs). The bounds, per run at its level alpha_ped, against every
pedestrian of the population:

- avoidable collisions <= 0.05 % at alpha_ped <= 0.1, <= 0.15 % above;
- the AV's own timeouts <= 1 %;
- its mean time to goal against ``ttc-3s`` within 10 % of the setting-1 AV's at that level;
- unavoidable collisions against ``ttc-3s`` < 0.01 %.

A run "holds over seeds" when each number is within twice its bound (the time: within 20 %).
Writes a Markdown table (one row per run) and prints it.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from highway_crosswalk.evaluation.crossplay import CrossplayResult, trained_level

TTC = "ttc-3s"


def avoidable_bound(level: float) -> float:
    """The issue's bound on avoidable collisions at ``level`` (a fraction)."""
    return 0.0005 if level <= 0.1 + 1e-9 else 0.0015


def judge(seeds: CrossplayResult, baseline: CrossplayResult) -> list[dict]:
    """One row per AV of ``seeds``: its worst numbers and whether they meet the bounds."""
    rows = []
    for av in seeds.avs:
        cells = [c for c in seeds.cells if c.av == av]
        level = cells[0].ped_noise
        worst = max(cells, key=lambda c: c.avoidable_rate)
        stall = max(cells, key=lambda c: c.av_timeout_rate)
        ttc = seeds.cell(av, TTC, level)
        name = f"setting-1_ped-{level:.1f}"
        reference = baseline.cell(name, TTC, level).av_time_mean
        ratio = ttc.av_time_mean / reference if ttc.av_time_mean and reference else float("nan")
        bound = avoidable_bound(level)
        checks = {
            "avoidable": worst.avoidable_rate / bound,
            "timeouts": stall.av_timeout_rate / 0.01,
            "time": (ratio - 1.0) / 0.10,
            "unavoidable": ttc.unavoidable_rate / 0.0001,
        }
        rows.append(
            {
                "av": av,
                "level": level,
                "worst_avoidable": worst.avoidable_rate,
                "against": worst.pedestrian,
                "worst_timeouts": stall.av_timeout_rate,
                "timeouts_against": stall.pedestrian,
                "time_ratio": ratio,
                "ttc_unavoidable": ttc.unavoidable_rate,
                "meets": all(v <= 1.0 for k, v in checks.items() if k != "unavoidable")
                and checks["unavoidable"] < 1.0,
                "within_2x": all(v <= 2.0 for v in checks.values()),
                "failing": [
                    k for k, v in checks.items() if v > 1.0 or (k == "unavoidable" and v >= 1.0)
                ],
            }
        )
    return rows


def markdown(rows: list[dict]) -> str:
    lines = [
        "| run | α_ped | worst avoidable % (vs) | worst AV timeouts % (vs) "
        "| time vs TTC 3 s / setting-1 AV | unavoidable vs TTC 3 s % | bounds met | within 2x "
        "| over its bound |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        lines.append(
            f"| {r['av']} | {r['level']:g} | {100 * r['worst_avoidable']:.2f} ({r['against']}) "
            f"| {100 * r['worst_timeouts']:.2f} ({r['timeouts_against']}) | {r['time_ratio']:.2f} "
            f"| {100 * r['ttc_unavoidable']:.2f} | {'yes' if r['meets'] else 'no'} "
            f"| {'yes' if r['within_2x'] else 'no'} | {', '.join(r['failing']) or '-'} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", required=True, type=Path, help="cross-play of the runs")
    parser.add_argument(
        "--baseline", required=True, type=Path, help="cross-play with setting-1 AVs"
    )
    parser.add_argument("--out", type=Path, help="write the table here (Markdown)")
    args = parser.parse_args(argv)
    seeds = CrossplayResult.load(args.seeds)
    baseline = CrossplayResult.load(args.baseline)
    missing = [a for a in seeds.avs if trained_level(a) is None]
    if missing:
        parser.error(f"AV names without their level (..._ped-A): {missing}")
    text = markdown(judge(seeds, baseline))
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text, encoding="utf-8")
    sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
