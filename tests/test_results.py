"""What the package's published results guarantee: floors on the committed grids in results/.

Each test states a property of the trained grids (settings 1 and 2, six alpha_ped levels,
8 seeds, 8,000 training episodes, 10,000 evaluation episodes per run, eta = 0.5 m) that the
committed results hold. New results that fall below one fail here, so that the docs, which
quote these numbers, are revisited with them. The floors are the paper's aims where the
results reach them, and the results' own values where they do not (noted beside each).
"""

from __future__ import annotations

import statistics
from pathlib import Path

import pytest

from highway_crosswalk.experiments.report import read_results

RESULTS = Path(__file__).resolve().parents[1] / "results"


def _runs(folder: str, setting: str) -> dict[float, list[dict[str, str]]]:
    """The finished runs of ``results/<folder>/results.csv`` of one setting, by alpha_ped."""
    by_level: dict[float, list[dict[str, str]]] = {}
    for row in read_results(RESULTS / folder / "results.csv"):
        if row["setting"] == setting:
            by_level.setdefault(float(row["ped_noise"]), []).append(row)
    return by_level


def _rates(runs, key: str) -> list[float]:
    return [float(r[key]) for r in runs]


def _median(runs, key: str) -> float:
    return statistics.median(_rates(runs, key))


@pytest.fixture(scope="module")
def setting_x() -> dict[float, list[dict[str, str]]]:
    return _runs("setting-x", "X")


@pytest.mark.parametrize("folder", ["setting-1", "setting-2"])
def test_the_grids_are_whole(folder):
    setting = folder[-1]
    by_level = _runs(folder, setting)
    assert sorted(by_level) == [0.0, 0.1, 0.2, 0.3, 0.4, 0.5]
    for runs in by_level.values():
        assert sorted(int(r["seed"]) for r in runs) == list(range(8))
        assert {r["episodes"] for r in runs} == {"8000"}
        assert {r["eval_episodes_run"] for r in runs} == {"10000"}


def test_setting_1_runs_at_low_noise_collide_in_at_most_0_05_percent():
    by_level = _runs("setting-1", "1")
    low = [r for level in (0.0, 0.1) for r in by_level[level]]
    assert max(_rates(low, "collision_rate")) <= 0.0005


def test_setting_1_medians():
    by_level = _runs("setting-1", "1")
    assert _median(by_level[0.3], "collision_rate") <= 0.0005
    assert _median(by_level[0.0], "av_duration_mean") <= 4.8  # the AV's time to goal [s]
    for runs in by_level.values():
        assert _median(runs, "timeout_rate") <= 0.005


def test_setting_1_timeouts():
    runs = [r for level in _runs("setting-1", "1").values() for r in level]
    timeouts = _rates(runs, "timeout_rate")
    # the paper's aim is 0.5 % for every run; 46 of the 48 are, the worst at 1.34 %
    assert sum(t <= 0.005 for t in timeouts) >= 46
    assert max(timeouts) <= 0.015


def test_setting_2_medians_at_every_level():
    for level, runs in _runs("setting-2", "2").items():
        assert _median(runs, "timeout_rate") <= 0.01, level
        # 0.15 % at five of the six levels; alpha_ped 0.2 has 0.225 %
        assert _median(runs, "collision_rate") <= (0.0025 if level == 0.2 else 0.0015), level


def test_setting_2_runs():
    by_level = _runs("setting-2", "2")
    every = [r for runs in by_level.values() for r in runs]
    assert max(_rates(every, "timeout_rate")) <= 0.05
    low = [r for level in (0.0, 0.1) for r in by_level[level]]
    # the paper's aim is every run at 0.05 % or less; 11 of the 16 are
    assert sum(c <= 0.0005 for c in _rates(low, "collision_rate")) >= 11


@pytest.mark.parametrize("folder", ["setting-1", "setting-2"])
def test_the_learned_agents_collide_less_than_the_rules_at_the_highest_noise(folder, setting_x):
    runs = _runs(folder, folder[-1])[0.5]
    assert _median(runs, "collision_rate") < _median(setting_x[0.5], "collision_rate")


@pytest.mark.parametrize("folder", ["setting-1", "setting-2"])
def test_the_selected_models_time_out_less_than_the_final_policies(folder):
    """The validated average against the same runs' models after their last episode: the
    worst run of every level times out less often."""
    setting = folder[-1]
    selected, final = _runs(folder, setting), _runs(f"{folder}/final", setting)
    assert sorted(selected) == sorted(final)
    for level in selected:
        assert max(_rates(selected[level], "timeout_rate")) < max(
            _rates(final[level], "timeout_rate")
        ), level


def test_setting_1_on_unseen_seeds():
    runs = _runs("setting-1-unseen", "1")[0.1]
    assert sorted(int(r["seed"]) for r in runs) == [100, 101, 102, 103]
    assert max(_rates(runs, "collision_rate")) <= 0.0005
    assert max(_rates(runs, "timeout_rate")) <= 0.005
