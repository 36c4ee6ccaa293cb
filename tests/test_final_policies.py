"""``highway-crosswalk final-policies``: the final policies of a sweep that selected another
model (experiments.final_policies)."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import pytest

from highway_crosswalk.agents.pretrained import pretrained_path
from highway_crosswalk.cli import build_parser, main
from highway_crosswalk.experiments.final_policies import (
    evaluate_final_policies,
    final_entry,
    final_spec,
)
from highway_crosswalk.experiments.report import write_report
from highway_crosswalk.experiments.specs import make_spec, make_specs
from highway_crosswalk.experiments.sweep import run_sweep

METRICS = ("collision_rate", "timeout_rate", "av_duration_mean", "ped_duration_mean", "collisions")


def _rows(path: Path) -> dict[tuple[str, str, str], dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as handle:
        return {(r["setting"], r["ped_noise"], r["seed"]): r for r in csv.DictReader(handle)}


def test_the_command_parses_its_options():
    args = build_parser().parse_args(["final-policies", "--sweep", "sweeps/grid"])
    assert (args.sweep, args.workers) == ("sweeps/grid", 2)
    args = build_parser().parse_args(["final-policies", "--sweep", "s", "--workers", "3"])
    assert args.workers == 3
    assert main(["final-policies", "--sweep", "s", "--workers", "0"]) == 2
    assert main(["final-policies"]) == 2  # --sweep is required


def test_the_final_spec_is_the_run_with_select_final():
    selecting = make_spec("1", 0.1, 3, {"select": "best", "validate_every": 250, "tau": 0.5})
    entry = {**selecting.to_dict(), "status": "ok"}
    final = final_spec(entry)
    assert final == make_spec("1", 0.1, 3, {"select": "final", "tau": 0.5})
    made = final_entry(entry)
    assert made["run_id"] == selecting.run_id != final.run_id  # the run whose RUN/final/ it is
    assert made["status"] == "ok" and made["select"] == "final" and made["validate_every"] is None
    assert made["train_options"] == {"select": "final", "tau": 0.5}
    # a sweep.json entry of the earlier layout: the options given as (key, value) pairs
    pairs = [["select", "best"], ["validate_every", 250], ["tau", 0.5]]
    earlier = {"setting": "1", "ped_noise": 0.1, "seed": 3, "run_id": "r", "train_options": pairs}
    assert final_spec(earlier) == final


@pytest.mark.slow
def test_the_final_policies_of_a_selecting_sweep_are_those_of_select_final(tmp_path, capsys):
    """A sweep that selects (validated-average) keeps, in RUN/final/, the models that the same
    sweep with the default select=final ends with: the command's evaluation of them equals that
    sweep's own, run by run; its directory is a sweep of its own for the report."""
    common = {"episodes": 4, "eval_episodes": 16, "learning_starts": 30}  # gradient steps
    selecting = {**common, "select": "validated-average", "validation_episodes": 4}
    both = [("1", 0.0), ("2", 0.2)]

    def sweep(out: Path, options: dict) -> None:
        specs = []
        for setting, ped in both:
            specs += make_specs([setting], [ped], 1, options)
        run_sweep(specs, out, workers=1, progress=False)

    sweep(tmp_path / "selected", selecting)
    sweep(tmp_path / "final-select", {**common, "select": "final"})
    for run in (tmp_path / "selected" / "runs").iterdir():  # a kept model not to be taken
        for agent in ("av", "pedestrian"):
            if (run / f"{agent}.zip").is_file():
                shutil.copyfile(pretrained_path("setting-2_ped-0.0") / f"{agent}.zip",
                                run / f"{agent}.zip")  # fmt: skip
    command = ["final-policies", "--sweep", str(tmp_path / "selected"), "--workers", "1"]
    assert main(command) == 0
    table = tmp_path / "selected" / "final" / "results.csv"
    assert capsys.readouterr().out.strip() == f"{table}: the final policies of 2 runs"
    ours, theirs = (_rows(tmp_path / "selected" / "final" / "results.csv"),
                    _rows(tmp_path / "final-select" / "results.csv"))  # fmt: skip
    assert set(ours) == set(theirs) and len(ours) == 2
    for key, row in ours.items():
        assert row["options"] == theirs[key]["options"] == "learning_starts=30 select=final"
        assert row["status"] == "ok"
        for metric in METRICS:
            assert row[metric] == theirs[key][metric], (key, metric)
    recorded = json.loads((tmp_path / "selected" / "final" / "sweep.json").read_text())
    assert recorded["command"] == "highway-crosswalk final-policies --sweep selected"
    assert recorded["final_policies_of"] == "selected"
    final = {"learning_starts": 30, "select": "final"}
    assert all(r["train_options"] == final and r["select"] == "final" for r in recorded["runs"])
    (log,) = (tmp_path / "selected" / "runs").glob("setting-2*/av_log.csv")
    with open(log, newline="", encoding="utf-8") as handle:  # the models did learn
        assert any(row["mean_loss"] for row in csv.DictReader(handle))
    page = write_report([tmp_path / "selected" / "final"], tmp_path / "page.md").read_text()
    assert "- command: `highway-crosswalk final-policies --sweep selected`" in page

    # a second call evaluates nothing again
    evaluation = next((tmp_path / "selected" / "runs").glob("*/final/eval.json"))
    before = evaluation.stat().st_mtime_ns
    assert main(command) == 0
    assert evaluation.stat().st_mtime_ns == before


def test_a_sweep_without_final_models_or_no_sweep_is_refused_in_one_line(tmp_path, capsys):
    specs = make_specs(["1"], [0.0], 1, {"episodes": 2, "eval_episodes": 4, "select": "final"})
    run_sweep(specs, tmp_path / "plain", workers=1, progress=False)
    assert main(["final-policies", "--sweep", str(tmp_path / "plain")]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith("highway-crosswalk final-policies: error: ")
    assert "has no RUN/final/" in line and "--select final" in line
    assert not (tmp_path / "plain" / "final").exists()
    assert main(["final-policies", "--sweep", str(tmp_path / "nothing")]) == 2
    assert "holds no sweep" in capsys.readouterr().err
    with pytest.raises(ValueError, match="workers"):
        evaluate_final_policies(tmp_path / "plain", workers=0)


def test_the_final_policies_are_evaluated_on_the_engine_of_the_runs_own_evaluations(tmp_path):
    """A sweep evaluated on the vector engine (``eval_engine="vector"``) has its final
    policies evaluated on it too: the same numbers as the same sweep with select=final."""
    learning = {"episodes": 4, "eval_episodes": 64, "learning_starts": 30, "eval_engine": "vector"}
    selecting = {**learning, "select": "validated-average", "validation_episodes": 4}
    for name, options in (
        ("selected", selecting),
        ("final-select", {**learning, "select": "final"}),
    ):
        specs = make_specs(["1"], [0.1], 1, options)
        run_sweep(specs, tmp_path / name, workers=1, progress=False)
    out = evaluate_final_policies(tmp_path / "selected", workers=1, progress=False)
    assert out == tmp_path / "selected" / "final"
    (evaluation,) = (tmp_path / "selected" / "runs").glob("*/final/eval.json")
    assert json.loads(evaluation.read_text())["engine"] == "vector"
    ours, theirs = _rows(out / "results.csv"), _rows(tmp_path / "final-select" / "results.csv")
    for key, row in ours.items():
        assert "eval_engine=vector" in row["options"]
        for metric in METRICS:
            assert row[metric] == theirs[key][metric], (key, metric)
