"""highway-env's configuration contract: ``observation`` / ``action`` types, ``duration``,
``simulation_frequency`` and ``show_trajectories``, with the paper's behaviour as the default."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from highway_crosswalk import AVAction, CrosswalkEnv
from highway_crosswalk.envs.config import ACTION_TYPES, OBSERVATION_TYPES

HIGHWAY_OBSERVATIONS = ("Kinematics", "OccupancyGrid", "GrayscaleObservation", "TimeToCollision")
CONTINUOUS = {"type": "ContinuousAction", "lateral": False}


def _episode(env: gym.Env, actions, seed: int):
    """(rewards, infos without their action keys) of one episode of ``actions``."""
    env.reset(seed=seed)
    rewards, infos = [], []
    for action in actions:
        _, reward, terminated, truncated, info = env.step(action)
        rewards.append(reward)
        # the per-agent (2,) arrays as lists, so that infos compare with ==
        plain = {k: v.tolist() if isinstance(v, np.ndarray) else v for k, v in info.items()}
        infos.append({k: v for k, v in plain.items() if k not in ("action", "av_action")})
        if terminated or truncated:
            break
    return rewards, infos


def test_defaults_name_the_papers_types():
    config = CrosswalkEnv.default_config()
    assert config["observation"] == {"type": "CrosswalkObservation"}
    assert config["action"] == {"type": "CrosswalkAction"}
    assert config["duration"] == config["timeout"] == 15.0
    assert config["show_trajectories"] is False
    env = gym.make("crosswalk-v0", config={"observation": {"type": "CrosswalkObservation"}})
    plain = gym.make("crosswalk-v0")
    assert np.array_equal(env.reset(seed=4)[0], plain.reset(seed=4)[0])
    assert env.action_space == gym.spaces.Discrete(6)


@pytest.mark.parametrize("kind", HIGHWAY_OBSERVATIONS)
def test_highway_env_observation_types(kind):
    env = gym.make("crosswalk-v0", config={"observation": {"type": kind}})
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=1)
    assert env.observation_space.contains(obs)
    for _ in range(20):
        obs, *_ = env.step(AVAction.COAST)
        assert env.observation_space.contains(obs) and np.all(np.isfinite(obs))


@pytest.mark.parametrize("kind", HIGHWAY_OBSERVATIONS)
def test_observation_type_leaves_the_dynamics_alone(kind):
    """The scenario, the rule pedestrian's noisy view and the rewards do not depend on what
    the AV observes."""
    actions = [AVAction.BRAKE_SOFT, AVAction.ACCELERATE] * 80
    config = {"pedestrian_noise": 0.3, "observation": {"type": kind}}
    other = _episode(gym.make("crosswalk-v0", config=config), actions, seed=7)
    base = _episode(gym.make("crosswalk-v0", config={"pedestrian_noise": 0.3}), actions, seed=7)
    assert other == base


#: Every feature a ``Vehicle`` reports; before the pedestrian had its own ``to_dict``, its
#: velocity was zero and its heading missing (NaN).
KINEMATIC_FEATURES = ["presence", "x", "y", "vx", "vy", "heading", "cos_h", "sin_h"]


@pytest.mark.parametrize("normalize", [True, False])
def test_kinematics_reports_the_pedestrians_velocity_and_heading(normalize):
    observation = {"type": "Kinematics", "features": KINEMATIC_FEATURES, "normalize": normalize}
    env = gym.make("crosswalk-v0", config={"observation": {**observation, "vehicles_count": 2}})
    env.action_space.seed(0)
    obs, _ = env.reset(seed=0)
    vy = KINEMATIC_FEATURES.index("vy")
    walking_seen = 0
    for step in range(500):
        assert not np.isnan(obs).any() and env.observation_space.contains(obs), step
        ped = env.unwrapped.pedestrian
        if not normalize and ped.walking and not ped.arrived:
            # the AV drives along +x: the pedestrian's vy relative to it is its own
            assert obs[1, vy] == pytest.approx(ped.crossing_direction * ped.walking_speed)
            speeds = np.asarray(env.unwrapped.config["walking_speeds"])
            assert np.abs(speeds - abs(obs[1, vy])).min() < 1e-5  # e.g. -1.47 m/s
            walking_seen += 1
        obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            obs, _ = env.reset()
    assert normalize or walking_seen > 10


def test_grayscale_arguments_and_fresh_stack_each_episode():
    env = gym.make(
        "crosswalk-v0",
        config={"observation": {"type": "GrayscaleObservation", "stack_size": 2}},
    )
    obs, _ = env.reset(seed=0)
    assert obs.shape == (2, 128, 64) and not obs[0].any() and obs[1].any()
    env.step(AVAction.COAST)
    obs, _ = env.reset(seed=0)
    assert not obs[0].any()


def test_time_to_collision_sees_the_pedestrian_in_the_avs_lane():
    env = gym.make(
        "crosswalk-v0",
        config={"observation": {"type": "TimeToCollision"}, "initial_ttc_range": (4.5, 5.0)},
    )
    obs, _ = env.reset(seed=0)  # the pedestrian starts on the right, next to the AV's lane
    assert obs.shape == (3, 3, 100)
    assert obs[:, 1, :].sum() > 0  # the middle lane is the AV's
    av = env.unwrapped.av
    assert av.index_to_speed(av.speed_index) == pytest.approx(av.speed, abs=1.25)


def test_unknown_types_name_the_allowed_ones():
    with pytest.raises(ValueError, match="Kinematics.*TimeToCollision"):
        gym.make("crosswalk-v0", config={"observation": {"type": "Lidar"}})
    with pytest.raises(ValueError, match="ContinuousAction"):
        gym.make("crosswalk-v0", config={"action": {"type": "DiscreteMetaAction"}})
    with pytest.raises(ValueError, match="'observation'"):
        gym.make("crosswalk-v0", config={"observation": "Kinematics"})
    assert OBSERVATION_TYPES[0] == "CrosswalkObservation" and ACTION_TYPES[0] == "CrosswalkAction"


@pytest.mark.parametrize("env_id", ["crosswalk-pedestrian-v0", "crosswalk-multi-agent-v0"])
def test_other_ids_take_the_papers_types_only(env_id):
    with pytest.raises(ValueError, match="only crosswalk-v0"):
        gym.make(env_id, config={"observation": {"type": "Kinematics"}})
    with pytest.raises(ValueError, match="only crosswalk-v0"):
        gym.make(env_id, config={"action": CONTINUOUS})
    env = gym.make(env_id, config={"action": {"type": "CrosswalkAction"}})
    env.reset(seed=0)


def test_continuous_action_is_the_papers_acceleration_range():
    env = gym.make("crosswalk-v0", config={"action": CONTINUOUS})
    check_env(env.unwrapped, skip_render_check=True)
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    env.reset(seed=0)
    for action, acceleration in [(-1.0, -9.8), (1.0, 3.0), (7.0, 3.0), (-0.5, -6.6)]:
        _, _, _, _, info = env.step(np.array([action], dtype=np.float32))
        assert info["av_action"] == pytest.approx(acceleration)
    with pytest.raises(ValueError, match="finite number"):
        env.step(np.array([np.nan]))
    with pytest.raises(ValueError, match="finite number"):
        env.step(np.zeros(2))


def test_continuous_action_episodes_with_random_actions():
    env = gym.make("crosswalk-v0", config={"action": CONTINUOUS})
    env.action_space.seed(0)
    for seed in range(3):
        _, info = env.reset(seed=seed)
        assert np.isnan(info["av_action"])
        done = False
        while not done:
            _, reward, terminated, truncated, info = env.step(env.action_space.sample())
            assert -9.8 <= info["av_action"] <= 3.0 and info["av_speed"] >= 0.0
            done = terminated or truncated


def test_continuous_action_narrower_range_and_refusals():
    narrow = {**CONTINUOUS, "acceleration_range": (-5.0, 2.0)}
    env = gym.make("crosswalk-v0", config={"action": narrow})
    env.reset(seed=0)
    assert env.step(np.array([-1.0]))[4]["av_action"] == pytest.approx(-5.0)
    for bad, message in [
        ({**CONTINUOUS, "lateral": True}, "never steers"),
        ({**CONTINUOUS, "acceleration_range": (-12.0, 3.0)}, "paper's"),
        ({**CONTINUOUS, "dynamical": True}, "dynamics"),
        ({**CONTINUOUS, "clip": False}, r"'clip': True.*past the paper's \[-9.8, 3.0\]"),
    ]:
        with pytest.raises(ValueError, match=message):
            gym.make("crosswalk-v0", config={"action": bad})
    # lateral left out means no steering, as the scenario's AV never steers
    gym.make("crosswalk-v0", config={"action": {"type": "ContinuousAction"}}).reset(seed=0)
    # clip: True (the default) said aloud keeps an action of 2 at the paper's strongest 3 m/s^2
    env = gym.make("crosswalk-v0", config={"action": {**CONTINUOUS, "clip": True}})
    env.reset(seed=0)
    assert env.step(np.array([2.0]))[4]["av_action"] == pytest.approx(3.0)
    with pytest.raises(ValueError, match="'clip'"):  # nor later, through reset's options
        env.reset(options={"config": {"action": {**CONTINUOUS, "clip": False}}})


def test_sb3_checks_and_drives_the_continuous_av():
    sb3 = pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make("crosswalk-v0", config={"action": CONTINUOUS})
    sb3_check_env(env, warn=False)
    model = sb3.SAC("MlpPolicy", env, learning_starts=16, batch_size=16, seed=0, device="cpu")
    model.learn(40)
    action, _ = model.predict(env.reset(seed=0)[0], deterministic=True)
    assert env.action_space.contains(action)


def test_duration_is_the_timeout_in_seconds():
    env = gym.make(
        "crosswalk-v0",
        config={"duration": 2.0, "initial_speed_range": (0.0, 0.0), "initial_ttc_range": (5, 5)},
    )
    assert env.unwrapped.config["timeout"] == 2.0
    env.reset(seed=0)
    steps, truncated = 0, False
    while not truncated:
        *_, truncated, info = env.step(AVAction.COAST)
        steps += 1
    assert steps == 20 and info["time"] == pytest.approx(2.0)
    env.unwrapped.configure({"timeout": 3.0})
    assert env.unwrapped.config["duration"] == 3.0
    # a whole configuration with one of the two changed keeps the changed one
    env.unwrapped.configure({**env.unwrapped.config, "duration": 4.0})
    assert env.unwrapped.config["timeout"] == 4.0
    with pytest.raises(ValueError, match="one key"):
        env.unwrapped.configure({"duration": 5.0, "timeout": 6.0})


def test_simulation_frequency_multiple_integrates_finer():
    coarse = gym.make("crosswalk-v0")
    fine = gym.make("crosswalk-v0", config={"simulation_frequency": 30})
    for env in (coarse, fine):
        env.reset(seed=3)
    for action in [AVAction.COAST] * 5 + [AVAction.BRAKE] * 5:
        obs_c, r_c, *_, info_c = coarse.step(action)
        obs_f, r_f, *_, info_f = fine.step(action)
        assert r_c == r_f and info_f["time"] == info_c["time"]
        # the same speeds; positions differ by the finer Euler steps only
        assert info_f["av_speed"] == pytest.approx(info_c["av_speed"])
        assert fine.unwrapped.av.position[0] == pytest.approx(
            coarse.unwrapped.av.position[0], abs=0.2
        )
    done = False
    while not done:
        *_, terminated, truncated, _ = fine.step(AVAction.ACCELERATE)
        done = terminated or truncated


def test_show_trajectories_draws_the_history():
    frames = {}
    for show in (False, True):
        env = gym.make("crosswalk-v0", config={"show_trajectories": show}, render_mode="rgb_array")
        env.reset(seed=2)
        for _ in range(15):
            env.step(AVAction.COAST)
        frames[show] = env.render()
        assert len(env.unwrapped.av.history) == (15 if show else 0)
        assert frames[show].std() > 0  # not blank
    assert not np.array_equal(frames[False], frames[True])


#: What an env pickled before highway-env's configuration keys lacked (a fleet checkpoint of
#: that version holds its envs mid-episode).
_NEW_CONFIG_KEYS = ("observation", "action", "duration", "show_trajectories")
_NEW_STATE = ("_continuous", "_paper_observation", "_sim_dt", "_frames")


@pytest.mark.parametrize("controlled", ["av", "both"])
def test_an_env_pickled_before_the_configuration_keys_plays_on_as_it_would(controlled) -> None:
    import pickle

    env = CrosswalkEnv(config={"controlled": controlled, "pedestrian_noise": 0.2})
    env.reset(seed=3)
    action = AVAction.ACCELERATE_SOFT if controlled == "av" else (AVAction.ACCELERATE_SOFT, 0)
    for _ in range(5):
        env.step(action)
    current = pickle.loads(pickle.dumps(env))
    old = pickle.loads(pickle.dumps(env))
    for key in _NEW_CONFIG_KEYS:
        del old.config[key]
    for name in _NEW_STATE:
        del old.__dict__[name]
    old._spaces_for = controlled  # the earlier key: `controlled` alone
    upgraded = pickle.loads(pickle.dumps(old))
    assert set(_NEW_CONFIG_KEYS) <= set(upgraded.config)
    for _ in range(200):  # on past the episode's end and through a reset
        a, b = current.step(action), upgraded.step(action)
        np.testing.assert_array_equal(a[0], b[0])
        assert a[1:4] == b[1:4]
        if a[2] or a[3]:
            np.testing.assert_array_equal(current.reset(seed=4)[0], upgraded.reset(seed=4)[0])
