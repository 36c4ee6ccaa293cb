"""The cross-play scorecard: the matrix, its files, its worst cases, its figure and its command."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from highway_crosswalk.cli import main
from highway_crosswalk.envs.rules import AVBestResponse, PedestrianTTCRule
from highway_crosswalk.evaluation.crossplay import (
    CrossplayResult,
    crossplay,
    markdown_table,
    plot_heatmap,
    trained_level,
)
from highway_crosswalk.evaluation.evaluator import evaluate


@pytest.fixture(scope="module")
def small() -> CrossplayResult:
    return crossplay(
        ["rules"], ["ttc-3s", "walk-at-once", "hesitant"], [0.0, 0.1], episodes=400,
        seed=2, progress=False,
    )  # fmt: skip


def test_each_cell_is_the_evaluation_of_its_pair(small: CrossplayResult) -> None:
    assert small.avs == ["rules"]
    assert small.pedestrians == ["ttc-3s", "walk-at-once", "hesitant"]
    assert len(small.cells) == 6
    direct = evaluate(
        "2", 0.1, episodes=400, seed=2, av_model=AVBestResponse(),
        ped_model=PedestrianTTCRule(), progress=False, engine="vector",
    )  # fmt: skip
    cell = small.cell("rules", "ttc-3s", 0.1)
    assert (cell.collisions, cell.avoidable_collisions, cell.av_timeouts) == (
        direct.collisions, direct.avoidable_collisions, direct.av_timeouts,
    )  # fmt: skip
    assert cell.av_time_mean == direct.av_duration_mean
    # the best response does not wait for a pedestrian standing in its lane
    assert small.cell("rules", "hesitant", 0.1).avoidable_collisions > 0


def test_a_crossplay_repeats_from_its_seed(small: CrossplayResult) -> None:
    again = crossplay(
        ["rules"], ["ttc-3s", "walk-at-once", "hesitant"], [0.0, 0.1], episodes=400,
        seed=2, progress=False,
    )  # fmt: skip
    assert again.cells == small.cells


def test_worst_cases_and_tables(small: CrossplayResult) -> None:
    worst = {w["ped_noise"]: w for w in small.worst_cases()}
    cells = [c for c in small.cells if c.ped_noise == 0.1]
    assert worst[0.1]["worst_avoidable_rate"] == max(c.avoidable_rate for c in cells)
    lines = small.worst_case_lines()
    assert len(lines) == 2 and lines[1].startswith("rules at alpha_ped 0.1: avoidable")
    table = markdown_table(small, 0.1)
    assert table.splitlines()[0] == "| AV \\ pedestrian | ttc-3s | walk-at-once | hesitant |"
    assert table.splitlines()[2].startswith("| rules | ")


def test_files_round_trip_and_the_heatmap_is_drawn(small: CrossplayResult, tmp_path) -> None:
    paths = small.save(tmp_path)
    assert CrossplayResult.load(tmp_path).cells == small.cells
    rows = paths["csv"].read_text().splitlines()
    assert len(rows) == 7 and rows[0].startswith("av,pedestrian,ped_noise,episodes")
    assert json.loads(paths["json"].read_text())["population"] == "custom"
    figure = plot_heatmap(small, tmp_path / "heat.png")
    pixels = np.asarray(Image.open(figure).convert("L"))
    assert pixels.std() > 10  # not blank
    assert (tmp_path / "heat.svg").is_file()


def test_own_level_evaluates_a_trained_av_at_its_level_only() -> None:
    assert trained_level("setting-1_ped-0.3") == 0.3
    assert trained_level("runs/setting-1_ped-0.10_av-0.05_seed-0") == 0.1
    assert trained_level("rules") is None
    result = crossplay(
        ["rules", "setting-1_ped-0.1"], ["ttc-2s"], [0.0, 0.1], episodes=50,
        progress=False, own_level=True,
    )  # fmt: skip
    pairs = {(c.av, c.ped_noise) for c in result.cells}
    assert pairs == {("rules", 0.0), ("rules", 0.1), ("setting-1_ped-0.1", 0.1)}


def test_the_command_writes_the_scorecard(tmp_path, capsys) -> None:
    code = main([
        "crossplay", "--avs", "rules", "--pedestrians", "ttc-3s", "random-start",
        "--ped-noise", "0.1", "--episodes", "200", "--out", str(tmp_path), "--no-progress",
    ])  # fmt: skip
    assert code == 0
    out = capsys.readouterr().out
    assert "rules at alpha_ped 0.1: avoidable collisions at most" in out
    for name in ("crossplay.csv", "crossplay.json", "worst_cases.txt", "avoidable.png",
                 "av_timeouts.png"):  # fmt: skip
        assert (tmp_path / name).is_file(), name
    assert main(["crossplay", "--avs", "nobody", "--out", str(tmp_path)]) == 2
    assert "Unknown av 'nobody'" in capsys.readouterr().err


def test_cells_do_not_depend_on_the_number_of_workers(small: CrossplayResult) -> None:
    spread = crossplay(
        ["rules", "setting-1_ped-0.1"], ["ttc-3s", "walk-at-once", "hesitant"], [0.0, 0.1],
        episodes=400, seed=2, progress=False, workers=2,
    )  # fmt: skip
    assert [c for c in spread.cells if c.av == "rules"] == small.cells
    alone = crossplay(["setting-1_ped-0.1"], ["hesitant"], [0.1], episodes=400, seed=2,
                      progress=False)  # fmt: skip
    assert spread.cell("setting-1_ped-0.1", "hesitant", 0.1) == alone.cells[0]
    with pytest.raises(ValueError, match="workers must be a positive integer"):
        crossplay(["rules"], ["ttc-3s"], workers=0)


def test_the_docs_show_the_committed_scorecard() -> None:
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    scorecard = (root / "results" / "crossplay" / "scorecard.md").read_text(encoding="utf-8")
    page = (root / "docs" / "robustness.md").read_text(encoding="utf-8")
    assert scorecard.strip() in page  # regenerated by the command the page gives
    committed = CrossplayResult.load(root / "results" / "crossplay")
    assert committed.population == "v1" and committed.cells[0].episodes == 10_000
    assert {"rules", "robust_ped-0.1", "setting-1_ped-0.1"} <= set(committed.avs)
