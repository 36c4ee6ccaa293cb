"""The environment's public API: registration, spaces, conformance checkers, seeding."""

from __future__ import annotations

import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test, parallel_seed_test
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import highway_crosswalk
from highway_crosswalk import ENV_IDS, AVAction, CrosswalkEnv, PedestrianAction


def test_ids_registered_with_one_class():
    for env_id, controlled in ENV_IDS.items():
        env = gym.make(env_id)
        assert type(env.unwrapped) is CrosswalkEnv
        assert env.unwrapped.config["controlled"] == controlled
        env.close()


def test_module_prefixed_id_works_without_prior_import():
    code = (
        "import gymnasium, sys; "
        "env = gymnasium.make('highway_crosswalk:crosswalk-v0'); "
        "obs, _ = env.reset(seed=0); print(obs.shape)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "(10,)"


def test_importing_twice_is_silent():
    import importlib

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        highway_crosswalk._register()
        importlib.reload(highway_crosswalk)


def test_spaces():
    assert gym.make("crosswalk-v0").action_space == gym.spaces.Discrete(6)
    assert gym.make("crosswalk-pedestrian-v0").action_space == gym.spaces.Discrete(2)
    multi = gym.make("crosswalk-multi-agent-v0")
    assert multi.action_space == gym.spaces.Tuple((gym.spaces.Discrete(6), gym.spaces.Discrete(2)))
    obs, _ = multi.reset(seed=0)
    assert isinstance(obs, tuple) and len(obs) == 2
    assert all(o.shape == (10,) and o.dtype == np.float32 for o in obs)
    assert [a.name for a in AVAction] == [
        "BRAKE_HARD",
        "BRAKE",
        "BRAKE_SOFT",
        "COAST",
        "ACCELERATE_SOFT",
        "ACCELERATE",
    ]
    assert [a.acceleration for a in AVAction] == [-9.8, -5.8, -3.8, 0.0, 1.0, 3.0]
    assert PedestrianAction.WAIT == 0 and PedestrianAction.WALK == 1


def test_config_keeps_variant_when_overridden():
    env = gym.make("crosswalk-pedestrian-v0", config={"av_noise": 0.1})
    assert env.unwrapped.config["controlled"] == "pedestrian"
    assert env.unwrapped.config["av_noise"] == 0.1


@pytest.mark.parametrize("env_id", list(ENV_IDS))
def test_gymnasium_check_env(env_id):
    env = gym.make(env_id, render_mode="rgb_array")
    with warnings.catch_warnings():
        # Observation bounds are infinite on purpose: the noise is Gaussian.
        warnings.filterwarnings("ignore", message=".*infinity.*")
        check_env(env.unwrapped)
    env.close()


@pytest.mark.parametrize("env_id", list(ENV_IDS))
def test_sb3_check_env(env_id):
    env = gym.make(env_id)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*(Tuple|not based off a numpy array).*")
        sb3_check_env(env.unwrapped)


def test_pettingzoo_conformance():
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*unknown reset option.*")
        parallel_api_test(highway_crosswalk.parallel_env(), num_cycles=300)
    parallel_seed_test(lambda: highway_crosswalk.parallel_env())


def test_pettingzoo_agent_leaves_when_it_arrives():
    env = highway_crosswalk.parallel_env(initial_ttc_range=(4.9, 5.0), pedestrian_noise=0.0)
    env.reset(seed=3)
    # The pedestrian walks at once (TTC >= 3 s); the AV brakes hard and waits.
    seen_solo_av = False
    while env.agents:
        actions = {"av": int(AVAction.BRAKE_HARD), "pedestrian": int(PedestrianAction.WALK)}
        _, rewards, terms, truncs, _ = env.step({a: actions[a] for a in env.agents})
        if "pedestrian" in terms and terms["pedestrian"]:
            assert rewards["pedestrian"] == pytest.approx(-0.01)
        if env.agents == ["av"]:
            seen_solo_av = True
            break
    assert seen_solo_av
    # The AV goes on alone; the pedestrian no longer takes part.
    _, rewards, terms, truncs, _ = env.step({"av": int(AVAction.ACCELERATE)})
    assert set(rewards) == {"av"}


def _rollout(env_id, seed, steps=400, action_seed=0):
    env = gym.make(env_id)
    env.action_space.seed(action_seed)
    obs, info = env.reset(seed=seed)
    trace = [(np.asarray(obs).copy(), None, info)]
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        trace.append((np.asarray(obs).copy(), reward, info))
        if terminated or truncated:
            obs, info = env.reset()
            trace.append((np.asarray(obs).copy(), None, info))
    env.close()
    return trace


def _same(a, b):
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (tuple, list)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, np.ndarray):
        return np.array_equal(a, b)
    return a == b


@pytest.mark.parametrize("env_id", list(ENV_IDS))
def test_same_seed_same_episodes(env_id):
    first, second = _rollout(env_id, seed=7), _rollout(env_id, seed=7)
    assert _same(first, second)


@pytest.mark.parametrize("env_id", list(ENV_IDS))
def test_different_seeds_different_scenarios(env_id):
    scenes = set()
    for seed in range(20):
        env = gym.make(env_id).unwrapped
        env.reset(seed=seed)
        scenes.add(
            (env.street.width, env.side, env.pedestrian.walking_speed, round(env.av.speed, 6))
        )
    assert len(scenes) == 20


def test_step_before_reset_and_after_end_raise(make_env):
    env = make_env("crosswalk-v0", initial_ttc_range=(1.0, 1.0))
    env.reset(seed=0)
    done = False
    while not done:
        _, _, terminated, truncated, _ = env.step(int(AVAction.ACCELERATE))
        done = terminated or truncated
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)


@pytest.mark.parametrize("bad", [6, -1, 2.5, "x", None])
def test_invalid_av_action_raises(make_env, bad):
    env = make_env("crosswalk-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="AV action"):
        env.step(bad)


def test_multi_agent_action_must_be_a_pair(make_env):
    env = make_env("crosswalk-multi-agent-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="pair"):
        env.step(3)


def test_info_keys(make_env):
    env = make_env("crosswalk-v0")
    _, info = env.reset(seed=0)
    for key in (
        "collision",
        "av_arrived",
        "pedestrian_arrived",
        "ttc",
        "av_time_to_goal",
        "pedestrian_time_to_goal",
        "time",
        "agents_rewards",
        "agents_terminated",
    ):
        assert key in info
    _, _, _, _, info = env.step(3)
    assert info["time"] == pytest.approx(0.1)
    assert info["av_action"] == 3 and info["pedestrian_action"] in (0, 1)


def test_reset_options_config_reconfigures(make_env):
    env = make_env("crosswalk-v0")
    env.reset(seed=0, options={"config": {"street_widths": (7.5,)}})
    assert env.street.width == 7.5
    with pytest.raises(ValueError, match="street_width"):
        env.reset(options={"config": {"street_width": (7.5,)}})


def test_action_space_seed_survives_reset():
    env = gym.make("crosswalk-v0")
    env.action_space.seed(5)
    env.reset(seed=0)
    first = [env.action_space.sample() for _ in range(10)]
    env.action_space.seed(5)
    env.reset(seed=1)
    assert [env.action_space.sample() for _ in range(10)] == first


def _info_types(info: dict) -> dict[str, type]:
    return {key: type(value) for key, value in info.items()}


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_infos_keep_their_types_through_whole_episodes(env_id):
    env = gym.make(env_id)
    _, first = env.reset(seed=0)
    types = _info_types(first)
    assert first["av_time_to_goal"] == -1.0 and first["av_action"] == -1
    env.action_space.seed(0)
    for _ in range(400):  # several episodes: arrivals, collisions, timeouts
        _, _, terminated, truncated, info = env.step(env.action_space.sample())
        assert _info_types(info) == types, env_id
        if terminated or truncated:
            if info["av_arrived"]:
                assert info["av_time_to_goal"] > 0
            env.reset()


@pytest.mark.parametrize("mode", ["sync", "async"])
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_gymnasium_vector_envs_run_every_id(env_id, mode):
    envs = gym.make_vec(env_id, num_envs=3, vectorization_mode=mode)
    try:
        envs.reset(seed=0)
        envs.action_space.seed(0)
        for _ in range(120):  # past arrivals and autoresets
            _, rewards, _, _, infos = envs.step(envs.action_space.sample())
            assert rewards.shape == (3,) and np.isfinite(rewards).all()
        assert infos["av_action"].dtype.kind == "i"
        assert infos["av_time_to_goal"].dtype.kind == "f"
    finally:
        envs.close()
