"""The grid table of per-run results (`highway-crosswalk report --grid-table`), and the tables
of docs/agents.md printed by it from the committed results."""

from __future__ import annotations

import csv
import shlex
from pathlib import Path

import pytest

from highway_crosswalk.cli import main
from highway_crosswalk.experiments.report import grid_table

ROOT = Path(__file__).resolve().parents[1]
FIELDS = ("setting", "ped_noise", "seed", "status", "collision_rate", "timeout_rate",
          "av_duration_mean", "ped_duration_mean")  # fmt: skip


def _row(setting, noise, seed, collisions, timeouts, av=5.0, ped=6.0, status="ok"):
    return {"setting": setting, "ped_noise": str(noise), "seed": str(seed), "status": status,
            "collision_rate": str(collisions), "timeout_rate": str(timeouts),
            "av_duration_mean": str(av), "ped_duration_mean": str(ped)}  # fmt: skip


def _write(path: Path, rows) -> Path:
    with path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=FIELDS)
        writer.writeheader()
        writer.writerows(rows)
    return path


def test_a_row_per_level_and_source_over_the_levels_every_source_has():
    old = [_row("2", 0.0, s, c, t) for s, (c, t) in enumerate([(0.002, 0.1), (0.004, 0.3)])]
    old += [_row("2", 0.4, 0, 0.01, 0.5)]  # a level the other source lacks: left out
    new = [_row("2", 0.0, s, c, t, av=4.0 + s, ped=7.0)
           for s, (c, t) in enumerate([(0.0, 0.0), (0.0004, 0.04), (0.0030, 0.06)])]  # fmt: skip
    new += [_row("2", 0.0, 3, 0.5, 0.5, status="failed")]  # not a finished run: not counted
    new += [_row("1", 0.0, 0, 0.5, 0.5)]  # another setting: not counted
    lines = grid_table([("old", old), ("new", new)], "2")
    assert lines[0] == (
        "| α_ped | median collisions | worst collisions | runs at or below 0.05 % collisions "
        "| median timeouts | worst timeouts | runs at or below 5 % timeouts "
        "| median AV / pedestrian time to goal [s] |"
    )
    assert lines[2:] == [
        "| 0: old | 0.300 % | 0.40 % | 0 of 2 | 20.00 % | 30.00 % | 0 of 2 | 5.00 / 6.00 |",
        "| 0: new | 0.040 % | 0.30 % | 2 of 3 | 4.00 % | 6.00 % | 2 of 3 | 5.00 / 7.00 |",
    ]


def test_setting_1_counts_runs_at_or_below_half_a_percent_of_timeouts_by_default():
    rows = [_row("1", 0.3, 0, 0.0005, 0.005), _row("1", 0.3, 1, 0.0006, 0.0052)]
    lines = grid_table([("s1", rows)], "1")
    assert "runs at or below 0.5 % timeouts" in lines[0]
    assert (
        lines[2]
        == "| 0.3: s1 | 0.055 % | 0.06 % | 1 of 2 | 0.51 % | 0.52 % | 1 of 2 | 5.00 / 6.00 |"
    )
    wider = grid_table([("s1", rows)], "1", collisions_at_most=0.001, timeouts_at_most=0.01)
    assert "runs at or below 0.1 % collisions" in wider[0] and "1 % timeouts" in wider[0]
    assert wider[2].split(" | ")[3] == "2 of 2" and wider[2].split(" | ")[6] == "2 of 2"
    with pytest.raises(ValueError, match="No noise level of setting 2"):
        grid_table([("s1", rows)], "2")


def test_the_command_prints_the_table_with_seeds_and_setting_chosen(tmp_path, capsys):
    two = _write(tmp_path / "two.csv", [_row("2", 0.2, 0, 0.0, 0.0), _row("2", 0.2, 3, 0.01, 0.0)])
    for seeds, median in (("1-3", "1.000 %"), ("1", "0.000 %"), ("4", "0.500 %")):
        assert main(["report", "--grid-table", f"a=b, c={two}", "--seeds", seeds]) == 0
        row = capsys.readouterr().out.splitlines()[2]
        assert row.startswith("| 0.2: a=b, c |") and row.split(" | ")[1] == median, seeds
    assert main(["report", "--grid-table", f"t={two}", "--timeouts-at-most", "0.5"]) == 0
    assert "runs at or below 0.5 % timeouts" in capsys.readouterr().out
    both = _write(tmp_path / "both.csv", [_row("1", 0.2, 0, 0.0, 0.0), _row("2", 0.2, 0, 0.0, 0.0)])
    assert main(["report", "--grid-table", f"t={both}"]) == 2  # which setting?
    assert "--setting" in capsys.readouterr().err
    assert main(["report", "--grid-table", f"t={both}", "--setting", "1"]) == 0
    assert "0.5 % timeouts" in capsys.readouterr().out
    assert main(["report"]) == 2 and "--grid-table" in capsys.readouterr().err
    assert main(["report", "--grid-table", str(two)]) == 2  # no label
    assert "LABEL=RESULTS.csv" in capsys.readouterr().err


#: The tables of docs/agents.md, by the command that prints each from the committed results.
DOCUMENTED_TABLES = {
    "setting 1": "highway-crosswalk report --setting 1"
    " --grid-table 'paper preset=results/setting-1-fleet/results.csv'"
    " --grid-table 'final policies=results/setting-1/final/results.csv'"
    " --grid-table 'validated average=results/setting-1/results.csv'",
    "setting 2": "highway-crosswalk report --setting 2"
    " --grid-table 'paper preset=results/setting-2-fleet/results.csv'"
    " --grid-table 'final policies=results/setting-2/final/results.csv'"
    " --grid-table 'validated average=results/setting-2/results.csv'",
    "setting 1, unseen seeds": "highway-crosswalk report"
    " --grid-table 'seeds 100-103=results/setting-1-unseen/results.csv'",
    "setting 2, unseen seeds": "highway-crosswalk report"
    " --grid-table 'seeds 100-103=results/setting-2-unseen/results.csv'",
}


@pytest.mark.parametrize("name", sorted(DOCUMENTED_TABLES))
def test_the_tables_in_the_guide_are_those_the_results_give(name, capsys, monkeypatch):
    """docs/agents.md shows each command and its table as printed from the committed results,
    so that a table left behind by new results fails here."""
    monkeypatch.chdir(ROOT)
    command = DOCUMENTED_TABLES[name]
    assert main(shlex.split(command)[1:]) == 0
    printed = capsys.readouterr().out.strip()
    guide = (ROOT / "docs" / "agents.md").read_text(encoding="utf-8")
    assert " ".join(command.split()) in " ".join(guide.replace("\\\n", " ").split()), (
        f"docs/agents.md lacks the command of the {name} table"
    )
    assert printed in guide, f"docs/agents.md lacks the {name} table as printed"
