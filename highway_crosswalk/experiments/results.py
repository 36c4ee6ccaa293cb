"""A sweep's tables: ``results.csv`` (one row per run) and ``summary.csv`` (the median and the
10 % / 90 % quantiles per setting and alpha_ped), and the records of runs that failed."""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from highway_crosswalk.common.files import package_versions, write_atomic
from highway_crosswalk.experiments.specs import spec_from_dict

#: The metrics summarised across seeds, and their columns in results.csv: the paper's four,
#: then the shares of episodes in which each agent arrived (which agent a timeout left on its way).
METRICS = (
    "collision_rate",
    "timeout_rate",
    "av_duration_mean",
    "ped_duration_mean",
    "av_arrival_rate",
    "ped_arrival_rate",
)
#: Quantiles of the band (the paper's 80 % interval) and the median.
QUANTILES = {"median": 0.5, "q10": 0.1, "q90": 0.9}
#: The error recorded for a run stopped by Ctrl-C (its checkpoint kept).
INTERRUPTED = "interrupted (Ctrl-C); run the same sweep again to resume it from its checkpoint"

RESULT_COLUMNS = (
    "run_id",
    "setting",
    "av_noise",
    "ped_noise",
    "seed",
    "episodes",
    "eval_episodes",
    "trainer",
    "options",
    "status",
    *METRICS,
    "collisions",
    "eval_episodes_run",
    "wall_time",
    "train_seconds",
    "trained_until",
    "error",
    "versions",
)


def failed_record(spec: Mapping[str, Any], error: str) -> dict[str, Any]:
    """The record (result.json) of a run that could not write its own: its worker died, its
    fleet failed, or it was interrupted."""
    return {
        **spec,
        # (a spec's own where it has one: a spec with a bad option must still be recorded)
        "run_id": spec["run_id"] if "run_id" in spec else spec_from_dict(spec).run_id,
        "status": "failed",
        "metrics": {},
        "error": error,
        "wall_time": 0.0,
        "train_seconds": None,
        "trained_until": None,
        "versions": package_versions(),
    }


def options_label(train_options: Mapping[str, Any] | Sequence[Any] | None) -> str:
    """A run's train options as results.csv and summary.csv show them: ``"gamma=0.995
    n_steps=5"`` (sorted), ``""`` for the defaults. Runs that differ in them are summarised
    apart."""
    items = dict(train_options or {})
    return " ".join(f"{key}={items[key]}" for key in sorted(items))


def result_row(record: Mapping[str, Any]) -> dict[str, Any]:
    """The results.csv row of a run's record."""
    metrics = record.get("metrics") or {}
    row = {column: record.get(column, "") for column in RESULT_COLUMNS}
    row["options"] = options_label(record.get("train_options"))
    for metric in METRICS:
        value = metrics.get(metric)
        if value is None and metric.endswith("_arrival_rate") and metrics.get("episodes"):
            # records without the arrival rates still hold the counts
            arrivals = metrics.get(metric.replace("_arrival_rate", "_arrivals"))
            value = None if arrivals is None else arrivals / metrics["episodes"]
        row[metric] = "" if value is None else value
    row["collisions"] = metrics.get("collisions", "")
    row["eval_episodes_run"] = metrics.get("episodes", "")
    row["versions"] = json.dumps(record.get("versions", {}), sort_keys=True)
    return row


def _write_csv(path: Path, columns: Sequence[str], rows: Iterable[Mapping[str, Any]]) -> None:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(columns))
    writer.writeheader()
    writer.writerows(rows)
    write_atomic(path, buffer.getvalue())


def _ordered(rows: Iterable[Mapping[str, Any]]) -> list[Any]:
    """results.csv's order: by setting, options, alpha_ped, seed."""
    return sorted(
        rows,
        key=lambda r: (str(r["setting"]), r["options"], float(r["ped_noise"]), int(r["seed"])),
    )


def write_results(out: Path, records: Iterable[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Write results.csv (one row per run, sorted by setting, alpha_ped, seed); returns the rows."""
    rows = _ordered(result_row(r) for r in records)
    _write_csv(out / "results.csv", RESULT_COLUMNS, rows)
    return rows


def write_rows(out: Path, rows: Iterable[Mapping[str, Any]]) -> None:
    """Write results.csv and summary.csv from results.csv rows (e.g. read back from several
    sweeps' tables), in :func:`write_results`'s order."""
    ordered = _ordered(rows)
    _write_csv(out / "results.csv", RESULT_COLUMNS, ordered)
    write_summary(out, summarise(ordered))


def summarise(rows: Iterable[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per (setting, alpha_AV, alpha_ped, train options): the median and 10 % / 90 % quantiles
    of each metric over the runs with status ``ok`` (numpy's default linear interpolation;
    durations that a run could not measure are left out). Runs with other options (other
    hyperparameters, ``select=best``) are never pooled with the defaults."""
    groups: dict[tuple[str, float, float, str], list[Mapping[str, Any]]] = {}
    for row in rows:
        if row["status"] != "ok":
            continue
        key = (
            str(row["setting"]),
            float(row["av_noise"]),
            float(row["ped_noise"]),
            str(row.get("options") or ""),
        )
        groups.setdefault(key, []).append(row)
    summary = []
    for (setting, av_noise, ped_noise, options), members in sorted(groups.items()):
        entry: dict[str, Any] = {
            "setting": setting,
            "av_noise": av_noise,
            "ped_noise": ped_noise,
            "options": options,
            "runs": len(members),
        }
        for metric in METRICS:
            values = np.array(
                [float(m[metric]) for m in members if m.get(metric) not in ("", None)]
            )
            for suffix, q in QUANTILES.items():
                entry[f"{metric}_{suffix}"] = float(np.quantile(values, q)) if values.size else ""
        summary.append(entry)
    return summary


def write_summary(out: Path, summary: Sequence[Mapping[str, Any]]) -> None:
    """Write summary.csv from :func:`summarise`'s rows."""
    columns = ["setting", "av_noise", "ped_noise", "options", "runs"] + [
        f"{metric}_{suffix}" for metric in METRICS for suffix in QUANTILES
    ]
    _write_csv(out / "summary.csv", columns, summary)


def write_tables(out: Path, records: Iterable[Mapping[str, Any]]) -> None:
    """Write results.csv and summary.csv from the runs' records."""
    write_summary(out, summarise(write_results(out, records)))
