"""TTC, observation contents, noise model and the absence of inf/NaN."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from highway_crosswalk import AVAction, CrosswalkEnv, Obs
from highway_crosswalk.envs.config import DEFAULT_OBSERVATION_SCALE
from highway_crosswalk.envs.observations import time_to_collision


def test_ttc_signed_and_clipped():
    assert time_to_collision(0.0, -20.0, 10.0, 10.0) == pytest.approx(2.0)
    assert time_to_collision(0.0, 5.0, 10.0, 10.0) == pytest.approx(-0.5)
    assert time_to_collision(0.0, -500.0, 10.0, 10.0) == 10.0
    assert time_to_collision(0.0, 500.0, 10.0, 10.0) == -10.0
    assert time_to_collision(0.0, -1.0, 0.0, 10.0) == 10.0  # standstill before the line
    assert time_to_collision(0.0, 1.0, 0.0, 10.0) == -10.0  # standstill after it
    assert time_to_collision(0.0, 0.0, 0.0, 10.0) == 0.0


def test_true_state_components(make_env):
    env = make_env("crosswalk-v0", normalize_observation=False, av_noise=0.0)
    obs, info = env.reset(seed=3)
    s = env.true_state()
    assert np.allclose(obs, s.astype(np.float32))
    assert s[Obs.TTC] == pytest.approx(info["ttc"])
    assert s[Obs.PEDESTRIAN_SPEED] == 0.0
    assert s[Obs.WALKING_SPEED] == env.pedestrian.walking_speed
    assert s[Obs.AV_SPEED] == env.av.speed
    assert s[Obs.DX] == pytest.approx(-env.av.position[0])
    assert s[Obs.DY] == pytest.approx(env.pedestrian.position[1] - env.street.av_lane_y)
    assert s[Obs.PDTC] == pytest.approx(env.street.width + 1.0)
    assert s[Obs.STREET_WIDTH] == env.street.width
    assert s[Obs.SIDE] == (0.0 if env.side == "left" else 1.0)


def test_scaling_divides_by_documented_constants(make_env):
    raw = make_env("crosswalk-v0", normalize_observation=False, av_noise=0.0)
    scaled = make_env("crosswalk-v0", av_noise=0.0)
    obs_raw, _ = raw.reset(seed=5)
    obs_scaled, _ = scaled.reset(seed=5)
    assert np.allclose(obs_scaled, obs_raw / np.array(DEFAULT_OBSERVATION_SCALE), rtol=1e-6)
    assert np.all(np.abs(obs_scaled) <= 1.0)


@pytest.mark.parametrize("alpha", [0.05, 0.3])
@pytest.mark.parametrize("agent", ["av", "pedestrian"])
def test_noise_spread_matches_alpha(make_env, alpha, agent):
    key = "av_noise" if agent == "av" else "pedestrian_noise"
    env = make_env("crosswalk-multi-agent-v0", normalize_observation=False, **{key: alpha})
    ratios, sides = [], []
    env.reset(seed=0)
    for _ in range(3000):
        s = env.true_state()
        z = env.observe_agent(agent).astype(np.float64)
        nonzero = np.abs(s[:9]) > 1e-3
        ratios.append((z[:9] / np.where(nonzero, s[:9], 1.0) - 1.0)[nonzero])
        sides.append((z[Obs.SIDE], s[Obs.SIDE]))
        _, _, terminated, truncated, _ = env.step((int(AVAction.COAST), 1))
        if terminated or truncated:
            env.reset()
    spread = np.concatenate(ratios)
    assert spread.size > 10000
    # float32 rounding adds ~1e-7 relative error: negligible against alpha.
    assert np.std(spread) == pytest.approx(alpha, rel=0.05)
    assert abs(np.mean(spread)) < 0.02 * alpha + 3 * alpha / np.sqrt(spread.size)
    assert all(z == s for z, s in sides)


def test_each_agent_has_its_own_noise(make_env):
    env = make_env("crosswalk-multi-agent-v0", av_noise=0.0, pedestrian_noise=0.2)
    (obs_av, obs_ped), _ = env.reset(seed=0)
    assert not np.array_equal(obs_av[:9], obs_ped[:9])
    assert np.array_equal(obs_av[9], obs_ped[9])


_configs = st.fixed_dictionaries(
    {
        "av_noise": st.floats(0.0, 1.0),
        "pedestrian_noise": st.floats(0.0, 1.0),
        "collision_margin": st.sampled_from([0.0, 0.5, 1.5, 3.0]),
        "initial_speed_range": st.tuples(st.floats(0.0, 60.0), st.floats(0.0, 60.0))
        .map(sorted)
        .map(tuple),
        "initial_ttc_range": st.tuples(st.floats(0.0, 8.0), st.floats(0.0, 8.0))
        .map(sorted)
        .map(tuple),
        "street_widths": st.lists(st.floats(2.0, 12.0), min_size=1, max_size=3).map(tuple),
        "walking_speeds": st.lists(st.floats(0.1, 3.0), min_size=1, max_size=3).map(tuple),
        "normalize_observation": st.booleans(),
        "controlled": st.sampled_from(["av", "pedestrian", "both"]),
    }
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    config=_configs,
    seed=st.integers(0, 2**31 - 1),
    actions=st.lists(st.integers(0, 11), min_size=1, max_size=200),
)
def test_observations_always_finite(config, seed, actions):
    env = CrosswalkEnv(config=config)
    obs, _ = env.reset(seed=seed)
    observations = [obs]
    for a in actions:
        if config["controlled"] == "both":
            action = (a % 6, a % 2)
        elif config["controlled"] == "av":
            action = a % 6
        else:
            action = a % 2
        obs, reward, terminated, truncated, info = env.step(action)
        observations.append(obs)
        assert np.isfinite(reward) and np.isfinite(info["ttc"])
        if terminated or truncated:
            obs, _ = env.reset()
            observations.append(obs)
    stacked = np.asarray(observations, dtype=np.float64)
    assert np.all(np.isfinite(stacked))
    assert np.all(
        np.abs(stacked[..., Obs.TTC])
        <= 10.0 * (1 + 10 * max(config["av_noise"], config["pedestrian_noise"])) + 1e-6
    )
