"""Setting-2 learners learning in turns (``turns``): the schedule, the fleet as the reference
loop (tests/reference_loop.py), the frozen learner left as it was, and the option's checks."""

from __future__ import annotations

import json

import pytest
import torch as th
from fleet_helpers import TINY, assert_logs_match, checkpoint_after, read_log, setting2_fleet
from reference_loop import train as reference_train

from highway_crosswalk.agents import load_agent
from highway_crosswalk.common.rundir import LOG_COLUMNS
from highway_crosswalk.experiments.specs import make_specs
from highway_crosswalk.training.common import learning_agents
from highway_crosswalk.training.fleet import CheckpointMismatch, FleetRun, FleetTrainer
from highway_crosswalk.training.single import train

PAIR = ("av", "pedestrian")
#: 12 episodes: both learn in 0-3 (TINY's epsilon_decay_end), then turns of 3 counted back
#: from the last episode: 9-11 the AV, 6-8 the pedestrian, 4-5 the AV (a turn cut short).
EPISODES, TURNS = 12, 3
AV_TURNS, PED_TURNS = (4, 5, 9, 10, 11), (6, 7, 8)


def test_schedule_ends_on_the_av_and_starts_after_the_exploration_phase() -> None:
    schedule = [learning_agents(PAIR, e, EPISODES, TURNS, 4) for e in range(EPISODES)]
    assert schedule[:4] == [PAIR] * 4
    assert [e for e, who in enumerate(schedule) if who == ("av",)] == list(AV_TURNS)
    assert [e for e, who in enumerate(schedule) if who == ("pedestrian",)] == list(PED_TURNS)
    # without turns, or with one learner, everyone learns at every episode
    assert all(learning_agents(PAIR, e, EPISODES, None, 4) == PAIR for e in range(EPISODES))
    assert learning_agents(("av",), 9, EPISODES, TURNS, 4) == ("av",)
    # the pedestrian's turn when the partner order is given the other way round
    assert learning_agents(PAIR[::-1], 7, EPISODES, TURNS, 4) == ("pedestrian",)


def _losses(path) -> list[str]:
    rows = read_log(path)[1:]
    return [row[LOG_COLUMNS.index("mean_loss")] for row in rows]


def test_fleet_with_turns_follows_the_reference_loop_step_for_step(tmp_path) -> None:
    """train() (a fleet of one) and the reference loop play the same episodes with turns, and
    each learner takes gradient steps only in its own turns (and in the first episodes, where
    both learn)."""
    options = {"episodes": EPISODES, "eval_episodes": 0, "progress": False, "turns": TURNS}
    train("2", 0.1, seed=3, out=tmp_path / "fleet", tensorboard=False, select="final",
          **options, **TINY)  # fmt: skip
    reference_train("2", 0.1, seed=3, out=tmp_path / "reference", **options, **TINY)
    for agent in PAIR:
        assert_logs_match(
            read_log(tmp_path / "fleet" / f"{agent}_log.csv"),
            read_log(tmp_path / "reference" / f"{agent}_log.csv"),
        )
        theirs = load_agent(tmp_path / "reference" / f"{agent}.zip", agent)
        ours = load_agent(tmp_path / "fleet" / f"{agent}.zip", agent)
        for a, b in zip(ours.policy.parameters(), theirs.policy.parameters(), strict=True):
            assert th.allclose(a, b, atol=1e-5)
    av, ped = (_losses(tmp_path / "fleet" / f"{agent}_log.csv") for agent in PAIR)
    assert all(ped[e] == "" for e in AV_TURNS) and all(ped[e] != "" for e in PED_TURNS)
    assert all(av[e] == "" for e in PED_TURNS) and all(av[e] != "" for e in AV_TURNS)
    assert av[3] != "" and ped[3] != ""  # both learned before the turns (past learning_starts)
    for run in ("fleet", "reference"):
        assert json.loads((tmp_path / run / "config.json").read_text())["turns"] == TURNS


def test_the_frozen_learner_keeps_its_weights_and_still_stores(tmp_path) -> None:
    """In the AV's last turn (episodes 9-11) the pedestrian's network does not change, while
    its buffer and step count go on."""
    trainer = FleetTrainer(
        [FleetRun("2", 0.0, seed=5, out=tmp_path / "run")],
        episodes=EPISODES,
        eval_episodes=0,
        progress=False,
        turns=TURNS,
        snapshot_every=9,
        **TINY,
    )
    trainer.train()
    run = tmp_path / "run"
    for agent, changed in (("pedestrian", False), ("av", True)):
        before = load_agent(run / "snapshots" / f"ep9_{agent}.zip", agent)
        after = load_agent(run / f"{agent}.zip", agent)
        same = all(
            th.equal(a, b)
            for a, b in zip(before.q_net.parameters(), after.q_net.parameters(), strict=True)
        )
        assert same is not changed, agent
        assert after.num_timesteps > before.num_timesteps  # it acted and stored on


def test_turns_are_checked_and_belong_to_setting_2(tmp_path) -> None:
    with pytest.raises(ValueError, match="FleetRun 0: turns alternates two learners"):
        FleetTrainer([FleetRun("1", 0.0, out=tmp_path / "a")], turns=5)
    with pytest.raises(ValueError, match="turns alternates two learners; setting 1"):
        train("1", 0.0, out=tmp_path / "b", tensorboard=False, turns=5)
    assert not (tmp_path / "b" / "config.json").exists()
    for bad in (0, 2.5, True):
        with pytest.raises(ValueError, match="turns"):
            FleetTrainer([FleetRun("2", 0.0, out=tmp_path / "c")], turns=bad)
    # a sweep gives them to its setting-2 runs only, and refuses them for a setting it lacks
    specs = make_specs(["1", "2"], [0.0], 1, setting_options={"2": {"turns": 500}})
    assert {s.setting: s.turns for s in specs} == {"1": None, "2": 500}
    assert {s.setting: s.train_options.get("turns") for s in specs} == {"1": None, "2": 500}
    with pytest.raises(ValueError, match=r"setting\(s\) \['2'\], which the sweep does not run"):
        make_specs(["1"], [0.0], 1, setting_options={"2": {"turns": 500}})


def test_a_checkpoint_resumes_only_with_its_turns(tmp_path) -> None:
    checkpoint_after(setting2_fleet(tmp_path, turns=2), episodes=2)
    with pytest.raises(CheckpointMismatch, match="turns"):
        setting2_fleet(tmp_path, resume=True, turns=None).train()
    assert all(r.finished for r in setting2_fleet(tmp_path, resume=True, turns=2).train())
