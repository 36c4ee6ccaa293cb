"""The figures: Wilson intervals, symlog rate axes, zero labels, timeout panels, captions."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.colors import to_rgba

from highway_crosswalk.common.colours import OKABE_ITO
from highway_crosswalk.evaluation.evaluator import EvaluationResult
from highway_crosswalk.experiments.demo import DemoEntry, _pairs, comparison_figure
from highway_crosswalk.experiments.plotting import (
    AGENT_COLOURS,
    SETTING_COLOURS,
    collision_figure,
    durations_figure,
    label_zero_bars,
    options_words,
    set_rate_scale,
    settings_figure,
    wilson_interval,
)

ALPHA = r"$\alpha_\mathrm{ped}$"


def test_wilson_interval_known_values():
    low, high = wilson_interval(0, 2000)
    assert low == 0.0 and high == pytest.approx(0.001917, abs=2e-6)
    low, high = wilson_interval(50, 100)
    assert 0.5 - low == pytest.approx(high - 0.5)
    assert (low, high) == pytest.approx((0.4038, 0.5962), abs=1e-4)
    assert wilson_interval(10, 100) == pytest.approx((0.0552, 0.1744), abs=1e-4)
    assert wilson_interval(2000, 2000)[1] == 1.0
    assert wilson_interval(0, 2000, confidence=0.99)[1] > wilson_interval(0, 2000)[1]
    with pytest.raises(ValueError):
        wilson_interval(3, 2)
    with pytest.raises(ValueError):
        wilson_interval(0, 0)


@pytest.mark.parametrize(
    ("successes", "trials", "confidence"),
    [(0, 2000, 0.95), (2000, 2000, 0.95), (0, 1, 0.9), (1, 1, 0.99), (3, 7, 0.95), (9, 2000, 0.5)],
)
def test_wilson_interval_is_scipys(successes, trials, confidence):
    from scipy.stats import binomtest

    expected = binomtest(successes, trials).proportion_ci(
        confidence_level=confidence, method="wilson"
    )
    low, high = wilson_interval(successes, trials, confidence)
    assert (low, high) == (float(expected.low), float(expected.high))
    assert type(low) is float and type(high) is float
    assert 0.0 <= low < high <= 1.0
    if successes == 0:
        assert low == 0.0  # exactly: the interval's end at no event
    if successes == trials:
        assert high == 1.0
    with pytest.raises(ValueError):
        wilson_interval(successes, trials, confidence=1.5)


def test_rate_axis_is_symlog_only_where_values_span_decades():
    fig, (wide, narrow, zeros) = plt.subplots(1, 3)
    threshold = set_rate_scale(wide, [0.0, 0.03, 0.2, 14.0])
    assert wide.get_yscale() == "symlog" and threshold == pytest.approx(0.01)
    assert wide.get_ylim()[0] <= 0 and wide.get_ylim()[1] > 14  # 0 and the top both show
    assert set_rate_scale(narrow, [0.2, 0.5, 1.1]) is None and narrow.get_yscale() == "linear"
    assert set_rate_scale(zeros, [0.0, 0.0, np.nan]) is None and zeros.get_ylim()[1] > 0
    # an interval's upper end is reached but does not choose the scale
    assert set_rate_scale(narrow, [0.0, 0.4, 3.25], extent=[0.19, 0.6, 4.0]) is None
    assert narrow.get_ylim()[1] > 4.0
    plt.close(fig)


def test_zero_bar_gets_a_zero_label():
    fig, ax = plt.subplots()
    ax.bar([0, 1, 2], [0.0, 0.5, 0.0])
    labels = label_zero_bars(ax, [0, 1, 2], [0.0, 0.5, 0.0], whiskers=[0.0, 0.7, 0.3])
    assert [t.get_text() for t in labels] == ["0", "0"]
    assert [t.xy for t in labels] == [(0, 0), (2, 0)]
    assert labels[0].get_ha() == "center" and labels[1].get_ha() == "left"  # beside its whisker
    plt.close(fig)


def _row(setting, noise, collision, timeout=0.0, spread=0.0, av=5.0, ped=6.5):
    row = {"setting": setting, "options": "", "av_noise": 0.05, "ped_noise": noise, "runs": 8}
    for metric, value in (
        ("collision_rate", collision),
        ("timeout_rate", timeout),
        ("av_duration_mean", av),
        ("ped_duration_mean", ped),
    ):
        row |= {
            f"{metric}_median": value,
            f"{metric}_q10": 0.0 if metric.endswith("rate") else value - 0.2,
            f"{metric}_q90": value + spread if metric.endswith("rate") else value + 0.2,
        }
    return row


# Setting 1 with one wide whisker (0.14) over rates under 1 %, setting X with zero rates.
ROWS = [
    _row("1", 0.0, 0.0, 0.0005, 0.0005),
    _row("1", 0.1, 0.0019, 0.018, 0.14),
    _row("1", 0.2, 0.0003, 0.0001, 0.014),
    _row("X", 0.0, 0.0),
    _row("X", 0.1, 0.0),
    _row("X", 0.2, 0.0045),
]


def _texts(fig):
    """The figure's texts (title, caption) and its panels', each with line breaks as spaces."""
    texts = [*fig.texts, *(t for ax in fig.axes for t in ax.texts)]
    return [" ".join(t.get_text().split()) for t in texts]


def test_settings_figure_log_axis_zero_labels_timeout_panel_and_symbols():
    fig = settings_figure(ROWS, {"1": "Run note one", "X": "Run note X"})
    collisions, timeouts = fig.axes
    assert collisions.get_yscale() == "symlog"
    assert "collision" in collisions.get_ylabel() and "timeout" in timeouts.get_ylabel()
    assert "0" in [t.get_text() for t in collisions.texts]  # setting X's zero bars
    assert ALPHA in timeouts.get_xlabel()
    caption = " ".join(_texts(fig))
    assert "Run note one" in caption and "Run note X" in caption and "Symlog" in caption
    plt.close(fig)


def test_settings_are_told_apart_by_okabe_ito_colours():
    palette = set(OKABE_ITO.values())
    assert set(SETTING_COLOURS.values()) <= palette and len(set(SETTING_COLOURS.values())) == 3
    assert set(AGENT_COLOURS.values()) <= palette
    fig = settings_figure(ROWS)
    faces = {patch.get_facecolor() for ax in fig.axes for patch in ax.patches}
    wanted = {to_rgba(SETTING_COLOURS[setting]) for setting in {r["setting"] for r in ROWS}}
    assert wanted <= faces
    assert not faces & {to_rgba("#d62728"), to_rgba("#2ca02c")}  # no red and green pair
    plt.close(fig)


def test_per_setting_figures_have_their_own_caption_and_a_timeout_panel():
    fig = collision_figure(ROWS, "1", note="Only setting one")
    collisions, timeouts = fig.axes
    assert collisions.get_yscale() == "symlog"
    assert timeouts.get_ylabel() == "timeout rate [%]"
    assert all(ALPHA in ax.get_xlabel() for ax in fig.axes)
    caption = " ".join(_texts(fig))
    assert "Only setting one" in caption and "10 % to 90 % quantiles over seeds" in caption
    plt.close(fig)
    fig = collision_figure(ROWS, "X", note="Only setting X")
    assert "no timeouts in any run" in _texts(fig) and "Only setting one" not in _texts(fig)
    plt.close(fig)


def test_durations_have_one_colour_per_agent():
    fig = durations_figure(ROWS, "1")
    (ax,) = fig.axes
    colours = [line.get_color() for line in ax.lines]
    assert colours == [AGENT_COLOURS["AV"], AGENT_COLOURS["pedestrian"]]
    assert len(set(colours)) == 2 and ALPHA in ax.get_xlabel()
    plt.close(fig)


@pytest.mark.parametrize(
    ("options", "words"),
    [
        ("", "defaults"),
        (
            "env_engine=vector eval_engine=vector exploration_final_eps=0.05 "
            "exploration_zeta=2.0 select=validated-average",
            "validated average, ε floor 0.05, random actions held (μ = 2), vector engines",
        ),
        ("select=final", "final policies"),
        ("eval_engine=vector select=best", "best validation, vector evaluation engine"),
        ("env_engine=vector select=average", "weight average, vector training engine"),
        ("gamma=0.995 n_steps=5", "γ = 0.995, 5-step returns"),
        ("double_q=False dueling=True exploration_zeta=None",
         "no double Q, random actions per decision"),
        ("learning_rate_drop=(6000, 0.1) turns=1000",
         "step size × 0.1 from episode 6000, learners in turns of 1000 episodes"),
        ("env_options=(('pedestrian_stops', 'sidewalk'),) target_update_interval=500",
         "env: pedestrian stops sidewalk, target update interval 500"),
        ("env_options={'exploring_starts': 0.25, 'exploring_positions': 'uniform'}",
         "env: exploring starts 0.25, exploring positions uniform"),
        ("opponents=train-v1 ped_noise_mix=[0.0, 0.1, 0.3, 0.5]",
         "trained against population train-v1, pedestrian noise drawn from 0, 0.1, 0.3, 0.5"),
        ("episodes=12000 eval_episodes=2000 net_arch=[64, 64]",
         "12,000 training episodes, 2,000 evaluation episodes, hidden layers 64 × 64"),
        ("learning_rate_drop=None turns=None", "defaults"),
    ],
)  # fmt: skip
def test_options_read_as_words(options, words):
    assert options_words(options) == words
    assert "=" not in words.replace(" = ", "") and "_" not in words  # no raw key=value


def test_a_series_with_options_is_named_in_words():
    rows = [{**r, "options": "eval_engine=vector select=validated-average"} for r in ROWS]
    for fig in (collision_figure(rows, "1", rows[0]["options"]), settings_figure(rows)):
        texts = " ".join(_texts(fig)) + " ".join(t.get_text() for t in fig.legends[0].get_texts())
        assert "validated average, vector evaluation engine" in texts
        assert "select=" not in texts and "eval_engine" not in texts
        plt.close(fig)


def _result(setting, noise, collisions, timeouts, episodes=2000):
    durations = np.full(episodes, 5.0)
    durations[: collisions + timeouts] = np.nan
    return EvaluationResult(
        setting=setting, av_noise=0.05, ped_noise=noise, seed=0, collision_margin=0.5,
        episodes=episodes, collisions=collisions, timeouts=timeouts,
        av_arrivals=episodes - collisions - timeouts, ped_arrivals=episodes - collisions,
        av_duration_mean=5.0, ped_duration_mean=6.0, av_durations=durations,
        ped_durations=durations + 1, collided=np.zeros(episodes, bool),
        timed_out=np.zeros(episodes, bool), walk_ttc=np.full(episodes, np.nan),
        sides=np.array(["left"] * episodes),
    )  # fmt: skip


def test_demo_figure_wilson_intervals_timeouts_and_zero_labels():
    counts = {"X": (0, 0), "1": (2, 4), "2": (9, 500)}  # setting 2 times out in a quarter
    entries = [
        DemoEntry(label, setting, noise, name, _result(setting, noise, *counts[setting]))
        for noise in (0.0, 0.3)
        for label, setting, name in _pairs(noise)
    ]
    fig = comparison_figure(entries)
    collisions, timeouts, av, ped = fig.axes
    assert timeouts.get_ylabel() == "timeout rate [%]"
    # collision rates within a decade (0.1-0.45 %): linear; timeout rates 0.2-25 %: symlog
    assert collisions.get_yscale() == "linear" and timeouts.get_yscale() == "symlog"
    assert [t.get_text() for t in collisions.texts] == ["0", "0"]  # the rules never collide
    assert all(ALPHA in label.get_text() for label in ped.get_xticklabels())
    # the rules' zero bar carries a Wilson whisker up to 0.19 %
    tops = [seg[:, 1].max() for c in collisions.collections for seg in c.get_segments()]
    assert max(tops) > 100 * wilson_interval(9, 2000)[0]
    assert any(t == pytest.approx(100 * wilson_interval(0, 2000)[1]) for t in tops)
    assert "Wilson" in " ".join(_texts(fig))
    plt.close(fig)
