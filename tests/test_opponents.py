"""Training the AV against a population (the ``opponents`` option): which pedestrian an
episode gets, the stochastic ones' draws, and runs that train alike in any fleet."""

from __future__ import annotations

import json

import numpy as np
import pytest
from fleet_helpers import TINY, assert_logs_match, read_log

from highway_crosswalk.envs.config import default_config
from highway_crosswalk.envs.observations import Obs
from highway_crosswalk.envs.random_streams import episode_keys
from highway_crosswalk.training.fleet import FleetRun, train_fleet
from highway_crosswalk.training.fleet.opponents import OpponentPool
from highway_crosswalk.training.options import run_id

OPTIONS = dict(
    episodes=6, eval_episodes=0, progress=False, env_engine="vector", opponents="train-v1", **TINY
)


@pytest.fixture(scope="module")
def pool() -> OpponentPool:
    return OpponentPool("train-v1", default_config())


def test_each_episode_draws_its_member_from_its_key(pool: OpponentPool) -> None:
    keys = episode_keys(np.full(12_000, 7, dtype=np.uint64), np.arange(12_000))
    members = pool.members(keys)
    counts = np.bincount(members, minlength=len(pool.names))
    assert len(counts) == len(pool.names) and counts.min() > 0.8 * 12_000 / len(pool.names)
    assert np.array_equal(pool.members(keys[::7]), members[::7])  # a key's own draw


def test_a_pedestrians_actions_do_not_depend_on_the_batch(pool: OpponentPool) -> None:
    n = 600
    keys = episode_keys(np.arange(n, dtype=np.uint64), np.zeros(n, dtype=np.int64))
    obs = np.zeros((n, len(Obs)), dtype=np.float32)
    obs[:, Obs.TTC] = 0.25  # scaled: 2.5 s
    obs[:, Obs.DX] = 0.4
    obs[:, Obs.STREET_WIDTH] = 0.6
    steps = np.full(n, 3)
    whole = pool.actions(obs, keys, steps)
    part = pool.actions(obs[100:200], keys[100:200], steps[100:200])
    assert np.array_equal(whole[100:200], part)
    assert set(np.unique(whole)) == {0, 1}  # some wait, some walk
    assert not np.array_equal(pool.actions(obs, keys, steps + 1), whole)  # fresh draws


def _runs(root, seeds=(0, 1)) -> list[FleetRun]:
    return [FleetRun("1", 0.1, seed=s, out=root / f"r{s}") for s in seeds]


def test_a_run_against_opponents_trains_alike_alone_and_in_a_fleet(tmp_path) -> None:
    train_fleet(_runs(tmp_path / "both"), **OPTIONS)
    train_fleet(_runs(tmp_path / "alone", seeds=(1,)), **OPTIONS)
    assert_logs_match(read_log(tmp_path / "both" / "r1" / "av_log.csv"),
                      read_log(tmp_path / "alone" / "r1" / "av_log.csv"))  # fmt: skip
    config = json.loads((tmp_path / "alone" / "r1" / "config.json").read_text())
    assert config["opponents"] == "train-v1"
    assert run_id("1", 0.1, 0.05, 1, {"opponents": "train-v1"}) != run_id("1", 0.1, 0.05, 1, {})


def test_opponents_change_the_runs_pedestrian(tmp_path) -> None:
    # (an episode ends as the AV arrives: it takes a few for a pedestrian to make a difference)
    longer = {**OPTIONS, "episodes": 30}
    without = {k: v for k, v in longer.items() if k != "opponents"}
    train_fleet(_runs(tmp_path / "rule", seeds=(0,)), **without)
    train_fleet(_runs(tmp_path / "mixed", seeds=(0,)), **longer)
    assert read_log(tmp_path / "rule" / "r0" / "av_log.csv") != read_log(
        tmp_path / "mixed" / "r0" / "av_log.csv"
    )


def test_opponents_need_the_vector_engine_and_setting_1(tmp_path) -> None:
    with pytest.raises(ValueError, match="needs env_engine='vector'"):
        train_fleet(_runs(tmp_path / "a"), **{**OPTIONS, "env_engine": "reference"})
    with pytest.raises(ValueError, match="for setting-1 runs"):
        train_fleet([FleetRun("2", 0.1, out=tmp_path / "b")], **OPTIONS)
    with pytest.raises(ValueError, match="Unknown opponents 'v1'"):
        train_fleet(_runs(tmp_path / "c"), **{**OPTIONS, "opponents": "v1"})


def test_a_noise_mix_draws_each_episodes_level_and_needs_the_vector_engine(tmp_path) -> None:
    from highway_crosswalk.training.fleet import FleetTrainer

    mix = {k: v for k, v in OPTIONS.items() if k != "opponents"} | {"ped_noise_mix": [0.0, 0.5]}
    trainer = FleetTrainer(_runs(tmp_path / "mix"), **mix)
    trainer.open_runs()
    levels = set()
    for _ in range(400):
        trainer.step()
        batch = trainer.engine.batches["1"]
        levels.update(batch.alphas[1].tolist())
        if sum(s.done for s in trainer.runs) >= 10:
            break
    trainer._close_logs()
    assert levels == {0.0, 0.5}  # each episode one of the mix, never the runs' own 0.1
    config = json.loads((tmp_path / "mix" / "r0" / "config.json").read_text())
    assert config["ped_noise_mix"] == [0.0, 0.5] and config["ped_noise"] == 0.1
    with pytest.raises(ValueError, match="ped_noise_mix.*needs env_engine='vector'"):
        FleetTrainer(_runs(tmp_path / "ref"), **{**mix, "env_engine": "reference"})
    with pytest.raises(ValueError, match="ped_noise_mix must be a non-empty list"):
        FleetTrainer(_runs(tmp_path / "bad"), **{**mix, "ped_noise_mix": []})
