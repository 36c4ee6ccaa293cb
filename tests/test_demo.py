"""The pretrained agents shipped in the package, and the demo that compares them with the rules."""

from __future__ import annotations

import json

import imageio.v3 as iio
import numpy as np
import pytest

from highway_crosswalk.agents.pretrained import (
    list_pretrained,
    load_pretrained,
    pretrained_info,
    pretrained_path,
)
from highway_crosswalk.cli import main

SHIPPED = ("setting-1_ped-0.0", "setting-1_ped-0.3", "setting-2_ped-0.0", "setting-2_ped-0.3")


def test_pretrained_agents_are_shipped():
    assert set(SHIPPED) <= set(list_pretrained())
    for name in SHIPPED:
        info = pretrained_info(name)
        setting = name.split("_")[0].split("-")[1]
        assert info["config"]["setting"] == setting
        assert info["config"]["ped_noise"] == float(name.split("-")[-1])
        assert info["eval"]["episodes"] > 0 and 0.0 <= info["eval"]["collision_rate"] <= 1.0
        assert (pretrained_path(name) / "av.zip").stat().st_size < 2_000_000  # small zips


def test_load_pretrained():
    av = load_pretrained("setting-2_ped-0.3", "av")
    pedestrian = load_pretrained("setting-2_ped-0.3", "pedestrian")
    obs = np.zeros((3, 10), dtype=np.float32)
    assert av.predict(obs, deterministic=True)[0].shape == (3,)
    assert set(pedestrian.predict(obs, deterministic=True)[0]) <= {0, 1}
    with pytest.raises(ValueError, match="no pedestrian model"):
        load_pretrained("setting-1_ped-0.0", "pedestrian")
    with pytest.raises(ValueError, match="available"):
        load_pretrained("setting-9")


def test_pretrained_evaluate_cli(capsys):
    assert (
        main(
            [
                "evaluate",
                "--pretrained",
                "setting-1_ped-0.0",
                "--ped-noise",
                "0",
                "--episodes",
                "30",
                "--json",
            ]
        )
        == 0
    )
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["setting"] == "1" and result["episodes"] == 30


def test_demo_writes_table_figure_and_video(tmp_path, capsys):
    out = tmp_path / "demo"
    args = ["--episodes", "20", "--video-episodes", "1", "--crossplay-episodes", "10"]
    assert main(["demo", *args, "--out", str(out)]) == 0
    stdout = capsys.readouterr().out
    assert "rules (setting X)" in stdout and "setting 2" in stdout
    rows = json.loads((out / "comparison.json").read_text())
    assert len(rows) == 6 and {r["ped_noise"] for r in rows} == {0.0, 0.3}
    assert all(r["episodes"] == 20 for r in rows)
    figure = iio.imread(out / "comparison.png")
    assert figure.std() > 1
    frames = iio.imread(out / "episode.mp4")
    assert len(frames) > 10 and frames[0].std() > 1
    for name in ("comparison.png", "episode.mp4", "comparison.json"):
        assert str(out / name) in stdout
    assert "cross-play worst cases" in stdout
    assert "setting-1_ped-0.3 at alpha_ped 0.3: avoidable collisions at most" in stdout
    assert (out / "crossplay" / "crossplay.csv").is_file()
