"""The configuration surface: defaults documented, bad keys and values rejected clearly."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from highway_crosswalk import CrosswalkEnv
from highway_crosswalk.envs.config import CONFIG_BY_NAME, CONFIG_KEYS, default_config


def test_every_default_key_is_documented():
    env_defaults = CrosswalkEnv.default_config()
    assert set(env_defaults) == set(CONFIG_BY_NAME)
    for key in CONFIG_KEYS:
        assert key.doc and key.unit
        assert key.check(key.default) is None, key.name


def test_defaults_are_the_papers():
    config = default_config()
    assert config["av_noise"] == 0.05 and config["pedestrian_noise"] == 0.0
    assert config["collision_margin"] == 0.5
    assert config["initial_speed_range"] == (30.0, 50.0)
    assert config["initial_ttc_range"] == (1.0, 5.0)
    assert config["street_widths"] == (6.0, 7.5)
    assert config["walking_speeds"] == (1.16, 1.38, 1.47, 1.53, 1.55)
    assert config["speed_limit"] == 50.0 and config["timeout"] == 15.0
    assert config["policy_frequency"] == config["simulation_frequency"] == 10


def test_unknown_key_names_key_and_suggests():
    with pytest.raises(ValueError, match=r"'av_nosie'.*'av_noise'"):
        gym.make("crosswalk-v0", config={"av_nosie": 0.1})


def test_unknown_key_in_configure():
    env = gym.make("crosswalk-v0").unwrapped
    with pytest.raises(ValueError, match="'other_vehicles_type'"):
        env.configure({"other_vehicles_type": "x"})


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("controlled", "car", "one of"),
        ("av_noise", -0.1, "finite number"),
        ("pedestrian_noise", float("nan"), "finite number"),
        ("collision_margin", "big", "finite number"),
        ("initial_speed_range", (50.0, 30.0), "low <= high"),
        ("initial_ttc_range", (1.0,), "pair"),
        ("street_widths", (), "non-empty"),
        ("walking_speeds", (1.0, -1.0), r"each in \(0.0, 5.0\]"),
        ("sides", ("up",), "left"),
        ("observation_scale", (1.0,) * 9, "10 positive"),
        ("timeout", 0, "finite number"),
        ("av_policy", "greedy", "best_response"),
        ("pedestrian_policy", 42, "predict"),
        ("policy_frequency", 0, r"an integer in \[1, 1000\]"),
        ("normalize_observation", 1, "True or False"),
    ],
)
def test_bad_values_raise(key, value, message):
    with pytest.raises(ValueError, match=message) as error:
        CrosswalkEnv(config={key: value})
    assert repr(key) in str(error.value)


def test_simulation_frequency_is_a_multiple_of_policy_frequency():
    with pytest.raises(ValueError, match="integer multiple"):
        CrosswalkEnv(config={"simulation_frequency": 15})
    CrosswalkEnv(config={"simulation_frequency": 20, "policy_frequency": 20})
    CrosswalkEnv(config={"simulation_frequency": 30})


def test_bad_render_mode():
    with pytest.raises(ValueError, match="render_mode"):
        CrosswalkEnv(render_mode="ascii")


def test_policy_object_accepted():
    class Walker:
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            return 1, state

    env = CrosswalkEnv(config={"pedestrian_policy": Walker()})
    env.reset(seed=0)
    env.step(3)
    assert env.pedestrian.walking


def test_docs_config_table_is_current():
    import pathlib
    import subprocess
    import sys

    root = pathlib.Path(__file__).resolve().parents[1]
    result = subprocess.run(
        [sys.executable, str(root / "docs" / "gen_config_table.py"), "--check"],
        capture_output=True,
        text=True,
    )
    assert result.returncode == 0, result.stderr


_NUMERIC_KEYS = (
    "av_noise", "pedestrian_noise", "ttc_max", "collision_margin", "initial_speed_range",
    "initial_ttc_range", "street_widths", "walking_speeds", "pedestrian_curb_distance",
    "av_goal_distance", "speed_limit", "timeout", "av_step_penalty", "av_collision_penalty",
    "av_speeding_penalty", "pedestrian_step_penalty", "pedestrian_collision_penalty",
)  # fmt: skip
_ANY_NUMBER = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-1e3, 1e3),
    st.integers(-(10**6), 10**6),
    st.sampled_from([np.float32(0.2), np.int64(3), np.float64(1e300)]),
)
_VALUES = st.one_of(
    _ANY_NUMBER,
    st.tuples(_ANY_NUMBER, _ANY_NUMBER),
    st.lists(_ANY_NUMBER, min_size=0, max_size=3).map(tuple),
    st.sampled_from(["abc", None, True, [1, 2]]),
)


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(key=st.sampled_from(_NUMERIC_KEYS), value=_VALUES, seed=st.integers(0, 1000))
def test_any_configuration_runs_finite_episodes_or_is_refused_naming_its_key(key, value, seed):
    env = CrosswalkEnv(config={"controlled": "both"})
    try:
        env.configure({key: value})
    except (ValueError, TypeError) as error:
        assert key in str(error)
        return
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    limit = int(round(env.config["timeout"] * env.config["policy_frequency"]))
    steps = 0
    for _ in range(limit + 1):
        steps += 1
        obs, reward, terminated, truncated, _ = env.step(
            (int(rng.integers(6)), int(rng.integers(2)))
        )
        assert all(np.isfinite(o).all() for o in obs) and np.isfinite(reward), (key, value)
        if terminated or truncated:
            break
    assert terminated or truncated, (key, value)
    assert steps <= limit


def test_configuration_edge_cases_are_refused_or_taken_as_python_numbers():
    env = CrosswalkEnv()
    env.configure({"pedestrian_noise": np.float32(0.25), "policy_frequency": np.int64(10)})
    assert type(env.config["pedestrian_noise"]) is float and env.config["pedestrian_noise"] == 0.25
    for bad, words in [
        ({"street_widths": (1e300,)}, "street_widths"),
        ({"street_widths": (0.001,)}, "street_widths"),
        ({"timeout": 0.01}, "at least one decision step"),
        ({"av_collision_penalty": -10.0}, "av_collision_penalty"),
        ({"ttc_max": 1e300}, "ttc_max"),
        ({"screen_width": 100_000}, r"'screen_width' got 100000; expected an integer in \[1, 8"),
        ({"screen_height": 0}, "screen_height"),
        ({"simulation_frequency": 10**6}, "simulation_frequency"),
    ]:
        with pytest.raises(ValueError, match=words):
            env.configure(bad)
    with pytest.raises(ValueError, match="A configuration is a mapping"):
        env.reset(options={"config": "abc"})


def _episode_steps(env: gym.Env, seed: int = 0) -> int:
    """Steps of one episode of an AV that waits at the start (it never arrives)."""
    env.reset(seed=seed)
    steps, done = 0, False
    while not done:
        _, _, terminated, truncated, _ = env.step(0)  # brake hard: the AV stands
        steps += 1
        done = terminated or truncated
    assert truncated
    return steps


@pytest.mark.parametrize("key", ["duration", "timeout"])
def test_a_key_written_into_env_config_takes_effect_at_the_next_reset(key):
    """highway-env's idiom, ``env.unwrapped.config[key] = value``: the episode length keys
    (``duration``, highway-env's name, and ``timeout``) stay one key."""
    env = gym.make("crosswalk-v0", config={"pedestrian_policy": "ttc_rule", "sides": ("left",)})
    env.unwrapped.config["initial_ttc_range"] = (5.0, 5.0)  # the pedestrian walks, the AV waits
    env.unwrapped.config["pedestrian_curb_distance"] = 30.0  # and walks long
    assert _episode_steps(env) == 150
    env.unwrapped.config[key] = 3
    assert _episode_steps(env) == 30
    assert env.unwrapped.config["duration"] == env.unwrapped.config["timeout"] == 3
    assert _episode_steps(env) == 30  # and stays


@pytest.mark.parametrize(
    ("key", "value"),
    [("bogus", 1), ("pedestrian_noise", "abc"), ("av_nosie", 0.1), ("timeout", 0.01)],
)
def test_a_bad_key_or_value_written_into_env_config_is_refused_at_reset(key, value):
    with pytest.raises(ValueError) as by_configure:
        gym.make("crosswalk-v0").unwrapped.configure({key: value})
    env = gym.make("crosswalk-v0")
    env.reset(seed=0)
    env.unwrapped.config[key] = value
    with pytest.raises(ValueError) as at_reset:
        env.reset(seed=0)
    assert str(at_reset.value) == str(by_configure.value)
    with pytest.raises(ValueError):  # refused at every reset until it is put right
        env.reset(seed=0)


def test_env_config_written_both_duration_keys_or_a_key_removed_is_refused():
    env = gym.make("crosswalk-v0").unwrapped
    env.config["duration"], env.config["timeout"] = 4.0, 5.0
    with pytest.raises(ValueError, match="one key"):
        env.reset(seed=0)
    env.config["duration"] = 5.0
    env.reset(seed=0)
    assert env.config["duration"] == env.config["timeout"] == 5.0
    del env.config["speed_limit"]
    with pytest.raises(ValueError, match=r"\['speed_limit'\] were removed"):
        env.reset(seed=0)
