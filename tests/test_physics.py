"""Dynamics, goals, timeout and the collision test."""

from __future__ import annotations

import numpy as np
import pytest
from highway_env import utils as hwe_utils

from highway_crosswalk import AVAction, PedestrianAction
from highway_crosswalk.envs.actions import AV_ACCELERATIONS
from highway_crosswalk.envs.road_users import AutonomousVehicle, is_collision

DT = 0.1


class ConstantPolicy:
    """A policy with SB3's predict signature that always returns one action."""

    def __init__(self, action: int) -> None:
        self.action = action

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return np.asarray(self.action), state


def test_av_never_reverses(make_env):
    env = make_env("crosswalk-v0", initial_ttc_range=(5.0, 5.0))
    env.reset(seed=0)
    x, done = env.av.position[0], False
    while not done:
        _, _, terminated, truncated, info = env.step(int(AVAction.BRAKE_HARD))
        assert env.av.speed >= 0.0
        assert env.av.position[0] >= x
        x, done = env.av.position[0], terminated or truncated
    assert env.av.speed == 0.0 and truncated and not terminated


@pytest.mark.parametrize("action", list(AVAction))
@pytest.mark.parametrize("n", [1, 5, 20])
def test_av_speed_after_n_steps(make_env, action, n):
    # Far from the crossing and a pedestrian that never walks: nothing ends the episode early.
    env = make_env(
        "crosswalk-v0", initial_ttc_range=(5.0, 5.0), pedestrian_policy=ConstantPolicy(0)
    )
    env.reset(seed=1)
    v0, x0 = env.av.speed, env.av.position[0]
    expected_x = x0
    speed = v0
    for _ in range(n):
        env.step(int(action))
        expected_x += speed * DT  # highway-env integrates position with the speed before the step
        speed = max(0.0, speed + AV_ACCELERATIONS[action] * DT)
    assert env.av.speed == pytest.approx(min(speed, AutonomousVehicle.MAX_SPEED))
    assert env.av.position[0] == pytest.approx(expected_x)
    assert env.av.position[1] == pytest.approx(env.street.av_lane_y)  # no steering


@pytest.mark.parametrize("seed", range(6))
def test_pedestrian_crossing_time(make_env, seed):
    env = make_env("crosswalk-multi-agent-v0", initial_ttc_range=(5.0, 5.0), pedestrian_noise=0.0)
    env.reset(seed=seed)
    expected = (env.street.width + 1.0) / env.pedestrian.walking_speed
    while env.pedestrian_time_to_goal is None:
        _, _, terminated, truncated, info = env.step(
            (int(AVAction.BRAKE_HARD), int(PedestrianAction.WALK))
        )
        assert not info["collision"]
    assert abs(env.pedestrian_time_to_goal - expected) <= DT + 1e-9
    assert info["pedestrian_arrived"] and info["agents_terminated"][1]
    assert (
        abs(env.pedestrian.position[1] - env.pedestrian.goal_y) < env.pedestrian.walking_speed * DT
    )
    assert env.pedestrian.position[0] == env.street.crossing_x  # straight across


def test_pedestrian_wait_keeps_it_in_place(make_env):
    env = make_env("crosswalk-pedestrian-v0")
    env.reset(seed=0)
    start = env.pedestrian.position.copy()
    for _ in range(10):
        env.step(int(PedestrianAction.WAIT))
    assert np.array_equal(env.pedestrian.position, start)


def test_learning_pedestrian_may_stop_on_the_street(make_env):
    env = make_env("crosswalk-pedestrian-v0", av_policy=ConstantPolicy(int(AVAction.BRAKE_HARD)))
    env.reset(seed=0)
    for _ in range(10):
        env.step(int(PedestrianAction.WALK))
    y = env.pedestrian.position[1]
    obs, *_ = env.step(int(PedestrianAction.WAIT))
    assert env.pedestrian.position[1] == y and env.pedestrian.speed == 0.0


def _walk_then_wait(env, walk_steps: int, wait_steps: int) -> list[float]:
    """The pedestrian's y after each step of ``walk_steps`` walks then ``wait_steps`` waits."""
    ys = []
    for step in range(walk_steps + wait_steps):
        action = PedestrianAction.WALK if step < walk_steps else PedestrianAction.WAIT
        _, _, terminated, truncated, _ = env.step(int(action))
        ys.append(float(env.pedestrian.position[1]))
        if terminated or truncated:
            break
    return ys


@pytest.mark.parametrize("stops", ["sidewalk", "never"])
def test_pedestrian_that_may_not_stop_on_the_street_walks_on_to_its_goal(make_env, stops):
    # from the start 0.5 m behind the curb, 10 walks (1.16-1.55 m) reach the carriageway
    env = make_env(
        "crosswalk-pedestrian-v0",
        av_policy=ConstantPolicy(int(AVAction.BRAKE_HARD)),
        pedestrian_stops=stops,
    )
    env.reset(seed=0)
    ys = _walk_then_wait(env, walk_steps=10, wait_steps=200)
    assert env.street.on_carriageway(ys[9])
    assert env.pedestrian.arrived and env.pedestrian.speed == 0.0
    assert env.pedestrian_time_to_goal == pytest.approx(len(ys) * DT)
    assert np.all(np.abs(np.diff(ys)) > 0.0)  # it never stood still on the way


def test_pedestrian_may_stop_on_the_sidewalk_with_sidewalk_stops(make_env):
    env = make_env(
        "crosswalk-pedestrian-v0",
        av_policy=ConstantPolicy(int(AVAction.BRAKE_HARD)),
        pedestrian_stops="sidewalk",
    )
    env.reset(seed=0)
    ys = _walk_then_wait(env, walk_steps=1, wait_steps=5)  # 0.12-0.16 m: still on the sidewalk
    assert not env.street.on_carriageway(ys[0])
    assert ys[1:] == [ys[0]] * 5 and env.pedestrian.speed == 0.0


def test_pedestrian_that_never_stops_walks_on_from_the_sidewalk(make_env):
    env = make_env(
        "crosswalk-pedestrian-v0",
        av_policy=ConstantPolicy(int(AVAction.BRAKE_HARD)),
        pedestrian_stops="never",
    )
    env.reset(seed=0)
    start = float(env.pedestrian.position[1])
    ys = _walk_then_wait(env, walk_steps=1, wait_steps=3)
    speed = env.pedestrian.walking_speed * env.pedestrian.crossing_direction
    assert ys == pytest.approx([start + speed * DT * k for k in range(1, 5)])


def test_av_goal_is_ten_metres_past_the_line(make_env):
    env = make_env("crosswalk-v0", pedestrian_policy=ConstantPolicy(0))
    env.reset(seed=2)
    terminated = False
    while not terminated:
        before = env.av.position[0]
        _, _, terminated, truncated, info = env.step(int(AVAction.ACCELERATE))
        assert not truncated
    assert info["av_arrived"] and not info["collision"]
    assert before < env.street.crossing_x + 10.0 <= env.av.position[0]
    assert info["av_time_to_goal"] == pytest.approx(env.steps * DT)


def test_timeout_truncates_at_15_seconds(make_env):
    env = make_env("crosswalk-v0", pedestrian_policy=ConstantPolicy(0))
    env.reset(seed=0)
    steps = 0
    while True:
        _, _, terminated, truncated, info = env.step(int(AVAction.BRAKE_HARD))
        steps += 1
        if terminated or truncated:
            break
    assert truncated and not terminated
    assert steps == 150 and info["time"] == pytest.approx(15.0)


@pytest.mark.parametrize("margin", [0.5, 1.5])
def test_collision_boundaries(margin):
    av = np.array([0.0, 0.0])
    half_length, half_width = 2.5 + margin, 1.0 + margin
    eps = 1e-9
    assert is_collision(av, np.array([half_length - eps, 0.0]), margin)
    assert not is_collision(av, np.array([half_length, 0.0]), margin)
    assert is_collision(av, np.array([-half_length + eps, 0.0]), margin)
    assert not is_collision(av, np.array([0.0, half_width]), margin)
    assert is_collision(av, np.array([0.0, -half_width + eps]), margin)
    assert is_collision(av, np.array([half_length - eps, half_width - eps]), margin)
    assert not is_collision(av, np.array([half_length - eps, half_width + eps]), margin)


@pytest.mark.parametrize("margin", [0.5, 1.5])
def test_collision_equals_highway_env_rectangle_overlap(margin):
    rng = np.random.default_rng(0)
    for _ in range(500):
        ped = rng.uniform([-6, -4], [6, 4])
        av_box = hwe_utils.rect_corners(np.zeros(2), 5.0, 2.0, 0.0)
        ped_box = hwe_utils.rect_corners(ped, 2 * margin, 2 * margin, 0.0)
        overlap, _, _ = hwe_utils.are_polygons_intersecting(
            np.vstack([av_box, av_box[:1]]),
            np.vstack([ped_box, ped_box[:1]]),
            np.zeros(2),
            np.zeros(2),
        )
        assert is_collision(np.zeros(2), ped, margin) == overlap


def test_collision_terminates_both(make_env):
    env = make_env(
        "crosswalk-multi-agent-v0", initial_ttc_range=(1.0, 1.0), initial_speed_range=(50.0, 50.0)
    )
    env.reset(seed=0)
    done = False
    while not done:
        _, reward, terminated, truncated, info = env.step(
            (int(AVAction.ACCELERATE), int(PedestrianAction.WALK))
        )
        done = terminated or truncated
    assert info["collision"] and terminated and not truncated
    assert info["agents_terminated"].tolist() == [True, True]
    assert info["agents_rewards"][0] == pytest.approx(
        -0.01 - 10.0 - 0.05 * (env.av.speed - 3 * DT > 50 / 3.6)
    )
    assert info["agents_rewards"][1] == pytest.approx(-10.01)


def test_waiting_pedestrian_on_sidewalk_is_not_hit_with_training_margin(make_env):
    # With eta = 1.5 the grown footprint reaches the near sidewalk (dy = b/4 + 0.5 <= 2.375 m),
    # but only a pedestrian on the carriageway can be hit.
    env = make_env(
        "crosswalk-v0",
        collision_margin=1.5,
        sides=("right",),
        street_widths=(6.0,),
        pedestrian_policy=ConstantPolicy(0),
    )
    env.reset(seed=0)
    assert abs(env.pedestrian.position[1] - env.av.position[1]) < 1.0 + 1.5
    done = False
    while not done:
        _, _, terminated, truncated, info = env.step(int(AVAction.ACCELERATE))
        done = terminated or truncated
    assert info["av_arrived"] and not info["collision"]


def test_rewards(make_env):
    env = make_env("crosswalk-v0", initial_speed_range=(49.0, 49.0), initial_ttc_range=(5.0, 5.0))
    env.reset(seed=0)
    _, reward, *_ = env.step(int(AVAction.ACCELERATE))  # starts the step below the limit
    assert reward == pytest.approx(-0.01)
    _, reward, *_ = env.step(int(AVAction.ACCELERATE))  # 49 km/h + 0.3 m/s > 50 km/h
    assert reward == pytest.approx(-0.06)


def test_arrived_agent_gets_no_more_reward(make_env):
    env = make_env("crosswalk-multi-agent-v0", initial_ttc_range=(5.0, 5.0))
    env.reset(seed=4)
    while not env.pedestrian.arrived:
        env.step((int(AVAction.BRAKE_HARD), int(PedestrianAction.WALK)))
    _, reward, terminated, _, info = env.step((int(AVAction.COAST), int(PedestrianAction.WALK)))
    assert info["agents_rewards"][1] == 0.0 and not terminated
    assert reward == pytest.approx(info["agents_rewards"][0] / 2)
