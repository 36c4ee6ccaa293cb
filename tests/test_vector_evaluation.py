"""evaluate(engine='vector'): the batched vector env's episodes, against the reference env
replaying each of them, against the reference engine's statistics, and independent of the
batch size."""

from __future__ import annotations

import numpy as np
import pytest

from highway_crosswalk.agents.pretrained import pretrained_path
from highway_crosswalk.envs.crosswalk_env import CrosswalkEnv
from highway_crosswalk.envs.random_streams import EpisodeStream, episode_keys
from highway_crosswalk.envs.settings import get_setting
from highway_crosswalk.evaluation.evaluator import (
    episode_seed,
    evaluate,
    evaluation_config,
    load_policy,
    resolve_policies,
)


def _model(setting: str, ped_noise: float, agent: str) -> str:
    return str(pretrained_path(f"setting-{setting}_ped-{ped_noise}") / f"{agent}.zip")


def _replay(config: dict, policies: tuple, seed: int, episode: int) -> dict:
    """Episode ``episode`` of a vector evaluation seeded ``seed``, in the reference env."""
    env = CrosswalkEnv(config=config)
    key = episode_keys(np.array([episode_seed(seed, episode)]), np.array([0]))[0]
    env._np_random = EpisodeStream(key)
    env.reset()
    av_policy, ped_policy = policies
    walk_ttc, walk_state, done = np.nan, np.full(10, np.nan), False
    while not done:
        av_obs, ped_obs = env.observe_agent("av"), env.observe_agent("pedestrian")
        av_action = int(av_policy.predict(av_obs[None], deterministic=True)[0][0])
        ped_action = int(ped_policy.predict(ped_obs[None], deterministic=True)[0][0])
        if ped_action == 1 and np.isnan(walk_ttc):
            walk_ttc = env.true_state()[0]
        if ped_action == 1 and not env.pedestrian.walking and not env.pedestrian.arrived:
            walk_state = env.true_state()  # the last start is what avoidability judges
        _, _, terminated, truncated, _ = env.step((av_action, ped_action))
        done = terminated or truncated
    return {
        "collided": env.collision,
        "timed_out": truncated and not env.collision,
        "av": np.nan if env.av_time_to_goal is None else env.av_time_to_goal,
        "ped": np.nan if env.pedestrian_time_to_goal is None else env.pedestrian_time_to_goal,
        "walk_ttc": walk_ttc,
        "walk_state": walk_state,
        "side": env.side,
    }


@pytest.mark.parametrize("setting", ["1", "2"])
def test_each_vector_episode_is_the_reference_env_replaying_it(setting: str) -> None:
    models = {"av_model": _model(setting, 0.3, "av")}
    if setting == "2":
        models["ped_model"] = _model(setting, 0.3, "pedestrian")
    result = evaluate(
        setting, 0.3, episodes=60, seed=3, batch_size=16, progress=False, engine="vector", **models
    )
    assert result.engine == "vector" and result.to_dict()["engine"] == "vector"
    config = evaluation_config(get_setting(setting), 0.3, result.av_noise, None, "test")
    loaded = {
        agent: load_policy(path, agent)
        for agent, path in (("av", models["av_model"]), ("pedestrian", models.get("ped_model")))
        if path is not None
    }
    policies = resolve_policies(
        get_setting(setting),
        loaded.get("av"),
        loaded.get("pedestrian"),
        CrosswalkEnv(config=config).config,
    )
    for episode in range(result.episodes):
        replay = _replay(config, policies, 3, episode)
        assert replay["collided"] == result.collided[episode], episode
        assert replay["timed_out"] == result.timed_out[episode], episode
        np.testing.assert_array_equal(replay["av"], result.av_durations[episode])
        np.testing.assert_array_equal(replay["ped"], result.ped_durations[episode])
        np.testing.assert_array_equal(replay["walk_ttc"], result.walk_ttc[episode])
        np.testing.assert_allclose(replay["walk_state"], result.walk_state[episode], atol=1e-12)
        assert replay["side"] == result.sides[episode]


def test_vector_results_do_not_depend_on_the_batch_size() -> None:
    model = _model("1", 0.0, "av")
    results = [
        evaluate(
            "1", 0.2, episodes=150, batch_size=b, av_model=model, progress=False, engine="vector"
        )
        for b in (7, 64, 150)
    ]
    for other in results[1:]:
        assert other == results[0]
        np.testing.assert_array_equal(other.av_durations, results[0].av_durations)
        np.testing.assert_array_equal(other.walk_ttc, results[0].walk_ttc)
    assert results[0].env_steps == results[1].env_steps


@pytest.mark.slow
def test_the_two_engines_agree_within_their_statistical_spread() -> None:
    runs = {
        engine: evaluate("X", 0.5, episodes=3000, seed=11, progress=False, engine=engine)
        for engine in ("reference", "vector")
    }
    ref, vec = runs["reference"], runs["vector"]
    assert ref.engine == "reference"
    for name in ("av_durations", "ped_durations"):
        a, b = getattr(ref, name), getattr(vec, name)
        a, b = a[~np.isnan(a)], b[~np.isnan(b)]
        spread = np.hypot(a.std() / np.sqrt(len(a)), b.std() / np.sqrt(len(b)))
        assert abs(a.mean() - b.mean()) < 5 * spread, name
    # setting X at alpha_ped 0.5 collides in about 0.5 % of episodes: 15 in 3000
    p = (ref.collisions + vec.collisions) / 6000
    assert abs(ref.collisions - vec.collisions) < 5 * np.sqrt(2 * 3000 * p * (1 - p)) + 1
    assert abs(ref.env_steps - vec.env_steps) < 0.03 * ref.env_steps


def test_an_unknown_engine_is_refused() -> None:
    with pytest.raises(ValueError, match="engine"):
        evaluate("X", 0.0, episodes=5, progress=False, engine="fast")
