"""`report`: the reproduction page from sweep directories."""

from __future__ import annotations

import csv
import json

import pytest

from highway_crosswalk.experiments.report import write_report
from highway_crosswalk.experiments.results import summarise
from highway_crosswalk.experiments.specs import make_specs
from highway_crosswalk.experiments.sweep import run_sweep


@pytest.fixture(scope="module")
def two_sweeps(tmp_path_factory):
    first, second = tmp_path_factory.mktemp("x-low"), tmp_path_factory.mktemp("x-high")
    run_sweep(
        make_specs(["X"], [0.0, 0.1], 2, {"eval_episodes": 12}), first, workers=1, progress=False
    )
    run_sweep(make_specs(["X"], [0.4], 2, {"eval_episodes": 12}), second, workers=1, progress=False)
    return first, second


def test_report_tables_figures_and_commands(two_sweeps, tmp_path):
    page = write_report(two_sweeps, tmp_path / "reproduction.md")
    text = page.read_text()
    assert (
        "highway-crosswalk sweep --settings X --ped-noise 0 0.1 --seeds 2 --eval-episodes 12 "
        f"--out {two_sweeps[0].name}" in text
    )
    assert "--ped-noise 0.4 --seeds 2" in text
    rows = [line for line in text.splitlines() if line.startswith("| X |")]
    assert [row.split("|")[2].strip() for row in rows] == ["0", "0.1", "0.4"]
    for name in (
        "collision_rate_setting-X.png",
        "durations_setting-X.png",
        "collision_rate_settings.png",
    ):
        assert (tmp_path / "assets" / "reproduction" / name).is_file()
        assert f"(assets/reproduction/{name})" in text


def test_report_numbers_match_summary(two_sweeps, tmp_path):
    import csv

    with open(two_sweeps[0] / "results.csv", newline="") as file:
        rows = list(csv.DictReader(file))
    expected = {s["ped_noise"]: s for s in summarise(rows)}
    text = write_report([two_sweeps[0]], tmp_path / "page.md").read_text()
    for noise, entry in expected.items():
        line = next(li for li in text.splitlines() if li.startswith(f"| X | {noise:g} |"))
        av_cell = line.split("|")[6].strip()
        assert av_cell.startswith(f"{entry['av_duration_mean_median']:.2f} [")
        cells = [cell.strip() for cell in line.split("|")]
        assert cells[8] == " ".join(
            [
                f"{100 * entry['av_arrival_rate_median']:.2f}",
                f"[{100 * entry['av_arrival_rate_q10']:.2f},",
                f"{100 * entry['av_arrival_rate_q90']:.2f}]",
            ]
        )
        assert cells[9].startswith(f"{100 * entry['ped_arrival_rate_median']:.2f} [")


def test_report_of_an_earlier_summary_without_arrival_rates(two_sweeps, tmp_path):
    """Sweeps written before the arrival rates were metrics still make a page: n/a there."""
    import csv
    import shutil

    old = tmp_path / "old"
    shutil.copytree(two_sweeps[0], old)
    with open(old / "summary.csv", newline="") as file:
        rows = list(csv.DictReader(file))
    kept = [c for c in rows[0] if "arrival" not in c]
    with open(old / "summary.csv", "w", newline="") as file:
        writer = csv.DictWriter(file, fieldnames=kept, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    text = write_report([old], tmp_path / "page.md").read_text()
    line = next(li for li in text.splitlines() if li.startswith("| X | 0 |"))
    assert [cell.strip() for cell in line.split("|")][8:10] == ["n/a", "n/a"]


def test_report_rejects_overlapping_sweeps(two_sweeps, tmp_path):
    with pytest.raises(ValueError, match="in both"):
        write_report([two_sweeps[0], two_sweeps[0]], tmp_path / "page.md")


TINY = {
    "learning_starts": 20,
    "buffer_size": 200,
    "batch_size": 8,
    "random_episodes": 1,
    "epsilon_decay_end": 2,
    "net_arch": [8],
}


def test_report_of_a_trained_sweep_gives_its_fleets_time(tmp_path):
    sweep = tmp_path / "s1"
    options = {"episodes": 2, "eval_episodes": 4, "select": "final", **TINY}
    run_sweep(make_specs(["1"], [0.0], 2, options), sweep, workers=1, progress=False)
    with open(sweep / "results.csv", newline="") as file:
        assert all(float(row["train_seconds"]) > 0 for row in csv.DictReader(file))
    text = write_report([sweep], tmp_path / "page.md").read_text()
    command = next(line for line in text.splitlines() if line.startswith("- command:"))
    assert "--net-arch 8" in command and "--episodes 2" in command
    run_time = next(line for line in text.splitlines() if line.startswith("- run time:"))
    assert "wall time for the fleets" in run_time
    # each fleet run records its whole fleet's time: not added up
    rows = list(csv.DictReader(open(sweep / "results.csv", newline="")))
    for row in rows:
        row["wall_time"] = "5000.0"
    with open(sweep / "results.csv", "w", newline="") as file:
        writer = csv.DictWriter(file, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    text = write_report([sweep], tmp_path / "again.md").read_text()
    assert "wall times added up" not in text


def test_fleet_wall_time_is_the_union_of_the_fleets_intervals() -> None:
    from highway_crosswalk.experiments.report import fleet_wall_seconds

    rows = [
        {"train_seconds": "100", "trained_until": "1100"},  # fleet A: [1000, 1100]
        {"train_seconds": "100", "trained_until": "1090"},  # another run of fleet A, done earlier
        {"train_seconds": "50", "trained_until": "1080"},  # fleet B beside it: [1030, 1080]
        {"train_seconds": "40", "trained_until": "1240"},  # a later sweep call: [1200, 1240]
        {"train_seconds": "60", "trained_until": ""},  # recorded before trained_until existed
        {"train_seconds": "70", "trained_until": None},
    ]
    assert fleet_wall_seconds(rows) == 100 + 40 + 70
    assert (
        fleet_wall_seconds(
            [
                {"train_seconds": "10", "trained_until": "20"},
                {"train_seconds": "12", "trained_until": "25"},
            ]
        )
        == 15
    )


def test_report_figures_get_captions_of_their_own_setting(two_sweeps, tmp_path, monkeypatch):
    from highway_crosswalk.experiments import report

    captured = {}

    def plot_summary(rows, out_dir, note="", notes=None):
        captured.update(notes or {}, note=note)
        return []

    monkeypatch.setattr(report, "plot_summary", plot_summary)
    text = write_report(two_sweeps, tmp_path / "page.md").read_text()
    # both sweeps ran setting X alike: one caption, with the symbols in mathtext
    nbsp = "\u00a0"  # a symbol and its value stay on one line of the caption
    assert captured == {
        "X": f"2 seeds; 12 evaluation episodes per run; $\\alpha_\\mathrm{{AV}}${nbsp}={nbsp}0.05, "
        f"$\\eta${nbsp}={nbsp}0.5{nbsp}m",
        "note": "",
    }
    assert "alpha_AV = 0.05" in text  # the page's own text keeps plain names


@pytest.mark.parametrize(
    ("seeds", "options", "env_options"),
    [
        (range(8), {}, None),
        (range(100, 104), {"exploration_zeta": 2.0, "select": "validated-average"}, None),
        (range(2, 4), {"net_arch": [64, 64], "double_q": False, "gamma": 0.995}, None),
        (range(3), {"exploration_final_eps": 0.05}, {"pedestrian_stops": "sidewalk"}),
        (
            range(2),
            {"select": "final", "exploration_zeta": None, "learning_rate_drop": [9, 0.5]},
            None,
        ),
    ],
)
def test_the_reported_command_reruns_the_same_runs(seeds, options, env_options, monkeypatch):
    import shlex

    from highway_crosswalk.cli import main
    from highway_crosswalk.cli import sweep as sweep_cli
    from highway_crosswalk.experiments.report import sweep_command
    from highway_crosswalk.experiments.sweep import SweepOutcome

    given = {**options, **({"env_options": env_options} if env_options else {})}
    specs = make_specs(["1", "2"], [0.0, 0.5], list(seeds), given)
    runs = [s.to_dict() for s in specs]
    command = sweep_command(runs, "out")
    asked: list = []

    def fake_sweep(specs, out, **kwargs):
        asked.extend(specs)
        return SweepOutcome(records=[], executed=[], skipped=[])

    monkeypatch.setattr(sweep_cli, "run_sweep", fake_sweep)
    argv = shlex.split(command.split("#")[0])[1:]  # without the program's name
    assert main(argv) == 0
    assert [s.run_id for s in asked] == [s.run_id for s in specs]


def test_before_and_after_puts_each_level_beside_the_earlier_median(tmp_path):
    def sweep(name, episodes):
        out = tmp_path / name
        options = {"episodes": episodes, "eval_episodes": 16, "select": "final"}
        specs = make_specs(["1"], [0.0, 0.2], 2, options)
        run_sweep(specs, out, workers=1, progress=False)
        return out

    before, after = sweep("old-grid", 2), sweep("new-grid", 3)
    page = write_report([after], tmp_path / "page.md", before=[before])
    text = page.read_text()
    assert "## Before and after" in text and "`old-grid` (before)" in text
    rows = [r for r in text.split("## Before and after")[1].splitlines() if r.startswith("| 1 |")]
    assert len(rows) == 2
    pairs = zip(_summary(before), _summary(after), strict=True)
    for row, (old, new) in zip(rows, pairs, strict=True):
        cells = [c.strip() for c in row.split("|")[1:-1]]
        assert cells[2] == f"{new['ped_noise']:g}"
        expected = (
            f"{old['collision_rate_median'] * 100:.2f} → {new['collision_rate_median'] * 100:.2f}"
        )
        assert cells[3] == expected
        assert cells[4].split(" → ")[1] == f"{new['timeout_rate_median'] * 100:.2f}"
    assert "Before and after" not in write_report([after], tmp_path / "alone.md").read_text()


def _summary(sweep):
    from highway_crosswalk.experiments.plotting import read_summary

    return sorted(read_summary(sweep), key=lambda r: r["ped_noise"])


def test_report_takes_its_note_from_a_file(two_sweeps, tmp_path, capsys):
    from highway_crosswalk.cli import main

    note = tmp_path / "note.md"
    note.write_text("What was run, and why.\n\nA second paragraph.\n")
    page = tmp_path / "page.md"
    sweeps = [str(s) for s in two_sweeps]
    assert main(["report", *sweeps, "--out", str(page), "--note-file", str(note)]) == 0
    text = page.read_text()
    assert "What was run, and why.\n\nA second paragraph.\n\n## What was run" in text
    capsys.readouterr()
    missing = str(tmp_path / "missing.md")
    assert main(["report", *sweeps, "--out", str(page), "--note-file", missing]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "missing.md" in error[0]


def test_options_are_words_and_final_policies_are_named(two_sweeps, tmp_path, monkeypatch):
    """The table names each series' options in words; a directory of final policies (its
    sweep.json's ``final_policies_of``) is the runs with ``select=final``."""
    import shutil

    from highway_crosswalk.experiments import report

    grid, final = tmp_path / "grid", tmp_path / "grid" / "final"
    shutil.copytree(two_sweeps[0], grid)
    shutil.copytree(two_sweeps[0], final)
    for folder, options in ((grid, "eval_engine=vector select=validated-average"), (final, "")):
        with open(folder / "summary.csv", newline="") as file:
            rows = list(csv.DictReader(file))
        with open(folder / "summary.csv", "w", newline="") as file:
            writer = csv.DictWriter(file, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows({**row, "options": options} for row in rows)
    recorded = json.loads((final / "sweep.json").read_text())
    (final / "sweep.json").write_text(json.dumps({**recorded, "final_policies_of": "grid"}))
    drawn = []
    monkeypatch.setattr(report, "plot_summary", lambda rows, *a, **k: drawn.extend(rows) or [])
    text = write_report([grid, final], tmp_path / "page.md").read_text()
    shown = {line.split("|")[2].strip() for line in text.splitlines() if line.startswith("| X |")}
    assert shown == {"validated average, vector evaluation engine", "final policies"}
    assert {row["options"] for row in drawn} == {
        "eval_engine=vector select=validated-average",
        "select=final",
    }


def test_recorded_script_commands_are_shown_by_their_command_names():
    from highway_crosswalk.experiments.report import shown_command

    recorded = (
        "python tools/final_policies.py --sweep a; then python tools/merge_sweeps.py --out b a"
    )
    assert shown_command(recorded) == (
        "highway-crosswalk final-policies --sweep a; then highway-crosswalk merge-sweeps --out b a"
    )
    assert shown_command("highway-crosswalk sweep --out a") == "highway-crosswalk sweep --out a"
