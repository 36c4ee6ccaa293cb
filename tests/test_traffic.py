"""Other traffic on the street: IDM vehicles ahead and oncoming, what they hide, who sees them,
what they hit, the AV's vehicle slots and the cautious rule behind a leader."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import shapely

import highway_crosswalk  # noqa: F401
from highway_crosswalk.envs.actions import AVAction, PedestrianAction
from highway_crosswalk.envs.observations import (
    VEHICLE_FEATURE_SCALE,
    AVFeature,
    Obs,
    SlotObservation,
    VehicleFeature,
)
from highway_crosswalk.envs.occlusion import DRIVER_EYE
from highway_crosswalk.envs.rules import CautiousAV, PedestrianTTCRule, WalkAtOncePedestrian
from highway_crosswalk.envs.street import is_default_street, street_scene
from highway_crosswalk.envs.traffic import TrafficVehicle, has_traffic

_WALK, _WAIT = int(PedestrianAction.WALK), int(PedestrianAction.WAIT)


def observe(pedestrians: int = 1, vehicles: int | None = None) -> dict:
    observation = {"type": "CrosswalkObservation", "pedestrians_count": pedestrians}
    if vehicles is not None:
        observation["vehicles_count"] = vehicles
    return observation


#: A constructed street: 6 m wide, the AV 40 m before the line at 36 km/h, one pedestrian at
#: the line, no noise, physical observations.
ROAD = {
    "street_widths": (6.0,),
    "initial_speed_range": (36.0, 36.0),
    "initial_ttc_range": (4.0, 4.0),
    "observation": observe(1, 3),
    "av_noise": 0.0,
    "normalize_observation": False,
}


def traffic(**entries) -> dict:
    """A ``traffic`` value of fixed speed and gap (ranges of one value)."""
    speed = entries.pop("speed", 36.0)
    gap = entries.pop("gap", 10.0)
    return {"speed_range": (speed, speed), "gap_range": (gap, gap), **entries}


class Waits:
    """A pedestrian policy that always waits (SB3's predict)."""

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(observation)
        actions = np.full(1 if obs.ndim == 1 else len(obs), _WAIT, dtype=np.int64)
        return (actions[0] if obs.ndim == 1 else actions), state


def make(config: dict, env_id: str = "crosswalk-v0", **kwargs):
    env = gym.make(env_id, config=config, **kwargs)
    return env, env.unwrapped


def vehicle_slot(obs: np.ndarray, slots: SlotObservation, index: int) -> np.ndarray:
    start = slots.vehicles_start + index * len(VehicleFeature)
    return obs[start : start + len(VehicleFeature)]


def overlap(a, b) -> bool:
    return bool(
        abs(a.position[0] - b.position[0]) < (a.LENGTH + b.LENGTH) / 2
        and abs(a.position[1] - b.position[1]) < (a.WIDTH + b.WIDTH) / 2
    )


# ----------------------------------------------------------------- configuration


@pytest.mark.parametrize(
    "update, words",
    [
        ({"traffic": {"ahaed": 1}}, "unknown: ['ahaed']"),
        ({"traffic": {"ahead": 5}}, "'ahead' to be an integer in [0, 4]"),
        ({"traffic": {"oncoming": 1.5}}, "'oncoming' to be an integer in [0, 4]"),
        ({"traffic": {"speed_range": (50.0, 30.0)}}, "'speed_range' to be a pair"),
        ({"traffic": {"gap_range": (0.0, 10.0)}}, "'gap_range' to be a pair"),
        ({"traffic": [1, 2]}, "a dict with keys from"),
        ({"traffic": {"ahead": 1}}, "give the AV slots"),
        ({"observation": {"type": "CrosswalkObservation", "vehicles_count": 2}}, "only with"),
        ({"observation": observe(1, 9)}, "'vehicles_count' (vehicle slots) that is an integer"),
        ({"observation": observe(1, True)}, "'vehicles_count'"),
    ],
)
def test_bad_traffic_config_names_the_problem(update, words):
    with pytest.raises(ValueError, match="Configuration key") as error:
        gym.make("crosswalk-v0", config=update)
    assert words in str(error.value)


def test_traffic_makes_a_street_beyond_the_papers():
    env = gym.make("crosswalk-v0").unwrapped
    assert is_default_street(env.config) and not has_traffic(env.config)
    busy = {**env.config, "traffic": {"oncoming": 1}}
    assert has_traffic(busy) and not is_default_street(busy)
    assert is_default_street({**env.config, "traffic": {"ahead": 0, "oncoming": 0}})


# ----------------------------------------------------------------- no traffic, no change


def test_without_traffic_nothing_is_drawn_and_nothing_changes():
    urban = street_scene("urban-v1")
    quiet = {**urban, "traffic": {"ahead": 0, "oncoming": 0, "speed_range": (10.0, 20.0)}}
    runs = []
    for config in (urban, quiet):
        env, raw = make(config)
        env.reset(seed=3)
        state = raw.np_random.bit_generator.state
        trajectory = [env.step(int(AVAction.COAST))[0] for _ in range(20)]
        runs.append((state, np.array(trajectory), [v for v in raw.road.vehicles]))
    (state_a, obs_a, vehicles_a), (state_b, obs_b, vehicles_b) = runs
    assert state_a == state_b
    np.testing.assert_array_equal(obs_a, obs_b)
    assert not any(isinstance(v, TrafficVehicle) for v in vehicles_a + vehicles_b)


def test_traffic_is_drawn_last_from_the_envs_generator():
    urban = street_scene("urban-v1")
    busy = {**urban, "traffic": {"ahead": 2, "oncoming": 2}}
    plain, with_cars = make(urban)[1], make(busy)[1]
    plain.reset(seed=5)
    with_cars.reset(seed=5)
    # the layout and the AV's start are those of the street without traffic
    assert plain.av.position.tolist() == with_cars.av.position.tolist()
    assert [p.position.tolist() for p in plain.pedestrians] == [
        p.position.tolist() for p in with_cars.pedestrians
    ]
    assert [c.box for c in plain.scene.parked_cars] == [c.box for c in with_cars.scene.parked_cars]
    assert len(with_cars.scene.traffic) == 4
    again = make(busy)[1]
    again.reset(seed=5)
    assert [c.position.tolist() for c in again.scene.traffic] == [
        c.position.tolist() for c in with_cars.scene.traffic
    ]
    assert [c.target_speed for c in again.scene.traffic] == [
        c.target_speed for c in with_cars.scene.traffic
    ]


def test_vehicles_start_where_the_gaps_put_them():
    env, raw = make({**ROAD, "traffic": traffic(ahead=2, oncoming=2, gap=12.0)})
    env.reset(seed=0)
    ahead_0, ahead_1, oncoming_0, oncoming_1 = raw.scene.traffic
    av_front = raw.av.position[0] + raw.av.LENGTH / 2
    assert ahead_0.position[0] - ahead_0.LENGTH / 2 == pytest.approx(av_front + 12.0)
    assert ahead_1.position[0] - ahead_0.position[0] == pytest.approx(5.0 + 12.0)
    assert oncoming_0.position[0] - oncoming_0.LENGTH / 2 == pytest.approx(12.0)  # the line
    assert oncoming_1.position[0] - oncoming_0.position[0] == pytest.approx(5.0 + 12.0)
    assert [c.lane_y for c in raw.scene.traffic] == [4.5, 4.5, 1.5, 1.5]
    assert all(c.speed == pytest.approx(10.0) == c.target_speed for c in raw.scene.traffic)
    assert all(c in raw.road.vehicles for c in raw.scene.traffic)


# ----------------------------------------------------------------- driving


def test_vehicles_ahead_keep_idm_spacing_and_never_reverse():
    # four cars, close and of different speeds: the faster ones close up and follow
    config = {
        **ROAD,
        "initial_ttc_range": (1.0, 1.0),
        "traffic": {"ahead": 4, "speed_range": (20.0, 50.0), "gap_range": (3.0, 8.0)},
    }
    env, raw = make(config)
    for seed in range(4):
        env.reset(seed=seed)
        cars = raw.scene.traffic
        for _ in range(150):
            _, _, terminated, truncated, _ = env.step(int(AVAction.BRAKE_HARD))
            assert all(car.speed >= 0.0 for car in cars)
            assert all(car.position[1] == 4.5 and car.heading == 0.0 for car in cars)
            for a, b in zip(cars, cars[1:], strict=False):
                assert b.position[0] - a.position[0] > 5.0  # bumper to bumper, never overlapping
            if terminated or truncated:
                break
        gaps = np.diff([car.position[0] for car in cars])
        assert gaps.min() > 5.0 + 1.0  # IDM keeps a gap (5 m of it at a stop)


def test_a_vehicle_stops_behind_a_standing_pedestrian_in_its_lane():
    config = {**ROAD, "traffic": traffic(ahead=1, gap=10.0), "pedestrian_policy": Waits()}
    env, raw = make(config)
    env.reset(seed=0)
    ped, car = raw.pedestrian, raw.scene.traffic[0]
    ped.position[1] = raw.street.av_lane_y  # standing in the middle of the AV's lane
    for _ in range(100):
        _, _, terminated, truncated, info = env.step(int(AVAction.BRAKE_HARD))
        assert not info["traffic_collision"] and not terminated
        assert car.leader() is ped
    assert car.speed == 0.0
    front = car.position[0] + car.LENGTH / 2
    assert 0.0 < ped.position[0] - front < 10.0  # stopped behind it, short of it


def test_a_vehicle_drives_past_a_pedestrian_waiting_at_the_curb():
    config = {**ROAD, "traffic": traffic(ahead=1, gap=10.0), "pedestrian_policy": Waits()}
    env, raw = make(config)
    env.reset(seed=0)
    car = raw.scene.traffic[0]
    for _ in range(40):
        env.step(int(AVAction.BRAKE_HARD))
    assert car.speed == pytest.approx(10.0) and car.position[0] > raw.pedestrian.position[0]


def test_oncoming_vehicles_drive_along_minus_x_in_the_other_lane():
    config = {**ROAD, "traffic": traffic(oncoming=2, gap=20.0), "pedestrian_policy": Waits()}
    env, raw = make(config)
    env.reset(seed=0)
    cars = raw.scene.traffic
    before = [car.position[0] for car in cars]
    for _ in range(10):
        env.step(int(AVAction.BRAKE_HARD))
    after = [car.position[0] for car in cars]
    # the first at its 36 km/h, the second behind it (IDM: it keeps its distance)
    assert before[0] - after[0] == pytest.approx(10.0)
    assert 0.0 < before[1] - after[1] <= 10.0
    assert all(car.position[1] == 1.5 and car.travel == -1 for car in cars)
    assert all(car.state[2] == -car.speed and car.state[3] == 0.0 for car in cars)


# ----------------------------------------------------------------- sight


def test_a_vehicle_ahead_hides_a_pedestrian_behind_it():
    # the car ahead stands between the AV's driver and a pedestrian on the right sidewalk;
    # one on the left sidewalk is in the open (the test's own shapely sight lines agree)
    config = {
        **ROAD,
        "sides": ("right",),
        "pedestrians": {"count": 2, "x": [0.0, 0.0]},
        "observation": observe(2, 1),
        "traffic": traffic(ahead=1, gap=10.0),
        "pedestrian_policy": Waits(),
    }
    env, raw = make(config)
    _, info = env.reset(seed=0)
    right, left = raw.pedestrians
    left.position[1] = -0.5  # move it to the other sidewalk and look again
    raw._observe_all()
    eye = raw.av.position + np.array(DRIVER_EYE)
    car = shapely.box(*raw.scene.traffic[0].box)
    assert shapely.LineString([eye, right.position]).intersects(car)
    assert not shapely.LineString([eye, left.position]).intersects(car)
    assert list(raw.scene.visible) == [False, True]
    # and the hidden pedestrian's view is of the car it sees, not of the AV it cannot
    assert raw.scene.viewed[0] == 0 and raw.scene.views[0][Obs.AV_SPEED] == pytest.approx(10.0)
    assert raw.scene.views[0][Obs.DX] == pytest.approx(-(raw.scene.traffic[0].position[0]))
    open_config = {**config, "occlusion": False}
    env, raw = make(open_config)
    _, info = env.reset(seed=0)
    assert list(info["pedestrians_visible"]) == [True, True]


# ----------------------------------------------------------------- pedestrians and traffic


#: The AV 6 s (60 m) before the line; one oncoming car 10 m past it at 36 km/h, reaching the
#: line in 1.25 s; one pedestrian on the left sidewalk, whose lane the car drives in.
GAP = {
    **ROAD,
    "sides": ("left",),
    "initial_ttc_range": (6.0, 6.0),
    "traffic": traffic(oncoming=1, gap=10.0),
}


def test_a_pedestrian_views_the_vehicle_that_arrives_first():
    env, raw = make(GAP)
    env.reset(seed=0)
    scene, car = raw.scene, raw.scene.traffic[0]
    view = scene.views[0]
    assert scene.viewed[0] == 0 and scene.sees_traffic[0, 0] and scene.visible[0]
    # the oncoming car, 12.5 m from the pedestrian's point at 10 m/s, in its own frame
    assert view[Obs.TTC] == pytest.approx(1.25)
    assert view[Obs.DX] == pytest.approx(car.position[0] - 0.0)
    assert view[Obs.DY] == pytest.approx(-(raw.pedestrian.position[1] - 1.5))
    assert view[Obs.AV_SPEED] == pytest.approx(10.0)
    # once it has passed, the view is the AV's again
    for _ in range(30):
        env.step(int(AVAction.COAST))
    assert scene.viewed[0] == -1
    dx = raw.pedestrian.position[0] - raw.av.position[0]
    assert scene.views[0][Obs.DX] == pytest.approx(dx)


def test_the_ttc_rule_pedestrian_waits_for_a_gap_in_traffic():
    alone = {**GAP, "traffic": traffic(oncoming=1, gap=400.0)}  # a car far away
    env, raw = make(alone)
    env.reset(seed=0)
    env.step(int(AVAction.COAST))
    assert raw.pedestrian.walking  # the AV alone, 6 s away: it walks at once
    env, raw = make(GAP)
    env.reset(seed=0)
    car, ped = raw.scene.traffic[0], raw.pedestrian
    for _ in range(100):
        seen_at = car.position[0]  # where the pedestrian saw it before it decided
        _, _, terminated, truncated, info = env.step(int(AVAction.BRAKE_HARD))
        assert not info["traffic_collision"]
        if ped.walking:
            break
        # waiting while the car comes or is over its path (its rear, grown by eta, not past)
        assert seen_at + car.LENGTH / 2 + 0.5 > ped.position[0]
    # it walks once the car has passed
    assert ped.walking and car.position[0] + car.LENGTH / 2 < ped.position[0]


def test_the_av_rear_ending_a_slow_car_is_its_collision():
    config = {**ROAD, "traffic": traffic(ahead=1, speed=10.0, gap=5.0)}
    env, raw = make(config)
    env.reset(seed=0)
    for _ in range(50):
        _, reward, terminated, truncated, info = env.step(int(AVAction.ACCELERATE))
        if terminated or truncated:
            break
    assert terminated and info["collision"] and raw.collision and info["crashed"]
    assert info["hit_vehicle"] == 0 and info["hit_pedestrian"] == -1
    assert not info["traffic_collision"]
    assert overlap(raw.av, raw.scene.traffic[0])
    assert reward == pytest.approx(-0.01 - 10.0, abs=0.06)


def test_a_car_hitting_a_pedestrian_ends_the_episode_but_is_not_the_avs_collision():
    # the pedestrian walks out at once in front of an oncoming car 8 m away at 50 km/h
    config = {
        **GAP,
        "initial_ttc_range": (5.0, 5.0),
        "traffic": traffic(oncoming=1, speed=50.0, gap=8.0),
        "pedestrian_policy": WalkAtOncePedestrian(),
    }
    env, raw = make(config)
    env.reset(seed=0)
    for _ in range(30):
        _, reward, terminated, truncated, info = env.step(int(AVAction.BRAKE_HARD))
        if terminated or truncated:
            break
    assert terminated and info["traffic_collision"] and info["traffic_hit_pedestrian"] == 0
    assert not info["collision"] and not raw.collision and raw.traffic_collision
    assert reward == pytest.approx(-0.01)  # not the AV's penalty
    assert info["agents_terminated"].all()
    # the controlled pedestrian hit by traffic is penalised as for any collision
    env, raw = make({**config, "av_policy": "cautious"}, "crosswalk-pedestrian-v0")
    env.reset(seed=0)
    for _ in range(30):
        _, reward, terminated, truncated, info = env.step(_WALK)
        if terminated or truncated:
            break
    assert info["traffic_collision"] and reward == pytest.approx(-0.01 - 10.0)


def test_a_walking_pedestrian_halts_beside_a_car_in_its_way():
    # a car over the pedestrian's path, too close to stop for it: the pedestrian, walking
    # whatever it sees, halts beside the car (its point out of the grown footprint) until the
    # car has passed, then walks on; the car drives on past it
    config = {
        **GAP,
        "traffic": traffic(oncoming=1, gap=1.0, speed=7.2),
        "pedestrian_policy": WalkAtOncePedestrian(),
    }
    env, raw = make(config)
    env.reset(seed=0)
    car, ped = raw.scene.traffic[0], raw.pedestrian
    car.position[0] = ped.position[0] + 1.0  # its front is past the pedestrian's point
    margin = raw.config["collision_margin"]
    halted = 0
    for _ in range(60):
        y = ped.position[1]
        _, _, terminated, truncated, info = env.step(int(AVAction.BRAKE_HARD))
        assert not info["traffic_collision"]
        if ped.position[1] == y and ped.walking:
            halted += 1
            assert ped.position[1] <= car.position[1] - car.WIDTH / 2 - margin
        if ped.position[1] > 3.0:
            break
    assert halted > 0 and ped.position[1] > 3.0  # it crossed the car's lane after the car
    assert car.position[0] + car.LENGTH / 2 < ped.position[0] and car.speed > 0.0


# ----------------------------------------------------------------- what the AV observes


def test_vehicle_slots_hold_the_nearest_vehicles_first():
    config = {**ROAD, "observation": observe(1, 4), "traffic": traffic(ahead=1, oncoming=2)}
    env, raw = make(config)
    obs, _ = env.reset(seed=0)
    slots = raw.scene.slots
    assert obs.shape == (4 + 8 + 4 * 5,) == env.observation_space.shape
    av = raw.av.position
    cars = sorted(raw.scene.traffic, key=lambda c: np.hypot(*(c.position - av)))
    for k, car in enumerate(cars):
        presence, dx, dy, vx, vy = vehicle_slot(obs, slots, k)
        assert presence == 1.0 and vy == 0.0
        assert (dx, dy) == pytest.approx(tuple(car.position - av), rel=1e-6)
        assert vx == pytest.approx(car.travel * car.speed)
    assert not vehicle_slot(obs, slots, 3).any()  # an absent slot is zeroed
    # scaled by fixed constants; with noise, presence stays exact
    noisy = {**config, "normalize_observation": True, "av_noise": 0.3}
    env, raw = make(noisy)
    scaled, _ = env.reset(seed=0)
    assert raw.scene.slots.scale[slots.vehicles_start :][:5].tolist() == list(VEHICLE_FEATURE_SCALE)
    assert [vehicle_slot(scaled, slots, k)[0] for k in range(4)] == [1.0, 1.0, 1.0, 0.0]
    relative = vehicle_slot(scaled, slots, 0)[1] * 80.0 / vehicle_slot(obs, slots, 0)[1]
    assert relative != pytest.approx(1.0, abs=1e-6)  # dx is noisy


def test_cautious_rule_follows_the_vehicle_ahead_in_its_lane():
    slots = SlotObservation(1, vehicles=2)
    rule = CautiousAV(slots, normalized=False)
    obs = np.zeros(slots.size)
    obs[: len(AVFeature)] = (13.0, 0.0, 6.0, 80.0)
    assert rule.target_speed(obs[None])[0] == pytest.approx(50 / 3.6)
    leader = obs.copy()
    start = slots.vehicles_start
    leader[start : start + 5] = (1.0, 15.0, 0.0, 5.0, 0.0)  # 15 m ahead at 5 m/s
    following = rule.target_speed(leader[None])[0]
    assert following < 13.0 and rule.predict(leader)[0] == int(AVAction.BRAKE_HARD)
    other_lane = leader.copy()
    other_lane[start + VehicleFeature.DY] = -3.0  # oncoming lane: not followed
    assert rule.target_speed(other_lane[None])[0] == pytest.approx(50 / 3.6)
    behind = leader.copy()
    behind[start + VehicleFeature.DX] = -15.0
    assert rule.target_speed(behind[None])[0] == pytest.approx(50 / 3.6)
    # and without vehicle slots it is the rule it was
    plain = CautiousAV(SlotObservation(1), normalized=False)
    assert plain.target_speed(obs[None, : plain.slots.size])[0] == pytest.approx(50 / 3.6)


def test_cautious_av_follows_a_slow_leader_without_collision():
    # a car 5 to 10 m ahead at 10 to 15 km/h: the rule with vehicle slots follows it, the same
    # rule blind to traffic (no vehicle slots) rear-ends it every time
    config = {
        **street_scene("urban-v1"),
        "observation": observe(3, 2),
        "traffic": {"ahead": 1, "oncoming": 1, "speed_range": (10.0, 15.0), "gap_range": (5, 10)},
    }
    env, raw = make(config)
    seeing = CautiousAV.from_config(raw.config)
    blind = CautiousAV(SlotObservation(3))
    for rule in (seeing, blind):
        for seed in range(4):
            obs, _ = env.reset(seed=seed)
            leader = raw.scene.traffic[0]
            while True:
                obs, _, terminated, truncated, info = env.step(rule.act_one(obs[: rule.slots.size]))
                if terminated or truncated:
                    break
            if rule is seeing:
                assert info["hit_vehicle"] == -1 and not overlap(raw.av, leader)
            else:
                assert info["collision"] and info["hit_vehicle"] == 0


# ----------------------------------------------------------------- engines and frames


def test_the_vector_engine_refuses_traffic():
    for config in (
        {"traffic": {"ahead": 1}, "observation": observe(1)},
        {"pedestrians": {"count": 2}, "observation": observe(2, 1)},
    ):
        with pytest.raises(ValueError, match="reference env"):
            gym.make_vec("crosswalk-v0", num_envs=2, config=config)


def test_evaluation_counts_the_avs_collisions_only():
    # a parked car hides an oncoming car (10 m past the line at 50 km/h) from a pedestrian
    # who sees the AV 6 s away: the TTC rule walks, the car cannot stop, the AV is far
    from highway_crosswalk import evaluate

    hidden_car = {
        "street_widths": (6.0,),
        "sides": ("left",),
        "walking_speeds": (1.5,),
        "initial_speed_range": (36.0, 36.0),
        "initial_ttc_range": (6.0, 6.0),
        "pedestrians": {"count": 1, "x": [0.0]},
        "parked_cars": {"left": [3.0]},
        "traffic": traffic(oncoming=1, speed=50.0, gap=10.0),
        "observation": observe(1, 1),
    }
    result = evaluate("X", ped_noise=0.0, episodes=3, progress=False, env_config=hidden_car)
    # every episode ended by the traffic collision: not the AV's, not a timeout, no arrival
    assert (result.collisions, result.timeouts, result.av_arrivals) == (0, 0, 0)
    env, raw = make(hidden_car, "crosswalk-multi-agent-v0")
    (av_obs, ped_obs), _ = env.reset(seed=0)
    assert not raw.scene.sees_traffic[0, 0] and raw.scene.visible[0]
    av_rule, ped_rule = (
        CautiousAV.from_config(raw.config),
        PedestrianTTCRule.from_config(raw.config),
    )
    while True:
        action = (av_rule.act_one(av_obs), ped_rule.act_one(ped_obs))
        (av_obs, ped_obs), _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    assert terminated and info["traffic_collision"] and not info["collision"]
    with pytest.raises(ValueError, match="reference env"):
        evaluate("X", 0.0, episodes=2, progress=False, env_config=hidden_car, engine="vector")


def test_a_frame_shows_the_traffic_and_what_it_hides():
    from highway_env.vehicle.graphics import VehicleGraphics

    config = {
        **ROAD,
        "sides": ("right",),
        "traffic": traffic(ahead=1, oncoming=1, gap=10.0),
        "screen_width": 900,
        "screen_height": 300,
    }
    env = gym.make("crosswalk-v0", config=config, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.std() > 20 and len(np.unique(frame.reshape(-1, 3), axis=0)) > 50
    blue = np.all(frame == np.array(VehicleGraphics.BLUE), axis=-1).sum()
    assert blue > 2 * 150  # two cars in highway-env's blue
    r, g, b = (frame[..., i].astype(int) for i in range(3))
    assert ((r > 200) & (g < 110) & (b < 110)).sum() > 100  # the sight line the car blocks
    assert not env.unwrapped.scene.visible[0]
    env.close()
