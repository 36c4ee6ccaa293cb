"""`analyse`: one episode over time and the TTC at which pedestrians start to walk."""

from __future__ import annotations

import json
import subprocess
import sys

import matplotlib.image
import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.colors import to_rgba

from highway_crosswalk.common.colours import OKABE_ITO
from highway_crosswalk.common.rundir import read_run
from highway_crosswalk.envs.actions import AV_ACCELERATIONS
from highway_crosswalk.evaluation import analysis
from highway_crosswalk.evaluation.analysis import (
    PALETTE,
    TTC_MAX,
    analyse_run,
    chicken_statistics,
    episode_figure,
    ttc_bins,
    walk_ttc_figure,
)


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


# ----------------------------------------------------------------- the figures


def _trace(steps: int = 30) -> dict:
    """A synthetic traced episode: every AV action once, the pedestrian walking halfway."""
    time = np.arange(steps + 1) * 0.1
    actions = np.resize(AV_ACCELERATIONS, steps + 1).astype(float)
    actions[0] = np.nan
    walk = (np.arange(steps + 1) > steps // 2).astype(float)
    walk[0] = np.nan
    return {
        "time": time,
        "av_speed": np.linspace(13.9, 8.0, steps + 1),
        "av_acceleration": actions,
        "ttc": np.linspace(4.0, -1.0, steps + 1),
        "pedestrian_action": walk,
        "side": "left",
        "collision": False,
    }


def _overlapping_labels(ax) -> list[tuple[str, str]]:
    """Pairs of the axis's y tick labels whose drawn boxes overlap."""
    renderer = ax.figure.canvas.get_renderer()
    labels = [t for t in ax.get_yticklabels() if t.get_text() and t.get_visible()]
    boxes = [(t.get_text(), t.get_window_extent(renderer)) for t in labels]
    return [
        (a, b)
        for i, (a, box_a) in enumerate(boxes)
        for b, box_b in boxes[i + 1 :]
        if box_a.overlaps(box_b)
    ]


def test_episode_figure_tick_labels_do_not_collide_and_colours_are_okabe_ito():
    fig = episode_figure(_trace(), r"setting 1, $\alpha_\mathrm{ped}$ = 0.1")
    fig.canvas.draw()
    for ax in fig.axes:
        assert not _overlapping_labels(ax), ax.get_ylabel()
    action_axis = fig.axes[1]
    assert [t.get_text() for t in action_axis.get_yticklabels()] == [
        "\N{MINUS SIGN}9.8", "\N{MINUS SIGN}5.8", "\N{MINUS SIGN}3.8", "0", "+1", "+3"
    ]  # fmt: skip
    # each action is drawn at its own row
    levels = action_axis.lines[0].get_ydata()
    assert set(levels[np.isfinite(levels)]) == set(range(len(AV_ACCELERATIONS)))
    palette = set(OKABE_ITO.values())
    assert {ax.lines[0].get_color() for ax in fig.axes} <= palette
    plt.close(fig)


def _legend_texts(ax) -> str:
    return " ".join(t.get_text() for t in ax.get_legend().get_texts())


def test_ttc_histogram_axis_fits_the_data():
    rng = np.random.default_rng(0)
    walk_ttc = np.concatenate([rng.uniform(0.5, 5.0, 300), [np.nan] * 10])
    sides = np.array(["left", "right"] * 155)
    fig = walk_ttc_figure(walk_ttc, sides, chicken_statistics(walk_ttc, sides), "title")
    (ax,) = fig.axes
    low, high = ax.get_xlim()
    assert -1.0 <= low <= 0.0 and 5.0 <= high <= 6.0  # not -10 .. 10: the data and 0 .. 3 s
    assert not [line for line in ax.lines if line.get_linestyle() == "--"]  # no clip reached
    legend = _legend_texts(ax)
    assert r"$0 \leq \mathrm{TTC} < 3$ s" in legend and "<=" not in legend
    # one outlined, translucent histogram per side, in Okabe-Ito blue and orange
    outlines = {to_rgba(p.get_edgecolor()[:3]) for p in ax.patches if p.get_fill()}
    assert {to_rgba(PALETTE["left"]), to_rgba(PALETTE["right"])} <= outlines
    assert {PALETTE["left"], PALETTE["right"]} <= set(OKABE_ITO.values())
    assert all(p.get_facecolor()[3] < 0.5 for p in ax.patches if p.get_label().startswith("start"))
    plt.close(fig)
    edges = ttc_bins(walk_ttc)
    assert (
        edges[0] == 0.0 and edges[-1] >= np.nanmax(walk_ttc) and np.allclose(np.diff(edges), 0.25)
    )


def test_ttc_histogram_marks_the_clip_where_crossings_reach_it():
    walk_ttc = np.array([-0.4, 1.5, 3.5, 4.0, TTC_MAX, TTC_MAX])
    sides = np.array(["left", "right", "left", "right", "left", "right"])
    fig = walk_ttc_figure(walk_ttc, sides, chicken_statistics(walk_ttc, sides), "title")
    (ax,) = fig.axes
    clips = [line.get_xdata()[0] for line in ax.lines if line.get_linestyle() == "--"]
    assert clips == [TTC_MAX]
    assert any("clipped at +10 s" in t.get_text() for t in ax.texts)
    low, high = ax.get_xlim()
    assert -1.0 <= low < -0.4 and TTC_MAX < high <= TTC_MAX + 1
    plt.close(fig)
    empty = np.full(4, np.nan)
    fig = walk_ttc_figure(empty, sides[:4], chicken_statistics(empty, sides[:4]), "title")
    assert any("no pedestrian" in t.get_text() for t in fig.axes[0].texts)
    plt.close(fig)


def test_analyse_writes_the_symbols_and_fits_the_axis_to_its_data(tiny_run, monkeypatch):
    figures, data = {}, {}
    drawn = analysis.walk_ttc_figure

    def keep(fig, stem):
        figures[stem.name] = fig
        return []

    def recorded(walk_ttc, *args):
        data["walk_ttc"] = walk_ttc
        return drawn(walk_ttc, *args)

    monkeypatch.setattr(analysis, "_save", keep)
    monkeypatch.setattr(analysis, "walk_ttc_figure", recorded)
    analyse_run(tiny_run, episodes=20, progress=False, out=tiny_run / "symbols")
    episode, histogram = figures["episode"], figures["ttc_at_walk"].axes[0]
    for title in (episode._suptitle.get_text(), histogram.get_title()):
        assert r"$\alpha_\mathrm{ped}$ = 0.1" in title and r"$\alpha_\mathrm{AV}$" in title
        assert "alpha_ped" not in title
    walk_ttc = data["walk_ttc"][np.isfinite(data["walk_ttc"])]
    edges = ttc_bins(data["walk_ttc"])
    low, high = histogram.get_xlim()
    width = edges[1] - edges[0]
    assert low == pytest.approx(edges[0] - width) and high == pytest.approx(edges[-1] + width)
    assert np.all((walk_ttc >= low) & (walk_ttc <= high))
    assert low >= min(0.0, *walk_ttc) - 2 * width and high <= max(3.0, *walk_ttc) + 2 * width
    for fig in figures.values():
        plt.close(fig)
