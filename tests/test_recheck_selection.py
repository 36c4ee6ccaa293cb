"""tools/recheck_selection.py: a validated-average sweep's candidates validated again."""

from __future__ import annotations

import csv
import hashlib
import json
import shutil
import subprocess
import sys
from pathlib import Path

from highway_crosswalk.agents import load_agent
from highway_crosswalk.agents.pretrained import pretrained_path
from highway_crosswalk.envs.settings import get_setting
from highway_crosswalk.experiments.specs import make_specs
from highway_crosswalk.experiments.sweep import run_sweep
from highway_crosswalk.training.common import validate, validated_choice

TOOL = Path(__file__).resolve().parents[1] / "tools" / "recheck_selection.py"


def _digests(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}  # fmt: skip


def test_recheck_validates_each_candidate_as_the_run_did_and_changes_nothing(tmp_path):
    """At the run's own validation size the tool gives each candidate the validation the run
    recorded, also for a run that kept another model (its average then read from
    RUN/average/), names the recorded and the rule's choice, and leaves the runs as they were."""
    options = {"learning_starts": 30, "select": "validated-average", "validation_episodes": 6}
    specs = make_specs(["2"], [0.2], 1, episodes=4, eval_episodes=8, train_options=options)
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

    out = tmp_path / "recheck.csv"
    tool = [sys.executable, str(TOOL), "--sweep", str(tmp_path / "sweep"),
            "--validation-episodes", "6", "--out", str(out)]  # fmt: skip
    made = subprocess.run(tool, capture_output=True, text=True, timeout=600)
    assert made.returncode == 0, made.stderr
    assert _digests(tmp_path / "sweep") == before
    with open(out, newline="", encoding="utf-8") as handle:
        rows = {r["candidate"]: r for r in csv.DictReader(handle)}
    assert set(rows) == set(expected)
    for name, metrics in expected.items():
        for key in ("collision_rate", "timeout_rate", "av_duration_mean"):
            assert float(rows[name][key]) == metrics[key], (name, key)
        assert rows[name]["kept"] == "final"
        assert rows[name]["chosen"] == validated_choice(expected, 6)


def test_recheck_refuses_a_directory_without_selected_runs(tmp_path):
    made = subprocess.run(
        [
            sys.executable,
            str(TOOL),
            "--sweep",
            str(tmp_path),
            "--validation-episodes",
            "5",
            "--out",
            str(tmp_path / "x.csv"),
        ],  # fmt: skip
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert made.returncode == 2 and "no run with a selection.json" in made.stderr
