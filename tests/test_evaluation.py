"""Batched evaluation of the settings: metrics, seeding, batching, policies, physics."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from highway_crosswalk.envs.crosswalk_env import CrosswalkEnv
from highway_crosswalk.envs.rules import AVBestResponse, PedestrianTTCRule, make_rule
from highway_crosswalk.evaluation.evaluator import (
    EvaluationResult,
    episode_seed,
    evaluate,
    load_policy,
)

REQUIRED_KEYS = {
    "episodes",
    "collisions",
    "collision_rate",
    "timeout_rate",
    "av_duration_mean",
    "ped_duration_mean",
}


class ConstantPolicy:
    """A stand-in model: the same action for every observation of the batch."""

    def __init__(self, action: int) -> None:
        self.action = action

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        obs = np.asarray(observation)
        return np.full(obs.shape[:-1], self.action, dtype=np.int64), state


class RecordingPolicy:
    """Wraps a policy and records the shape of every batch it is asked about."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.shapes: list[tuple[int, ...]] = []

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        self.shapes.append(np.asarray(observation).shape)
        return self.inner.predict(observation, state, episode_start, deterministic)


def _same(a: EvaluationResult, b: EvaluationResult) -> bool:
    """Equal metrics and equal per-episode outcomes (NaN where an agent did not arrive)."""
    return (
        a == b
        and np.array_equal(a.av_durations, b.av_durations, equal_nan=True)
        and np.array_equal(a.ped_durations, b.ped_durations, equal_nan=True)
        and np.array_equal(a.collided, b.collided)
        and np.array_equal(a.timed_out, b.timed_out)
    )


@pytest.fixture(scope="module")
def noisy_x() -> EvaluationResult:
    """Setting X at a high pedestrian noise, where some episodes may go wrong."""
    return evaluate("X", ped_noise=0.5, episodes=200, seed=3, batch_size=64, progress=False)


def test_metrics_are_consistent_counts(noisy_x: EvaluationResult) -> None:
    r = noisy_x
    assert r.episodes == 200 and r.setting == "X" and r.collision_margin == 0.5
    assert r.ped_noise == 0.5 and r.av_noise == 0.05
    assert 0.0 <= r.collision_rate <= 1.0 and 0.0 <= r.timeout_rate <= 1.0
    assert r.collision_rate == r.collisions / r.episodes
    assert r.timeout_rate == r.timeouts / r.episodes
    assert r.collisions == int(r.collided.sum()) and r.timeouts == int(r.timed_out.sum())
    av_arrived = ~np.isnan(r.av_durations)
    ped_arrived = ~np.isnan(r.ped_durations)
    assert r.av_arrivals == av_arrived.sum() and r.ped_arrivals == ped_arrived.sum()
    assert (
        r.av_arrival_rate == r.av_arrivals / r.episodes
        and r.ped_arrival_rate == r.ped_arrivals / r.episodes
    )
    record = r.to_dict()
    assert (
        record["av_arrival_rate"] == r.av_arrival_rate
        and record["ped_arrival_rate"] == r.ped_arrival_rate
    )
    # Every episode ends one way: collision, timeout, or both agents arrived.
    both = av_arrived & ped_arrived
    assert not np.any(r.collided & r.timed_out)
    assert not np.any(both & (r.collided | r.timed_out))
    assert np.all(both | r.collided | r.timed_out)
    assert r.av_duration_mean == pytest.approx(float(np.nanmean(r.av_durations)))
    assert r.ped_duration_mean == pytest.approx(float(np.nanmean(r.ped_durations)))
    # Durations are whole steps of 0.1 s within the 15 s timeout.
    for durations in (r.av_durations[av_arrived], r.ped_durations[ped_arrived]):
        assert np.all((durations > 0) & (durations <= 15.0 + 1e-9))
        assert np.allclose(np.round(durations * 10), durations * 10)


def test_to_dict_is_json_with_required_keys(noisy_x: EvaluationResult) -> None:
    data = json.loads(json.dumps(noisy_x.to_dict(), allow_nan=False))
    assert REQUIRED_KEYS <= set(data)
    assert data["episodes"] == 200 and data["collisions"] == noisy_x.collisions
    assert data["collision_rate"] == noisy_x.collision_rate


def test_same_seed_gives_identical_results(noisy_x: EvaluationResult) -> None:
    again = evaluate("X", ped_noise=0.5, episodes=200, seed=3, batch_size=64, progress=False)
    assert _same(noisy_x, again)


@pytest.mark.parametrize("batch_size", [1, 7, 200, 1000])
def test_results_do_not_depend_on_batch_size(noisy_x: EvaluationResult, batch_size: int) -> None:
    if batch_size == 1:  # one env at a time is slow in Python terms: fewer episodes suffice
        small = evaluate("X", ped_noise=0.5, episodes=40, seed=3, batch_size=1, progress=False)
        ref = evaluate("X", ped_noise=0.5, episodes=40, seed=3, batch_size=16, progress=False)
        assert _same(small, ref)
        return
    other = evaluate(
        "X", ped_noise=0.5, episodes=200, seed=3, batch_size=batch_size, progress=False
    )
    assert _same(noisy_x, other)


def test_different_seeds_give_different_episodes(noisy_x: EvaluationResult) -> None:
    other = evaluate("X", ped_noise=0.5, episodes=200, seed=4, batch_size=64, progress=False)
    assert not np.array_equal(noisy_x.av_durations, other.av_durations, equal_nan=True)


def test_episode_seeds_are_distinct_and_deterministic() -> None:
    seeds = {episode_seed(s, i) for s in range(3) for i in range(1000)}
    assert len(seeds) == 3000
    assert episode_seed(5, 17) == episode_seed(5, 17)


def test_one_predict_per_step_for_the_whole_batch() -> None:
    env = CrosswalkEnv(config={"controlled": "both"})
    av = RecordingPolicy(make_rule("av", "best_response", env.config))
    result = evaluate("1", ped_noise=0.1, episodes=32, batch_size=32, av_model=av, progress=False)
    steps = int(round(np.nanmax(np.fmax(result.av_durations, result.ped_durations)) * 10))
    assert len(av.shapes) == steps  # one call per step, not one per env and step
    assert av.shapes[0] == (32, 10)
    assert all(shape[0] <= 32 for shape in av.shapes)
    assert [s[0] for s in av.shapes] == sorted((s[0] for s in av.shapes), reverse=True)


def test_rule_objects_as_models_reproduce_setting_x() -> None:
    config = CrosswalkEnv(config={"controlled": "both"}).config
    x = evaluate("X", ped_noise=0.2, episodes=150, seed=1, progress=False)
    one = evaluate(
        "1",
        ped_noise=0.2,
        episodes=150,
        seed=1,
        progress=False,
        av_model=AVBestResponse.from_config(config),
    )
    two = evaluate(
        "2",
        ped_noise=0.2,
        episodes=150,
        seed=1,
        progress=False,
        av_model=AVBestResponse.from_config(config),
        ped_model=PedestrianTTCRule.from_config(config),
    )
    for result in (one, two):
        assert (result.collisions, result.timeouts) == (x.collisions, x.timeouts)
        assert np.array_equal(result.av_durations, x.av_durations, equal_nan=True)
        assert np.array_equal(result.ped_durations, x.ped_durations, equal_nan=True)
    assert (one.setting, two.setting) == ("1", "2")


def test_stopping_av_times_out_and_durations_are_null() -> None:
    # An AV that always brakes hard stops short of the crossing: it never arrives, the rule
    # pedestrian crosses in front of it, and every episode runs to the 15 s timeout.
    r = evaluate("1", ped_noise=0.0, episodes=30, av_model=ConstantPolicy(0), progress=False)
    assert r.av_arrivals == 0 and r.av_duration_mean is None
    assert r.ped_arrivals == 30 and r.ped_duration_mean is not None
    assert r.timeout_rate == 1.0 and r.collisions == 0
    data = json.loads(json.dumps(r.to_dict(), allow_nan=False))
    assert data["av_duration_mean"] is None


def test_reckless_agents_collide() -> None:
    # Full throttle against a pedestrian that walks at once: many episodes end in a collision.
    r = evaluate(
        "2",
        ped_noise=0.0,
        episodes=100,
        av_model=ConstantPolicy(5),
        ped_model=ConstantPolicy(1),
        progress=False,
    )
    assert r.collisions > 0 and 0.0 < r.collision_rate <= 1.0
    assert r.collision_rate == r.collisions / 100
    # A collision ends the episode before the pedestrian reaches the far sidewalk.
    assert np.all(np.isnan(r.ped_durations[r.collided]))


def test_eval_margin_and_env_config_override() -> None:
    narrow = evaluate(
        "2",
        ped_noise=0.0,
        episodes=100,
        av_model=ConstantPolicy(5),
        ped_model=ConstantPolicy(1),
        progress=False,
    )
    wide = evaluate(
        "2",
        ped_noise=0.0,
        episodes=100,
        av_model=ConstantPolicy(5),
        ped_model=ConstantPolicy(1),
        progress=False,
        env_config={"collision_margin": 1.5},
    )
    assert narrow.collision_margin == 0.5 and wide.collision_margin == 1.5
    assert wide.collisions >= narrow.collisions
    assert np.all(wide.collided[narrow.collided])


def test_durations_respect_the_physics(noisy_x: EvaluationResult) -> None:
    r = noisy_x
    env = CrosswalkEnv(config={"controlled": "both"})
    a_max = 3.0  # [m/s^2] the AV's strongest acceleration
    for i in range(r.episodes):
        env.reset(seed=episode_seed(r.seed, i))
        distance = env.street.av_goal_x - env.av.position[0]  # [m]
        v0 = env.av.speed  # [m/s]
        if not math.isnan(r.av_durations[i]):
            # distance <= v0 t + a_max t^2 / 2 (the AV's speed grows by at most a_max per s)
            t_min = (-v0 + math.sqrt(v0**2 + 2 * a_max * distance)) / a_max
            assert r.av_durations[i] >= t_min - 1e-9
            assert r.av_durations[i] >= distance / (50 / 3.6 + a_max * 15.0)
        if not math.isnan(r.ped_durations[i]):
            crossing = env.street.width + 1.0  # [m] b + 2 * 0.5 m
            assert r.ped_durations[i] >= crossing / 1.55 - 1e-9
            assert r.ped_durations[i] >= crossing / env.pedestrian.walking_speed - 1e-9


def test_setting_x_is_the_paper_rule_pair_on_a_clean_run() -> None:
    r = evaluate("X", ped_noise=0.0, episodes=100, seed=0, progress=False)
    # Both rules at alpha_ped = 0: every episode ends with both agents at their goals.
    assert r.collisions == 0 and r.timeouts == 0
    assert r.av_arrivals == 100 and r.ped_arrivals == 100


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"setting": "1"}, "needs a trained av model"),
        ({"setting": "2", "av_model": ConstantPolicy(3)}, "needs a trained pedestrian model"),
        ({"setting": "X", "av_model": ConstantPolicy(3)}, "must not be given"),
        (
            {"setting": "1", "av_model": ConstantPolicy(3), "ped_model": ConstantPolicy(1)},
            "must not be given",
        ),
        ({"setting": "3"}, "Unknown setting"),
        ({"setting": "X", "ped_noise": -0.1}, "ped_noise"),
        ({"setting": "X", "av_noise": float("nan")}, "av_noise"),
        ({"setting": "X", "episodes": 0}, "episodes"),
        ({"setting": "X", "batch_size": 0}, "batch_size"),
        ({"setting": "X", "seed": -1}, "seed"),
        ({"setting": "X", "env_config": {"controlled": "av"}}, "env_config"),
        ({"setting": "X", "env_config": {"timeot": 1.0}}, "timeot"),
        ({"setting": "1", "av_model": 42}, "av_model"),
    ],
)
def test_bad_arguments_raise_value_error(kwargs: dict, match: str) -> None:
    kwargs = {"ped_noise": 0.1, "episodes": 2, "progress": False, **kwargs}
    with pytest.raises(ValueError, match=match):
        evaluate(**kwargs)


def test_load_policy_errors(tmp_path) -> None:
    with pytest.raises(FileNotFoundError, match="No av model"):
        load_policy(tmp_path / "missing", "av")
    with pytest.raises(ValueError, match="Unknown agent"):
        load_policy(tmp_path / "missing", "car")
    with pytest.raises(FileNotFoundError):
        evaluate("1", ped_noise=0.1, episodes=2, av_model=str(tmp_path / "missing"), progress=False)
    model = tmp_path / "model.zip"
    model.write_bytes(b"not a model")
    with pytest.raises(ValueError, match="not a zip archive"):
        load_policy(model, "av")


def test_saved_model_path_matches_the_loaded_model(tmp_path) -> None:
    agents = pytest.importorskip("highway_crosswalk.agents")
    import gymnasium as gym
    import torch

    from highway_crosswalk.envs.observations import observation_space

    model = agents.CrosswalkDQN(
        env=None, observation_space=observation_space(), action_space=gym.spaces.Discrete(6), seed=0
    )
    model.save(tmp_path / "av.zip")
    threads = torch.get_num_threads()
    by_path = evaluate(
        "1",
        ped_noise=0.1,
        episodes=24,
        batch_size=8,
        progress=False,
        av_model=str(tmp_path / "av.zip"),
    )
    assert torch.get_num_threads() == threads  # restored after the run
    by_object = evaluate(
        "1",
        ped_noise=0.1,
        episodes=24,
        batch_size=24,
        progress=False,
        av_model=agents.load_agent(tmp_path / "av.zip", agent="av"),
    )
    assert by_path.collisions == by_object.collisions
    assert np.array_equal(by_path.av_durations, by_object.av_durations, equal_nan=True)
    with pytest.raises(ValueError):  # an AV model is not a pedestrian model
        evaluate(
            "2",
            ped_noise=0.1,
            episodes=2,
            progress=False,
            av_model=str(tmp_path / "av.zip"),
            ped_model=str(tmp_path / "av.zip"),
        )


def test_env_steps_count_every_step() -> None:
    r = evaluate("X", ped_noise=0.0, episodes=20, progress=False)
    # At alpha_ped = 0 both agents arrive in every episode; it lasts until the later one.
    assert r.env_steps == int(np.round(np.fmax(r.av_durations, r.ped_durations) * 10).sum())


def test_walk_ttc_and_sides_recorded():
    result = evaluate("X", ped_noise=0.0, episodes=60, seed=3, progress=False)
    assert set(result.sides) <= {"left", "right"} and len(result.sides) == 60
    started = ~np.isnan(result.walk_ttc)
    assert started.sum() >= result.ped_arrivals
    # The rule pedestrian starts at a true TTC >= 3 s, or once the AV is 4 m past (TTC < 0).
    assert np.all((result.walk_ttc[started] >= 3.0 - 1e-9) | (result.walk_ttc[started] < 0.0))


class ThreadsPolicy:
    """The AV's best response, recording torch's intra-op threads at every predict."""

    def __init__(self, torch, config) -> None:
        self.torch = torch
        self.inner = make_rule("av", "best_response", config)
        self.threads: set[int] = set()

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        self.threads.add(self.torch.get_num_threads())
        return self.inner.predict(observation, state, episode_start, deterministic)


@pytest.mark.parametrize("engine", ["reference", "vector"])
def test_torch_threads_apply_during_the_run_and_are_restored(engine: str) -> None:
    torch = pytest.importorskip("torch")
    previous = torch.get_num_threads()
    config = CrosswalkEnv(config={"controlled": "both"}).config
    try:
        torch.set_num_threads(2)
        av = ThreadsPolicy(torch, config)
        evaluate("1", ped_noise=0.1, episodes=4, av_model=av, progress=False, engine=engine)
        assert av.threads == {1} and torch.get_num_threads() == 2
        kept = ThreadsPolicy(torch, config)
        evaluate("1", 0.1, episodes=4, av_model=kept, progress=False, torch_threads=None)
        assert kept.threads == {2}
        with pytest.raises(ValueError, match="The av policy ConstantPolicy returned"):
            evaluate("1", 0.1, episodes=4, av_model=ConstantPolicy(99), progress=False)
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(previous)
