"""``highway-crosswalk recheck-selection``: a validated-average sweep's candidates validated
again (experiments.selection_recheck)."""

from __future__ import annotations

import csv
import hashlib
import json
import shutil
from pathlib import Path

import pytest

from highway_crosswalk.agents import load_agent
from highway_crosswalk.agents.pretrained import pretrained_path
from highway_crosswalk.cli import build_parser, main
from highway_crosswalk.envs.settings import get_setting
from highway_crosswalk.experiments.selection_recheck import changed_choices, recheck_selection
from highway_crosswalk.experiments.specs import make_specs
from highway_crosswalk.experiments.sweep import run_sweep
from highway_crosswalk.training.common import validate, validated_choice


def _digests(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}  # fmt: skip


def test_the_command_parses_its_options():
    argv = ["recheck-selection", "--sweep", "s", "--validation-episodes", "5000", "--out", "f.csv"]
    args = build_parser().parse_args(argv)
    assert (args.sweep, args.validation_episodes, args.out, args.engine) == (
        "s",
        5000,
        "f.csv",
        None,
    )
    assert build_parser().parse_args([*argv, "--engine", "vector"]).engine == "vector"
    assert main([*argv[:3], "--validation-episodes", "0", "--out", "f.csv"]) == 2
    assert main([*argv, "--engine", "fast"]) == 2
    assert main(argv[:3]) == 2  # --validation-episodes and --out are required


def test_recheck_validates_each_candidate_as_the_run_did_and_changes_nothing(tmp_path, capsys):
    """At the run's own validation size the command gives each candidate the validation the run
    recorded, also for a run that kept another model (its average then read from
    RUN/average/), names the recorded and the rule's choice, and leaves the runs as they were."""
    options = {"learning_starts": 30, "select": "validated-average", "validation_episodes": 6}
    specs = make_specs(["2"], [0.2], 1, {"episodes": 4, "eval_episodes": 8, **options})
    run_sweep(specs, tmp_path / "sweep", workers=1, progress=False)
    (run,) = (tmp_path / "sweep" / "runs").iterdir()
    recorded = json.loads((run / "selection.json").read_text())
    assert recorded["chosen"] == "average" and set(recorded["candidates"]) == {"average", "final"}
    # A final model that plays differently from the 4-episode average (which stands still), so
    # that a mix-up of the two shows; then what the trainers do when the rule keeps another
    # model: it becomes the run's model, and the average moves to RUN/average/.
    (run / "average").mkdir(exist_ok=True)
    for agent in ("av", "pedestrian"):
        shutil.copyfile(pretrained_path("setting-2_ped-0.0") / f"{agent}.zip",
                        run / "final" / f"{agent}.zip")  # fmt: skip
        shutil.copyfile(run / f"{agent}.zip", run / "average" / f"averaged_{agent}.zip")
        shutil.copyfile(run / "final" / f"{agent}.zip", run / f"{agent}.zip")
    (run / "selection.json").write_text(json.dumps({**recorded, "chosen": "final"}))
    final = {a: load_agent(run / "final" / f"{a}.zip", agent=a) for a in ("av", "pedestrian")}
    expected = {"average": recorded["candidates"]["average"],
                "final": validate(get_setting("2"), 0.2, 0.05, 0, final, 6)}  # fmt: skip
    assert expected["final"]["timeout_rate"] != expected["average"]["timeout_rate"]
    before = _digests(tmp_path / "sweep")

    out = tmp_path / "tables" / "recheck.csv"
    command = ["recheck-selection", "--sweep", str(tmp_path / "sweep"),
               "--validation-episodes", "6", "--out", str(out)]  # fmt: skip
    assert main(command) == 0
    assert _digests(tmp_path / "sweep") == before
    with open(out, newline="", encoding="utf-8") as handle:
        rows = {r["candidate"]: r for r in csv.DictReader(handle)}
    assert set(rows) == set(expected)
    chosen = validated_choice(expected, 6)
    for name, metrics in expected.items():
        for key in ("collision_rate", "timeout_rate", "av_duration_mean"):
            assert float(rows[name][key]) == metrics[key], (name, key)
        assert rows[name]["kept"] == "final" and rows[name]["chosen"] == chosen
        assert rows[name]["run_id"] == run.name and rows[name]["validation_episodes"] == "6"
    printed = capsys.readouterr().out.strip().splitlines()
    changes = 0 if chosen == "final" else 1
    assert printed[0] == f"{out}: 1 runs; {changes} would choose differently"
    assert printed[1:] == ([] if chosen == "final" else [f"  {run.name}: final -> {chosen}"])


def test_changed_choices_name_each_run_once():
    rows = [
        {"run_id": "b", "kept": "average", "chosen": "final"},
        {"run_id": "b", "kept": "average", "chosen": "final"},
        {"run_id": "a", "kept": "average", "chosen": "average"},
    ]
    assert changed_choices(rows) == [("b", "average", "final")]


def test_recheck_refuses_a_directory_without_selected_runs(tmp_path, capsys):
    command = ["recheck-selection", "--sweep", str(tmp_path), "--validation-episodes", "5",
               "--out", str(tmp_path / "x.csv")]  # fmt: skip
    assert main(command) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith("highway-crosswalk recheck-selection: error: ")
    assert "no run with a selection.json" in line and not (tmp_path / "x.csv").exists()
    with pytest.raises(ValueError, match="engine"):
        recheck_selection(tmp_path, 5, tmp_path / "x.csv", engine="fast")
