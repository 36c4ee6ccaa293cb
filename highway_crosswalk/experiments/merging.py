"""One sweep's tables from several: a grid trained in parts (other sessions, other machines).

A sweep's runs are independent of each other (each its own seeds; a fleet member trains as it
would alone), so a grid may be run as several sweeps, e.g. three noise levels per session, and
its tables put together afterwards. :func:`merge_sweeps` reads each part's sweep.json and
results.csv (a sweep directory, or the tables of one kept without its runs, as in
``results/``) and writes into ``out`` what :mod:`~highway_crosswalk.experiments.sweep` would
have written for all of them: results.csv, summary.csv and sweep.json (the runs, the training
intervals of every part with ``training_wall_seconds`` their union, and under ``parts`` each
part's name, command and wall time), plus ``selection/<run id>.json``, each run's record of how
``--select validated-average`` chose its model, where the parts hold one.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from highway_crosswalk.common.files import read_json, write_json
from highway_crosswalk.experiments.report import sweep_command
from highway_crosswalk.experiments.results import write_rows
from highway_crosswalk.experiments.sweep import union_seconds


def _part(path: Path) -> tuple[dict[str, Any], list[dict[str, str]]]:
    """A part's sweep.json and results.csv rows; ValueError where it holds no sweep's tables."""
    recorded = read_json(path / "sweep.json")
    if not isinstance(recorded, dict) or "runs" not in recorded:
        raise ValueError(f"{str(path)!r} holds no sweep: no sweep.json with its runs")
    if not (path / "results.csv").is_file():
        raise ValueError(f"{str(path)!r} holds no results.csv")
    with open(path / "results.csv", newline="", encoding="utf-8") as handle:
        return recorded, list(csv.DictReader(handle))


def _selections(path: Path) -> dict[str, Path]:
    """Each run's selection record in a part: selection/<run id>.json in kept tables, or
    runs/<run id>/selection.json in a sweep directory."""
    found = {p.stem: p for p in sorted((path / "selection").glob("*.json"))}
    for record in sorted((path / "runs").glob("*/selection.json")):
        found.setdefault(record.parent.name, record)
    return found


def _described(path: Path, recorded: dict[str, Any]) -> list[dict[str, Any]]:
    """The ``parts`` entries of one part: those of a merged one, else the part itself."""
    if "parts" in recorded:
        return list(recorded["parts"])
    final_of = recorded.get("final_policies_of")  # (a sweep's final policies: "SWEEP/final")
    return [
        {
            "name": f"{final_of}/{path.name}" if final_of else path.name,
            "command": recorded.get("command") or sweep_command(recorded["runs"], path.name),
            "runs": len(recorded["runs"]),
            "training_wall_seconds": recorded.get("training_wall_seconds", 0.0),
            "versions": recorded.get("versions", {}),
        }
    ]


def merge_sweeps(parts: Sequence[str | os.PathLike[str]], out: str | os.PathLike[str]) -> Path:
    """Write the tables of the sweeps ``parts`` together into ``out``; returns ``out``.

    Every part is read before anything is written, so ``out`` may be one of them (adding a new
    part to tables merged before). A part that is itself a merge contributes its own parts.

    :param parts: sweep directories, or directories of a sweep's tables (sweep.json,
        results.csv, optionally selection/), at least one.
    :param out: the directory to write, created if needed.
    :raises ValueError: for no parts, a part without a sweep's tables, or a run in two parts.
    """
    if not parts:
        raise ValueError("merge_sweeps needs at least one part")
    paths = [Path(p) for p in parts]
    runs: list[dict[str, Any]] = []
    rows: list[dict[str, str]] = []
    intervals: list[list[float]] = []
    described: list[dict[str, Any]] = []
    owner: dict[str, Path] = {}
    selections: dict[str, bytes] = {}
    first_versions: dict[str, Any] = {}
    finals = []
    for path in paths:
        recorded, results = _part(path)
        finals.append(bool(recorded.get("final_policies_of")))
        for run in recorded["runs"]:
            if run["run_id"] in owner:
                raise ValueError(
                    f"run {run['run_id']} is in both {str(owner[run['run_id']])!r} and "
                    f"{str(path)!r}: each run may come from one part only"
                )
            owner[run["run_id"]] = path
        runs += recorded["runs"]
        rows += results
        intervals += [list(pair) for pair in recorded.get("training_intervals", [])]
        described += _described(path, recorded)
        first_versions = first_versions or dict(recorded.get("versions", {}))
        selections |= {run_id: p.read_bytes() for run_id, p in _selections(path).items()}
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_rows(out, rows)
    folder = out / "selection"
    shutil.rmtree(folder, ignore_errors=True)  # (a part's own was read in full above)
    if selections:
        folder.mkdir()
        for run_id, data in selections.items():
            (folder / f"{run_id}.json").write_bytes(data)
    write_json(
        out / "sweep.json",
        {
            "runs": runs,
            "versions": first_versions,
            "command": "; then ".join(part["command"] for part in described),
            "parts": described,
            "training_wall_seconds": round(union_seconds(intervals), 3),
            "training_intervals": sorted(intervals),
            # the final policies of sweeps are those of the merged sweep, which OUT's folder names
            **({"final_policies_of": out.resolve().parent.name} if all(finals) else {}),
        },
    )
    return out


def describe(out: str | os.PathLike[str]) -> str:
    """One line on merged tables: runs and training time per part."""
    recorded = json.loads((Path(out) / "sweep.json").read_text(encoding="utf-8"))
    shown = ", ".join(
        f"{p['name']} ({p['runs']} runs, {p['training_wall_seconds'] / 3600:.2f} h)"
        for p in recorded["parts"]
    )
    return (
        f"{out}: {len(recorded['runs'])} runs from {len(recorded['parts'])} part(s): {shown}; "
        f"training {recorded['training_wall_seconds'] / 3600:.2f} h in all"
    )
