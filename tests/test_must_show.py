"""tools/must_show.py: the agents issue's bounds, and the grid tables of docs/agents.md."""

from __future__ import annotations

import csv
import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

TOOL = Path(__file__).resolve().parents[1] / "tools" / "must_show.py"
_spec = importlib.util.spec_from_file_location("must_show", TOOL)
must_show = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(must_show)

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


def test_checks_name_the_worst_run_and_judge_each_bound():
    rows = [
        _row("2", 0.1, 0, 0.0004, 0.01),
        _row("2", 0.1, 1, 0.0012, 0.06),  # collides above 0.05 %, times out above 5 %
        _row("2", 0.1, 2, 0.0, 0.0),
        _row("2", 0.3, 0, 0.0010, 0.002),
    ]
    found = {bound: (given, met) for bound, given, met in must_show.checks(rows)}
    given, met = found["setting 2: every run at α_ped ≤ 0.1 collides ≤ 0.05 %"]
    assert not met and "seed 1" in given and "0.120 %" in given and "2 of 3 runs within" in given
    assert found["setting 2: median collisions at α_ped 0.1 ≤ 0.15 %"] == ("0.040 % (3 runs)", True)
    assert found["setting 2: median timeouts at α_ped 0.1 ≤ 1 %"] == ("1.000 % (3 runs)", True)
    assert found["setting 2: median collisions at α_ped 0.3 ≤ 0.15 %"][1] is True
    assert found["setting 2: every run times out ≤ 5 %"][1] is False
    assert not any(bound.startswith("setting 1") for bound in found)  # no setting-1 runs given


def test_level_table_rows_per_level_and_source_with_the_bounds_in_bold():
    old = [_row("2", 0.0, s, c, t) for s, (c, t) in enumerate([(0.002, 0.1), (0.004, 0.3)])]
    old += [_row("2", 0.4, 0, 0.01, 0.5)]  # a level the new grid lacks: left out
    new = [_row("2", 0.0, s, c, t, av=4.0 + s, ped=7.0)
           for s, (c, t) in enumerate([(0.0, 0.0), (0.0004, 0.04), (0.0030, 0.06)])]  # fmt: skip
    new += [_row("2", 0.0, 3, 0.5, 0.5, status="failed")]  # not an ok run: not counted
    lines = must_show.level_table([("old", old), ("new", new)], "2")
    assert (
        lines[0].startswith("| α_ped | median collisions |") and "runs ≤ 5 % timeouts" in lines[0]
    )
    assert lines[2:] == [
        "| 0: old | 0.300 % | 0.40 % | 0 of 2 | 20.00 % | 30.00 % | 0 of 2 | 5.00 / 6.00 |",
        "| 0: new | **0.040 %** | 0.30 % | 2 of 3 | 4.00 % | 6.00 % | 2 of 3 | 5.00 / 7.00 |",
    ]
    # Setting 1's bounds: a median collision bound only at 0.3 and 0.5, runs within 0.5 %.
    one = [_row("1", 0.3, 0, 0.0004, 0.004), _row("1", 0.2, 0, 0.0004, 0.004)]
    rows = must_show.level_table([("s1", one)], "1")
    assert "runs ≤ 0.5 % timeouts" in rows[0]
    assert (
        rows[2]
        == "| 0.2: s1 | 0.040 % | 0.04 % | 1 of 1 | 0.40 % | **0.40 %** | 1 of 1 | 5.00 / 6.00 |"
    )
    assert rows[3].startswith("| 0.3: s1 | **0.040 %** | 0.04 % |")


def test_cli_prints_the_table_and_refuses_a_call_without_sources(tmp_path):
    path = _write(tmp_path / "results.csv", [_row("2", 0.2, 0, 0.0, 0.0)])
    done = subprocess.run([sys.executable, str(TOOL), "--table", f"a=b, c={path}"],
                          capture_output=True, text=True, check=True)  # fmt: skip
    assert done.stdout.splitlines()[2].startswith("| 0.2: a=b, c | **0.000 %** |")
    refused = subprocess.run([sys.executable, str(TOOL)], capture_output=True, text=True)
    assert refused.returncode == 2 and "--results" in refused.stderr
    two = _write(tmp_path / "two.csv", [_row("2", 0.2, 0, 0.0, 0.0), _row("2", 0.2, 3, 0.01, 0.0)])
    for seeds, median in (("1-3", "1.000 %"), ("1", "0.000 %"), ("4", "0.500 %")):
        done = subprocess.run([sys.executable, str(TOOL), "--table", f"t={two}", "--seeds", seeds],
                              capture_output=True, text=True, check=True)  # fmt: skip
        assert done.stdout.splitlines()[2].split(" | ")[1].strip("*") == median, seeds
    bad = subprocess.run([sys.executable, str(TOOL), "--table", str(path)],
                         capture_output=True, text=True)  # fmt: skip
    assert bad.returncode == 2 and "LABEL=RESULTS.csv" in bad.stderr


#: The learning-rate drop's results at alpha_ped 0.2 (their path without the ending).
LR_DROP = "results/diagnosis/lr_drop_setting2_ped0.2"

#: The tables of docs/agents.md that this tool prints, by the arguments that print them.
DOCUMENTED_TABLES = {
    "the setting-2 grid": [
        "--setting", "2",
        "--table", "paper's defaults, final policies=results/setting-2-fleet/results.csv",
        "--table", "floor, final policies=results/setting-2/final/results.csv",
        "--table", "floor, validated-average=results/setting-2/results.csv",
    ],
    "the learning-rate drop": [
        "--setting", "2", "--seeds", "4",
        "--table", "constant rate, final policies=results/setting-2/final/results.csv",
        "--table", f"drop, final policies={LR_DROP}_final_results.csv",
        "--table", "constant rate, validated-average=results/setting-2/results.csv",
        "--table", f"drop, validated-average={LR_DROP}_results.csv",
    ],
    "the issue's bounds on the grid": [
        "--results", "results/setting-1/results.csv", "--results", "results/setting-2/results.csv",
        "--setting-x", "results/setting-x/results.csv",
    ],
    "the issue's bounds on the final policies": [
        "--results", "results/setting-1/final/results.csv",
        "--results", "results/setting-2/final/results.csv",
        "--setting-x", "results/setting-x/results.csv",
    ],
}  # fmt: skip


@pytest.mark.parametrize("name", sorted(DOCUMENTED_TABLES))
def test_the_tables_in_the_docs_are_those_the_results_give(name):
    """docs/agents.md shows these tables as this tool prints them from the committed results,
    so that a table left behind by new results fails here."""
    root = TOOL.parents[1]
    done = subprocess.run([sys.executable, str(TOOL), *DOCUMENTED_TABLES[name]], cwd=root,
                          capture_output=True, text=True, check=True)  # fmt: skip
    docs = (root / "docs" / "agents.md").read_text(encoding="utf-8")
    assert done.stdout.strip() in docs, f"docs/agents.md lacks {name}'s table as printed"
