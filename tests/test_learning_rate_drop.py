"""``learning_rate_drop``: a step decay of Adam's step size, counted in episodes, alike in
CrosswalkDQN (the reference loop of tests/reference_loop.py) and the fleet."""

from __future__ import annotations

import argparse

import pytest
from fleet_helpers import TINY, assert_logs_match, read_log, setting2_fleet
from gymnasium import spaces
from reference_loop import train as reference_train

from highway_crosswalk.agents.dqn import CrosswalkDQN
from highway_crosswalk.agents.hyperparams import check_hyperparams, dropped_learning_rate
from highway_crosswalk.common.rundir import LOG_COLUMNS
from highway_crosswalk.training.fleet import FleetRun, train_fleet
from highway_crosswalk.training.option_flags import add_flags, options_from_args

LOSS = LOG_COLUMNS.index("mean_loss")


def test_the_rule_drops_from_the_episode_on():
    assert dropped_learning_rate(1e-3, None, 10_000) == 1e-3
    assert dropped_learning_rate(1e-3, [6000, 0.1], 5999) == 1e-3
    assert dropped_learning_rate(1e-3, [6000, 0.1], 6000) == pytest.approx(1e-4)
    assert dropped_learning_rate(1e-3, (0, 0.5), 0) == 5e-4


@pytest.mark.parametrize("bad", [[6000], [6000, 0.0], [6000, 1.5], [-1, 0.5], [1.5, 0.5], 0.1])
def test_a_bad_drop_is_refused_naming_it(bad):
    with pytest.raises(ValueError, match=r"learning_rate_drop must be None or \(episode, factor\)"):
        check_hyperparams({"learning_rate_drop": bad})
    with pytest.raises(ValueError, match="learning_rate_drop"):
        CrosswalkDQN(
            observation_space=spaces.Box(-1, 1, (10,)),
            action_space=spaces.Discrete(6),
            learning_rate_drop=bad,
        )


def test_crosswalk_dqn_drops_its_step_size_once_it_has_finished_the_episodes():
    model = CrosswalkDQN(
        observation_space=spaces.Box(-1, 1, (10,)),
        action_space=spaces.Discrete(6),
        learning_rate=1e-3,
        learning_rate_drop=(3, 0.25),
        seed=0,
    )
    rates = []
    for episodes in (0, 2, 3, 7):
        model._episode_num = episodes
        model._update_learning_rate(model.policy.optimizer)
        rates.append(model.policy.optimizer.param_groups[0]["lr"])
    assert rates == [1e-3, 1e-3, 2.5e-4, 2.5e-4]
    constant = CrosswalkDQN(
        observation_space=spaces.Box(-1, 1, (10,)), action_space=spaces.Discrete(6), seed=0
    )
    constant._episode_num = 10_000
    constant._update_learning_rate(constant.policy.optimizer)
    assert constant.policy.optimizer.param_groups[0]["lr"] == 5e-4


def test_the_fleet_drops_as_the_reference_loop_does_and_from_the_drop_on_only(tmp_path):
    """A setting-1 and a setting-2 run with a drop after 3 of 5 episodes play in a fleet the
    episodes the reference loop plays (same losses up to rounding); without the drop the
    fleet's runs play the same first 3 episodes and learn otherwise after them."""
    drop = {**TINY, "learning_rate_drop": [3, 0.1]}
    runs = [(("1", 0.1, 0), ("av",)), (("2", 0.2, 1), ("av", "pedestrian"))]
    for (setting, noise, seed), agents in runs:
        for name, hyper in (("drop", drop), ("constant", TINY)):
            run = FleetRun(setting, noise, seed=seed, out=tmp_path / f"fleet-{name}-{setting}")
            train_fleet([run], episodes=5, eval_episodes=0, progress=False, **hyper)
        reference_train(setting, noise, seed=seed, episodes=5, eval_episodes=0,
                        out=tmp_path / f"train-drop-{setting}", **drop)  # fmt: skip
        for agent in agents:
            logs = {
                name: read_log(tmp_path / f"{name}-{setting}" / f"{agent}_log.csv")
                for name in ("fleet-drop", "fleet-constant", "train-drop")
            }
            assert_logs_match(logs["fleet-drop"], logs["train-drop"])
            # header and episodes 0-2 alike; the losses of episodes 3 and 4 differ
            assert logs["fleet-drop"][:4] == logs["fleet-constant"][:4]
            dropped, constant = (
                [float(row[LOSS]) for row in logs[name][4:]]
                for name in ("fleet-drop", "fleet-constant")
            )
            assert all(a != b for a, b in zip(dropped, constant, strict=True)), agent


@pytest.mark.slow
def test_a_fleet_checkpointed_before_drops_existed_resumes_with_constant_rates(tmp_path):
    whole = setting2_fleet(tmp_path / "whole")
    whole.train()
    cut = setting2_fleet(tmp_path / "cut")
    cut.open_runs()
    while cut.runs[0].done < 3:
        cut.step()
    for stack in cut.fleets.values():  # what a checkpoint of before learning-rate drops holds
        del stack.rate_drops
    cut.save_checkpoint(cut.checkpoint)
    cut._close_logs()
    resumed = setting2_fleet(tmp_path / "cut", resume=True)
    resumed.train()
    for stack in resumed.fleets.values():
        assert stack.rate_drops == [(5e-4, None)]
    for agent in ("av", "pedestrian"):
        assert read_log(tmp_path / "cut" / "run" / f"{agent}_log.csv") == read_log(
            tmp_path / "whole" / "run" / f"{agent}_log.csv"
        )


def test_the_command_line_takes_episode_and_factor_or_none(capsys):
    parser = argparse.ArgumentParser()
    add_flags(parser)
    given = options_from_args(parser.parse_args(["--learning-rate-drop", "6000,0.1"]))
    assert given["learning_rate_drop"] == [6000, 0.1]
    none = parser.parse_args(["--learning-rate-drop", "none"])
    assert options_from_args(none)["learning_rate_drop"] is None
    assert options_from_args(parser.parse_args([]))["learning_rate_drop"] is None  # default
    for bad in ("6000,2", "6000"):  # a bad factor; no factor
        with pytest.raises(SystemExit):
            parser.parse_args(["--learning-rate-drop", bad])
    errors = capsys.readouterr().err
    assert "learning_rate_drop must be None or (episode, factor)" in errors
    assert "expected EPISODE,FACTOR" in errors
    assert "(a step decay; 'none': constant) (default: none)" in " ".join(
        parser.format_help().split()
    )
