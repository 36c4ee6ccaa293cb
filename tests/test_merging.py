"""A sweep run in parts: its tables merged (experiments.merging, ``highway-crosswalk
merge-sweeps``) are those of the one sweep of all its runs."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import pytest

from highway_crosswalk.cli import build_parser, main
from highway_crosswalk.experiments.merging import merge_sweeps
from highway_crosswalk.experiments.report import write_report
from highway_crosswalk.experiments.specs import make_specs
from highway_crosswalk.experiments.sweep import run_sweep

#: results.csv's columns that a run's training decides (not when or how long it ran).
OUTCOME = ("run_id", "status", "options", "collision_rate", "timeout_rate", "av_duration_mean",
           "ped_duration_mean", "av_arrival_rate", "ped_arrival_rate", "collisions")  # fmt: skip
OPTIONS = {"learning_starts": 30, "select": "validated-average", "validation_episodes": 4}


def _sweep(out: Path, levels: list[float]) -> Path:
    specs = make_specs(["1"], levels, 1, {"episodes": 3, "eval_episodes": 8, **OPTIONS})
    run_sweep(specs, out, workers=1, progress=False)
    return out


def _csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as handle:
        return list(csv.DictReader(handle))


@pytest.fixture(scope="module")
def sweeps(tmp_path_factory):
    root = tmp_path_factory.mktemp("parts")
    return {
        "a": _sweep(root / "part-a", [0.0]),
        "b": _sweep(root / "part-b", [0.2]),
        "whole": _sweep(root / "whole", [0.0, 0.2]),
    }


def test_merged_parts_give_the_tables_of_the_whole_sweep(sweeps, tmp_path):
    out = merge_sweeps([sweeps["a"], sweeps["b"]], tmp_path / "merged")
    merged, whole = _csv(out / "results.csv"), _csv(sweeps["whole"] / "results.csv")
    assert [{k: r[k] for k in OUTCOME} for r in merged] == [
        {k: r[k] for k in OUTCOME} for r in whole
    ]
    assert _csv(out / "summary.csv") == _csv(sweeps["whole"] / "summary.csv")
    recorded = json.loads((out / "sweep.json").read_text())
    parts = [json.loads((sweeps[p] / "sweep.json").read_text()) for p in ("a", "b")]
    assert [r["run_id"] for r in recorded["runs"]] == [
        r["run_id"] for part in parts for r in part["runs"]
    ]
    # the parts ran one after the other: their training times add up
    assert recorded["training_wall_seconds"] == pytest.approx(
        sum(p["training_wall_seconds"] for p in parts), abs=0.01
    )
    assert [p["name"] for p in recorded["parts"]] == ["part-a", "part-b"]
    assert "--ped-noise 0 " in recorded["parts"][0]["command"]
    assert recorded["parts"][1]["command"].endswith("--out part-b")
    assert sorted(p.stem for p in (out / "selection").glob("*.json")) == sorted(
        r["run_id"] for r in merged
    )
    page = write_report([out], tmp_path / "page.md").read_text()
    assert "### `merged`" in page and recorded["parts"][1]["command"] in page


def test_the_command_parses_its_options():
    args = build_parser().parse_args(["merge-sweeps", "--out", "grid", "part-a", "part-b"])
    assert (args.out, args.parts) == ("grid", ["part-a", "part-b"])
    assert main(["merge-sweeps", "--out", "grid"]) == 2  # at least one part
    assert main(["merge-sweeps", "part-a"]) == 2  # --out is required


def test_a_part_added_to_merged_tables_in_place(sweeps, tmp_path, capsys):
    kept = tmp_path / "kept"
    merge_sweeps([sweeps["a"]], kept)
    assert main(["merge-sweeps", "--out", str(kept), str(kept), str(sweeps["b"])]) == 0
    assert "2 runs from 2 part(s)" in capsys.readouterr().out
    recorded = json.loads((kept / "sweep.json").read_text())
    assert [p["name"] for p in recorded["parts"]] == ["part-a", "part-b"]
    assert len(_csv(kept / "results.csv")) == 2 and len(list((kept / "selection").iterdir())) == 2


def test_a_run_in_two_parts_or_a_folder_without_a_sweep_is_refused(sweeps, tmp_path, capsys):
    with pytest.raises(ValueError, match="is in both"):
        merge_sweeps([sweeps["a"], sweeps["whole"]], tmp_path / "twice")
    with pytest.raises(ValueError, match="no sweep.json"):
        merge_sweeps([sweeps["a"], tmp_path], tmp_path / "none")
    copy = shutil.copytree(sweeps["b"], tmp_path / "no-results")
    (copy / "results.csv").unlink()
    assert main(["merge-sweeps", "--out", str(tmp_path / "o"), str(copy)]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith("highway-crosswalk merge-sweeps: error: ")
    assert "holds no results.csv" in line and not (tmp_path / "o").exists()
    twice = [str(sweeps["a"]), str(sweeps["whole"])]
    assert main(["merge-sweeps", "--out", str(tmp_path / "o"), *twice]) == 2
    assert "is in both" in capsys.readouterr().err


@pytest.mark.slow
def test_the_final_policies_of_parts_merge_as_the_final_policies_of_the_whole(sweeps, tmp_path):
    for part in ("a", "b"):
        assert main(["final-policies", "--sweep", str(sweeps[part]), "--workers", "1"]) == 0
    out = merge_sweeps([sweeps["a"] / "final", sweeps["b"] / "final"], tmp_path / "grid" / "final")
    recorded = json.loads((out / "sweep.json").read_text())
    assert recorded["final_policies_of"] == "grid"
    assert [p["name"] for p in recorded["parts"]] == ["part-a/final", "part-b/final"]
    assert recorded["command"] == (
        "highway-crosswalk final-policies --sweep part-a; then "
        "highway-crosswalk final-policies --sweep part-b"
    )
    assert [r["options"] for r in _csv(out / "results.csv")] == [
        "learning_starts=30 select=final"
    ] * 2
    page = write_report([out], tmp_path / "page.md").read_text()
    assert "### `grid/final`" in page
