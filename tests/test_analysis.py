"""`analyse`: one episode over time and the TTC at which pedestrians start to walk."""

from __future__ import annotations

import json
import subprocess
import sys

import matplotlib.image
import numpy as np
import pytest

from highway_crosswalk.common.rundir import read_run
from highway_crosswalk.evaluation.analysis import analyse_run, chicken_statistics


def test_chicken_statistics_by_hand():
    walk_ttc = np.array([4.0, 2.0, -0.3, np.nan, 1.0, 3.0])
    sides = np.array(["left", "left", "right", "right", "right", "left"])
    stats = chicken_statistics(walk_ttc, sides)
    assert stats["all"] == {
        "crossings": 5,
        "chicken_index": pytest.approx(2 / 5),
        "ttc_at_walk_median": 2.0,
    }
    assert stats["left"]["chicken_index"] == pytest.approx(1 / 3)
    assert stats["right"]["crossings"] == 2 and stats["right"]["chicken_index"] == pytest.approx(
        1 / 2
    )


def test_read_run_errors(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        read_run(tmp_path / "nope")
    with pytest.raises(ValueError, match="not a run directory"):
        read_run(tmp_path)
    (tmp_path / "config.json").write_text(
        json.dumps({"setting": "1", "ped_noise": 0.0, "av_noise": 0.05, "seed": 0})
    )
    with pytest.raises(ValueError, match="av.zip"):
        read_run(tmp_path)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    from highway_crosswalk.training.single import train

    out = tmp_path_factory.mktemp("run")
    train(
        "1",
        ped_noise=0.1,
        seed=0,
        episodes=3,
        out=out,
        progress=False,
        eval_episodes=0,
        tensorboard=False,
        select="final",
    )
    return out


def _not_blank(path):
    image = matplotlib.image.imread(path)
    return image.std() > 0.01


def test_analyse_tiny_trained_run(tiny_run):
    summary = analyse_run(tiny_run, episodes=40, progress=False)
    analysis = tiny_run / "analysis"
    for name in (
        "episode.png",
        "episode.svg",
        "ttc_at_walk.png",
        "ttc_at_walk.svg",
        "analysis.json",
    ):
        assert (analysis / name).is_file()
    assert _not_blank(analysis / "episode.png") and _not_blank(analysis / "ttc_at_walk.png")
    assert summary["setting"] == "1" and summary["evaluation"]["episodes"] == 40
    crossings = summary["crossings"]
    assert (
        crossings["all"]["crossings"]
        == crossings["left"]["crossings"] + crossings["right"]["crossings"]
    )
    assert json.loads((analysis / "analysis.json").read_text())["crossings"] == crossings


@pytest.mark.slow
def test_analyse_cli(tiny_run, tmp_path):
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "highway_crosswalk.cli",
            "analyse",
            str(tiny_run),
            "--episodes",
            "20",
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 0, out.stderr
    assert "crossings" in out.stdout and (tmp_path / "episode.png").is_file()
    bad = subprocess.run(
        [sys.executable, "-m", "highway_crosswalk.cli", "analyse", str(tmp_path / "missing")],
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2 and "does not exist" in bad.stderr
