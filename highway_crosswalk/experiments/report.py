"""The reproduction report: docs/reproduction.md written from one or more sweep directories.

``highway-crosswalk report SWEEP [SWEEP ...] --out docs/reproduction.md`` reads each sweep's
sweep.json, results.csv and summary.csv, draws the paper's figures from all of them together
(into a folder beside the report) and writes a Markdown page with exactly what was run (the
command that reruns each sweep, seeds, episodes, wall time, versions) and a table of the numbers.
Nothing in the page is typed by hand.
"""

from __future__ import annotations

import csv
import json
import math
import os
import statistics
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from highway_crosswalk.common.files import write_atomic
from highway_crosswalk.experiments.plotting import (
    caption,
    options_words,
    plot_summary,
    read_summary,
    split_options,
)
from highway_crosswalk.experiments.specs import spec_from_dict

#: The paragraph under the heading: what the page is, and what it is not.
DEFAULT_INTRO = (
    "Our runs of the paper's experiments: settings 1, 2 and X at alpha_AV = 0.05 and the "
    "alpha_ped levels listed, evaluated with the margin eta = 0.5 m, summarised as the median "
    "over seeds with the 10-90 % band, as in the paper. Each section below gives the command "
    "that reruns its sweep; `highway-crosswalk report` then rewrites this page. The paper's own "
    "result figures are not part of the excerpt this project works from, so the page reports our "
    "numbers without a side-by-side comparison."
)


def fleet_wall_seconds(rows: Sequence[Mapping[str, Any]]) -> float:
    """Wall time during which the fleets of ``rows`` (results.csv rows of fleet runs) trained.

    The runs of one fleet share its ``train_seconds``; the fleet trained over
    ``[end - train_seconds, end]``, ``end`` the latest ``trained_until`` of its runs. Fleets
    side by side overlap and fleets of later sweep calls follow: the result is the length of
    the union of the intervals. Rows without ``trained_until`` count as one more fleet call,
    whose fleets ran side by side: their longest ``train_seconds`` is added."""
    ends: dict[float, float] = {}
    for row in rows:
        if row.get("trained_until"):
            seconds = float(row["train_seconds"])
            ends[seconds] = max(ends.get(seconds, -math.inf), float(row["trained_until"]))
    total, reached = 0.0, -math.inf
    for first, last in sorted((end - seconds, end) for seconds, end in ends.items()):
        total += max(0.0, last - max(first, reached))
        reached = max(reached, last)
    undated = [float(r["train_seconds"]) for r in rows if not r.get("trained_until")]
    return total + (max(undated) if undated else 0.0)


#: Hyperparameters whose ``False`` is a ``--no-...`` switch of ``train`` and ``sweep``.
_SWITCHES = ("double_q", "dueling", "combined_replay")


def _option_flags(options: Sequence[Sequence[Any]]) -> list[str]:
    """The ``sweep`` flags that give a run's ``train_options`` ((key, value) pairs)."""
    flags: list[str] = []
    for key, value in options:
        flag = "--" + key.replace("_", "-")
        if key in _SWITCHES:
            flags += [] if value else [f"--no-{key.replace('_', '-')}"]
        elif key == "env_options":
            for name, setting in dict(value).items():
                shown = setting if isinstance(setting, str) else json.dumps(setting)
                flags += ["--env", f"{name}={shown}"]
        elif value is None:
            flags += [flag, "none"]
        elif isinstance(value, (list, tuple)):
            flags += [flag, ",".join(str(v) for v in value)]
        else:
            flags += [flag, f"{value:g}" if isinstance(value, float) else str(value)]
    return flags


#: Scripts that have become commands with the same options: a recorded command that names one
#: is shown with the command's name.
_RENAMED_COMMANDS = {
    "python tools/final_policies.py": "highway-crosswalk final-policies",
    "python tools/merge_sweeps.py": "highway-crosswalk merge-sweeps",
    "python tools/recheck_selection.py": "highway-crosswalk recheck-selection",
}


def shown_command(command: str) -> str:
    """A command recorded in a sweep.json, with the scripts that became commands renamed."""
    for script, name in _RENAMED_COMMANDS.items():
        command = command.replace(script, name)
    return command


def sweep_command(runs: Sequence[dict[str, Any]], out: str) -> str:
    """The ``highway-crosswalk sweep`` command that makes ``runs`` (sweep.json's) into ``out``."""
    settings = list(dict.fromkeys(r["setting"] for r in runs))
    noises = list(dict.fromkeys(r["ped_noise"] for r in runs))
    seeds = sorted({r["seed"] for r in runs})
    parts = [
        "highway-crosswalk sweep",
        "--settings",
        *settings,
        "--ped-noise",
        *(f"{n:g}" for n in noises),
    ]
    contiguous = seeds == list(range(seeds[0], seeds[-1] + 1))
    if seeds[0] == 0 and contiguous:
        parts += ["--seeds", str(len(seeds))]
    elif contiguous:
        parts += ["--seeds", f"{seeds[0]}-{seeds[-1]}"]
    else:
        parts += ["--seeds", str(len(seeds)), f"# seeds {seeds}"]
    trained = sorted({r["episodes"] for r in runs if r["setting"] != "X"})
    if trained:
        parts += ["--episodes", str(trained[0])]
    parts += ["--eval-episodes", str(sorted({r["eval_episodes"] for r in runs})[0])]
    av = sorted({r["av_noise"] for r in runs})
    if av != [0.05]:
        parts += ["--av-noise", f"{av[0]:g}"]
    # the options that differ from the defaults, from either layout of sweep.json's runs
    options = [list(spec_from_dict(r).train_options.items()) for r in runs if r["setting"] != "X"]
    if options:
        parts += _option_flags(options[0])
    parts += ["--out", out]
    if any(o != options[0] for o in options):
        parts.append("# and runs with other options")
    return " ".join(parts)


def _before_and_after(
    rows: Sequence[dict[str, Any]], before: Sequence[str | os.PathLike[str]]
) -> list[str]:
    """The "Before and after" section: each row of ``rows`` (setting, options, alpha_ped)
    beside the median of the ``before`` sweeps at the same setting and noises."""
    earlier: dict[tuple, dict[str, Any]] = {}
    sources = []
    for sweep in before:
        sources.append(f"`{Path(sweep).name}`")
        for row in read_summary(sweep):
            earlier.setdefault((row["setting"], row["av_noise"], row["ped_noise"]), row)

    def median(row: dict[str, Any] | None, metric: str, scale: float) -> str:
        value = float("nan") if row is None else row.get(f"{metric}_median", float("nan"))
        return "n/a" if not math.isfinite(value) else f"{value * scale:.2f}"

    lines = [
        "## Before and after",
        "",
        f"Medians over seeds of the runs above (after) beside those of {', '.join(sources)} "
        "(before), at the same setting, alpha_AV and alpha_ped.",
        "",
        "| setting | options | alpha_ped | collision rate [%] | timeout rate [%] "
        "| AV time to goal [s] |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for row in rows:
        if row["setting"] == "X":
            continue
        old = earlier.get((row["setting"], row["av_noise"], row["ped_noise"]))
        cells = [
            f"{median(old, metric, scale)} → {median(row, metric, scale)}"
            for metric, scale in (
                ("collision_rate", 100),
                ("timeout_rate", 100),
                ("av_duration_mean", 1),
            )
        ]
        lines.append(
            f"| {row['setting']} | {options_words(row.get('options', ''))} "
            f"| {row['ped_noise']:g} | " + " | ".join(cells) + " |"
        )
    return [*lines, ""]


def _with_final_selection(row: dict[str, Any]) -> dict[str, Any]:
    """A summary row of a directory of final policies (its runs' models after their last
    episode, whatever the sweep selected) with ``select=final`` in its options."""
    items = {**split_options(row.get("options", "")), "select": "final"}
    return {**row, "options": " ".join(f"{key}={items[key]}" for key in sorted(items))}


def _percent(row: dict[str, Any], metric: str) -> str:
    # a summary without the arrival rates shows n/a, as for a metric no run measured
    values = [row.get(f"{metric}_{s}", math.nan) for s in ("median", "q10", "q90")]
    if any(v != v for v in values):  # NaN: no run measured it
        return "n/a"
    median, low, high = (100 * v for v in values)
    return f"{median:.2f} [{low:.2f}, {high:.2f}]"


def _seconds(row: dict[str, Any], metric: str) -> str:
    values = [row[f"{metric}_{s}"] for s in ("median", "q10", "q90")]
    if any(v != v for v in values):
        return "n/a"
    return f"{values[0]:.2f} [{values[1]:.2f}, {values[2]:.2f}]"


def _sweep_section(sweep: Path, recorded: Mapping[str, Any]) -> str:
    """The "What was run" section of one sweep directory: its command, runs, time, versions."""
    runs = recorded["runs"]
    with open(sweep / "results.csv", newline="", encoding="utf-8") as file:
        results = list(csv.DictReader(file))
    ok = [r for r in results if r["status"] == "ok"]
    fleet_rows = [
        r
        for r in results
        if r.get("trainer") == "fleet" and r["setting"] != "X" and r.get("train_seconds")
    ]
    # a fleet run's wall time is its recording's or its whole fleet's: the fleets' count
    wall = sum(float(r["wall_time"] or 0) for r in results if r not in fleet_rows)
    if fleet_rows:
        run_time = (
            f"training {fleet_wall_seconds(fleet_rows) / 3600:.2f} h of wall time for the "
            "fleets (side by side or one after another, before their final evaluations)"
        )
        if wall >= 36:
            run_time += f", plus {wall / 3600:.2f} h of the other runs' wall times added up"
    else:
        run_time = (
            f"{wall / 3600:.2f} h, the runs' wall times added up (runs in parallel share the cores)"
        )
    versions = json.loads(ok[0]["versions"]) if ok else {}
    # a directory made from a sweep (its final policies) is named with that sweep's
    derived = recorded.get("final_policies_of") or (
        recorded.get("command") and "parts" not in recorded  # (merged tables: their own name)
    )
    name = f"{sweep.parent.name}/{sweep.name}" if derived else sweep.name
    command = shown_command(recorded.get("command") or sweep_command(runs, sweep.name))
    return (
        f"### `{name}`\n\n"
        # a directory made from a sweep (its final policies, say) names its own command
        f"- command: `{command}`\n"
        f"- runs: {len(results)} ({len(ok)} finished, {len(results) - len(ok)} failed), "
        f"{caption(sweep)}\n"
        f"- run time: {run_time}\n"
        f"- versions: {', '.join(f'{k} {v}' for k, v in versions.items())}\n"
    )


def _numbers_table(rows: Sequence[dict[str, Any]], with_options: bool) -> list[str]:
    """The "Numbers" table: a row per summary row, its options in words where asked."""
    table = [
        "| setting | "
        + ("options | " if with_options else "")
        + "alpha_ped | runs | collision rate [%] | timeout rate [%] "
        "| AV time to goal [s] | pedestrian time to goal [s] "
        "| AV arrived [%] | pedestrian arrived [%] |",
        "| --- | "
        + ("--- | " if with_options else "")
        + "--- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for row in rows:
        shown = f"{options_words(row.get('options', ''))} | " if with_options else ""
        table.append(
            f"| {row['setting']} | {shown}{row['ped_noise']:g} | {int(row['runs'])} | "
            f"{_percent(row, 'collision_rate')} | "
            f"{_percent(row, 'timeout_rate')} | {_seconds(row, 'av_duration_mean')} | "
            f"{_seconds(row, 'ped_duration_mean')} | {_percent(row, 'av_arrival_rate')} | "
            f"{_percent(row, 'ped_arrival_rate')} |"
        )
    return table


def write_report(
    sweeps: Sequence[str | os.PathLike[str]],
    out: str | os.PathLike[str] = "docs/reproduction.md",
    figures: str | os.PathLike[str] | None = None,
    title: str = "Reproduction",
    intro: str = DEFAULT_INTRO,
    note: str = "",
    before: Sequence[str | os.PathLike[str]] = (),
) -> Path:
    """Write the report page ``out`` and its PNG figures.

    :param sweeps: sweep directories; a (setting, alpha_AV, alpha_ped) may appear in one only.
    :param out: the Markdown file to write.
    :param figures: where the figures go (linked relative to ``out``), by default
        ``<out dir>/assets/reproduction``.
    :param title: the page's heading.
    :param intro: a paragraph placed under the heading.
    :param note: a further paragraph after it (e.g. what was left out, and why).
    :param before: earlier sweep directories to compare with (e.g. the grid these replace):
        a "Before and after" table puts each (setting, alpha_ped) of ``sweeps`` beside the
        earlier medians of the same (setting, alpha_AV, alpha_ped).
    """
    out = Path(out)
    figures_dir = Path(figures) if figures is not None else out.parent / "assets" / "reproduction"
    rows: list[dict[str, Any]] = []
    seen: dict[tuple, str] = {}
    sections = []
    notes: dict[str, list[str]] = {}  # each figure's caption names the runs of its own setting
    for sweep in sweeps:
        sweep = Path(sweep)
        recorded = json.loads((sweep / "sweep.json").read_text(encoding="utf-8"))
        summary = read_summary(sweep)
        if recorded.get("final_policies_of"):
            summary = [_with_final_selection(row) for row in summary]
        for row in summary:
            key = (row["setting"], row["av_noise"], row["ped_noise"], row.get("options", ""))
            if key in seen:
                variant = f" with options {key[3]!r}" if key[3] else ""
                raise ValueError(
                    f"Setting {key[0]} at alpha_ped={key[2]:g}{variant} is in both {seen[key]} "
                    f"and {sweep}."
                )
            seen[key] = str(sweep)
        rows += summary
        for setting in dict.fromkeys(r["setting"] for r in summary):
            notes.setdefault(setting, []).append(caption(sweep, for_figure=True))
        sections.append(_sweep_section(sweep, recorded))
    rows.sort(
        key=lambda r: ({"1": 0, "2": 1, "X": 2}[r["setting"]], r.get("options", ""), r["ped_noise"])
    )
    # an options column only where some runs were made with other options (e.g. select=best)
    with_options = any(r.get("options") for r in rows)
    joined = {s: " | ".join(dict.fromkeys(texts)) for s, texts in notes.items()}
    paths = [p for p in plot_summary(rows, figures_dir, notes=joined) if p.suffix == ".png"]

    table = _numbers_table(rows, with_options)
    comparison = _before_and_after(rows, before) if before else []
    figure_lines = [f"![{p.stem}]({os.path.relpath(p, out.parent)})\n" for p in paths]
    text = "\n".join(
        [
            f"# {title}",
            "",
            "<!-- Written by `highway-crosswalk report`; do not edit by hand. -->",
            "",
            intro,
            "",
            *([note, ""] if note else []),
            "## What was run",
            "",
            *sections,
            "## Numbers",
            "",
            "Median over seeds, with the 10 % and 90 % quantiles in brackets (the paper's band). "
            "Durations are means over the episodes where that agent reached its goal; the arrival "
            "columns are the shares of episodes in which it did (an episode that times out has "
            "left at least one agent on its way).",
            "",
            *table,
            "",
            *comparison,
            "## Figures",
            "",
            *figure_lines,
            "",
        ]
    )
    write_atomic(out, text)
    return out


#: The grid table counts the runs at or below this collision rate (0.05 %: 5 of 10,000
#: evaluation episodes)...
GRID_COLLISIONS_AT_MOST = 0.0005
#: ... and at or below these timeout rates, per setting (0.5 % in setting 1, 5 % in setting 2).
GRID_TIMEOUTS_AT_MOST = {"1": 0.005, "2": 0.05}


def read_results(path: str | os.PathLike[str]) -> list[dict[str, str]]:
    """The finished runs (``status`` ok) of a results.csv."""
    with open(path, newline="", encoding="utf-8") as file:
        return [row for row in csv.DictReader(file) if row["status"] == "ok"]


def grid_table(
    sources: Sequence[tuple[str, Sequence[Mapping[str, str]]]],
    setting: str,
    collisions_at_most: float = GRID_COLLISIONS_AT_MOST,
    timeouts_at_most: float | None = None,
) -> list[str]:
    """A Markdown table of a grid's per-run results, a row per noise level and source.

    Each row gives, over the seeds of that source at that alpha_ped, the median and the worst
    collision and timeout rates, how many runs are at or below ``collisions_at_most`` and
    ``timeouts_at_most`` (rates; by default 0.05 % and :data:`GRID_TIMEOUTS_AT_MOST` of the
    setting), and the median AV and pedestrian times to goal.

    :param sources: (label, results.csv rows) pairs, e.g. the same grid's final policies and
        selected models; rows of other settings and unfinished runs are left out.
    :param setting: ``"1"`` or ``"2"``.
    :raises ValueError: where no noise level of ``setting`` is in every source.
    """
    if timeouts_at_most is None:
        timeouts_at_most = GRID_TIMEOUTS_AT_MOST[setting]
    by_source = [
        (label, [r for r in rows if r["setting"] == setting and r["status"] == "ok"])
        for label, rows in sources
    ]
    levels = sorted(
        set.intersection(*({float(r["ped_noise"]) for r in runs} for _, runs in by_source))
    )
    if not levels:
        raise ValueError(f"No noise level of setting {setting} is in every source.")
    lines = [
        "| α_ped | median collisions | worst collisions "
        f"| runs at or below {100 * collisions_at_most:g} % collisions "
        "| median timeouts | worst timeouts "
        f"| runs at or below {100 * timeouts_at_most:g} % timeouts "
        "| median AV / pedestrian time to goal [s] |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for level in levels:
        for label, runs in by_source:
            at = [r for r in runs if abs(float(r["ped_noise"]) - level) < 1e-9]
            collisions = [float(r["collision_rate"]) for r in at]
            timeouts = [float(r["timeout_rate"]) for r in at]
            cells = [
                f"{level:g}: {label}",
                f"{100 * statistics.median(collisions):.3f} %",
                f"{100 * max(collisions):.2f} %",
                f"{sum(c <= collisions_at_most + 1e-12 for c in collisions)} of {len(at)}",
                f"{100 * statistics.median(timeouts):.2f} %",
                f"{100 * max(timeouts):.2f} %",
                f"{sum(t <= timeouts_at_most + 1e-12 for t in timeouts)} of {len(at)}",
                f"{statistics.median(float(r['av_duration_mean']) for r in at):.2f} / "
                f"{statistics.median(float(r['ped_duration_mean']) for r in at):.2f}",
            ]
            lines.append("| " + " | ".join(cells) + " |")
    return lines
