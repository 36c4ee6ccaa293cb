"""More of the street: several pedestrians, parked cars, occlusion, slots, the cautious rule."""

from __future__ import annotations

import itertools
import json
import pathlib

import gymnasium as gym
import numpy as np
import pytest
import shapely

import highway_crosswalk  # noqa: F401
from highway_crosswalk import evaluate
from highway_crosswalk.envs.actions import AVAction
from highway_crosswalk.envs.observations import (
    AVFeature,
    Obs,
    SlotFeature,
    SlotObservation,
)
from highway_crosswalk.envs.occlusion import DRIVER_EYE
from highway_crosswalk.envs.rules import (
    CautiousAV,
    NearestPedestrianView,
    WalkAtOncePedestrian,
    make_rule,
)
from highway_crosswalk.envs.street import PATH_CLEARANCE, street_scene
from tests.street_digests import digests

DATA = pathlib.Path(__file__).with_name("data")


def slots(count: int, unseen: str = "absent") -> dict:
    return {"type": "CrosswalkObservation", "pedestrians_count": count, "unseen": unseen}


#: A constructed scene: a 6 m street, everyone on the right, the AV 40 m before the line at
#: 36 km/h; a parked car at the right curb just before the line hides pedestrian 0 (at the
#: line), pedestrian 1 stands in the open 12 m past it. No noise, physical observations.
HIDDEN = {
    "street_widths": (6.0,),
    "sides": ("right",),
    "initial_speed_range": (36.0, 36.0),
    "initial_ttc_range": (4.0, 4.0),
    "pedestrians": {"count": 2, "x": [0.0, 12.0]},
    "parked_cars": {"right": [-3.0]},
    "observation": slots(2),
    "av_noise": 0.0,
    "normalize_observation": False,
}


def sight_line_clear(env, ped) -> bool:
    """The test's own sight line: shapely on the env's parked car, from the driver's eye."""
    eye = env.av.position + np.array(DRIVER_EYE)
    line = shapely.LineString([eye, ped.position])
    return not any(line.intersects(shapely.box(*car.box)) for car in env.scene.parked_cars)


def slot(obs: np.ndarray, index: int, features: int = 8) -> np.ndarray:
    start = len(AVFeature) + index * features
    return obs[start : start + features]


# ----------------------------------------------------------------- the paper's street unchanged


@pytest.mark.slow
def test_paper_street_trajectories_are_those_of_the_last_release():
    # made by the version before the street's keys (tests/street_digests.py)
    assert digests() == json.loads((DATA / "paper_street_digests.json").read_text())


def test_paper_street_reference_digest_of_the_av_id():
    from tests.street_digests import reference_digest

    expected = json.loads((DATA / "paper_street_digests.json").read_text())
    assert reference_digest("crosswalk-v0") == expected["reference:crosswalk-v0"]


def test_default_config_has_no_scene():
    env = gym.make("crosswalk-v0").unwrapped
    env.reset(seed=0)
    assert env.scene is None and env.pedestrians == [env.pedestrian]
    assert env.observation_space.shape == (10,)


# ----------------------------------------------------------------- configuration


@pytest.mark.parametrize(
    "update, words",
    [
        ({"pedestrians": {"cont": 3}}, "unknown: ['cont']"),
        ({"pedestrians": {"count": 9}, "observation": slots(3)}, "'count' to be an integer"),
        ({"pedestrians": {"count": 2, "x": [0.0]}, "observation": slots(2)}, "one position"),
        ({"parked_cars": {"right": "near"}}, "'right' to be a sequence"),
        ({"parked_cars": {"random": {"sides": ["up"]}}}, "'sides' to be"),
        ({"pedestrians": {"count": 2}}, "give the AV slots"),
        ({"observation": {"type": "CrosswalkObservation", "pedestrian_count": 2}}, "unknown"),
        ({"observation": slots(9)}, "an integer in [1, 8]"),
        ({"observation": {"type": "CrosswalkObservation", "unseen": "absent"}}, "only with"),
    ],
)
def test_bad_street_config_names_the_problem(update, words):
    with pytest.raises(ValueError, match="Configuration key") as error:
        gym.make("crosswalk-v0", config=update)
    assert words in str(error.value)


def test_vector_engine_refuses_slots_on_the_paper_street():
    # the street itself runs in the vector engine (tests/test_street_vector.py); slots on the
    # paper's street (which the reference env observes as 10 numbers) do not
    with pytest.raises(ValueError, match="vector engine simulates the paper's street"):
        gym.make_vec("crosswalk-v0", num_envs=2, config={"observation": slots(2)})


def test_unknown_scene_name():
    with pytest.raises(ValueError, match="urban-v1"):
        street_scene("downtown")


def test_paper_av_rule_refused_on_slots():
    config = {**gym.make("crosswalk-v0").unwrapped.config, "observation": slots(2)}
    with pytest.raises(ValueError, match="'cautious'"):
        make_rule("av", "best_response", config)


# ----------------------------------------------------------------- layout


def test_random_rows_leave_every_path_clear_and_stay_in_range():
    env = gym.make("crosswalk-v0", config=street_scene("urban-v1")).unwrapped
    seen_cars = 0
    for seed in range(40):
        env.reset(seed=seed)
        crossings = [p.position[0] for p in env.pedestrians]
        assert all(-10.0 <= x <= 10.0 for x in crossings)  # crossing_span 20 m
        boxes = sorted(car.box for car in env.scene.parked_cars)
        seen_cars += len(boxes)
        for box in boxes:
            assert -25.0 <= box[0] and box[2] <= 15.0
            assert all(
                x < box[0] - PATH_CLEARANCE or x > box[2] + PATH_CLEARANCE for x in crossings
            )
        for curb in {box[1] for box in boxes}:  # no two cars of one curb overlap
            row = sorted(box for box in boxes if box[1] == curb)
            assert all(a[2] <= b[0] for a, b in itertools.pairwise(row))
        # the paper's start, before the line (a crossing point may lie behind it: 8-69 m)
        assert env.av.position[0] < env.street.crossing_x
        assert env.street.av_goal_x == pytest.approx(max(0.0, max(crossings)) + 10.0)
    assert seen_cars > 40 * 4  # rows of several cars each


def test_same_seed_same_street():
    env = gym.make("crosswalk-v0", config=street_scene("urban-v1")).unwrapped
    layouts = []
    for _ in range(2):
        env.reset(seed=5)
        layouts.append(
            ([tuple(p.position) for p in env.pedestrians], [c.box for c in env.scene.parked_cars])
        )
    assert layouts[0] == layouts[1]


def test_groups_share_side_speed_and_decisions():
    config = {
        "pedestrians": {"count": 4, "group_size": 2, "crossing_span": 10.0},
        "observation": slots(4),
        "pedestrian_policy": WalkAtOncePedestrian(),
    }
    env = gym.make("crosswalk-v0", config=config).unwrapped
    env.reset(seed=1)
    peds = env.pedestrians
    for lead, member in ((0, 1), (2, 3)):
        assert peds[member].crossing_direction == peds[lead].crossing_direction
        assert peds[member].walking_speed == peds[lead].walking_speed
        assert peds[member].position[0] == pytest.approx(peds[lead].position[0] + 0.6)
    for _ in range(5):
        env.step(int(AVAction.BRAKE_HARD))
        assert [p.walking for p in peds] == [True] * 4


def test_a_pedestrian_is_absent_until_its_delay_is_over():
    config = {
        "pedestrians": {"count": 2, "x": [0.0, 5.0], "start_delay": [1.0, 1.0]},
        "observation": slots(2),
        "pedestrian_policy": WalkAtOncePedestrian(),
        "normalize_observation": False,
        "av_noise": 0.0,
    }
    env = gym.make("crosswalk-v0", config=config)
    obs, info = env.reset(seed=0)
    late = env.unwrapped.pedestrians[1]
    assert late.appears_at == 1.0
    for step in range(1, 15):
        obs, _, terminated, truncated, info = env.step(int(AVAction.BRAKE_HARD))
        present = env.unwrapped.time >= 1.0
        assert info["pedestrians_visible"][1] == present
        assert late.walking == (step >= 11)  # it decides at the step after it appears
        assert slot(obs, 1)[SlotFeature.PRESENCE] == float(present)


# ----------------------------------------------------------------- occlusion


def test_pedestrian_behind_a_parked_car_is_unseen_one_in_the_open_is_seen():
    env = gym.make("crosswalk-v0", config=HIDDEN)
    obs, info = env.reset(seed=0)
    hidden, open_ = env.unwrapped.pedestrians
    assert not sight_line_clear(env.unwrapped, hidden)
    assert sight_line_clear(env.unwrapped, open_)
    assert list(info["pedestrians_visible"]) == [False, True]
    first, second = slot(obs, 0), slot(obs, 1)
    assert first[SlotFeature.PRESENCE] == 1.0 and second[SlotFeature.PRESENCE] == 0.0
    assert first[SlotFeature.DX] == pytest.approx(open_.position[0] - env.unwrapped.av.position[0])
    # and the hidden pedestrian cannot see the AV: it reads a car far away
    view = env.unwrapped.scene.views[0]
    assert view[Obs.TTC] == env.unwrapped.config["ttc_max"]
    assert view[Obs.AV_SPEED] == 0.0 and view[Obs.DX] == 0.0
    assert env.unwrapped.scene.views[1][Obs.AV_SPEED] == pytest.approx(10.0, rel=1e-6)


def test_without_occlusion_the_parked_car_hides_nothing():
    env = gym.make("crosswalk-v0", config={**HIDDEN, "occlusion": False})
    _, info = env.reset(seed=0)
    assert list(info["pedestrians_visible"]) == [True, True]


def test_a_pedestrian_stepping_out_is_seen_on_the_first_step_its_centre_is_in_sight():
    # the hidden pedestrian cannot see the AV, so the TTC rule walks at once
    env = gym.make("crosswalk-v0", config=HIDDEN)
    env.reset(seed=0)
    scene, hidden = env.unwrapped.scene, env.unwrapped.pedestrians[0]
    history = []
    for _ in range(30):
        obs, _, terminated, truncated, info = env.step(int(AVAction.BRAKE_HARD))
        expected = sight_line_clear(env.unwrapped, hidden)
        assert bool(info["pedestrians_visible"][0]) == expected
        dx = hidden.position[0] - env.unwrapped.av.position[0]
        shown = [
            slot(obs, k)[SlotFeature.PRESENCE] == 1.0
            and slot(obs, k)[SlotFeature.DX] == pytest.approx(dx)
            for k in range(2)
        ]
        assert any(shown) == expected
        history.append(expected)
        if terminated or truncated:
            break
    assert history[0] is False and True in history  # it steps out into sight
    first = history.index(True)
    assert all(history[first:])
    assert scene.visible[0]


def test_last_seen_keeps_a_hidden_pedestrian_with_its_age():
    # the open pedestrian is seen at the start, then the AV brakes to a stop far before the
    # car; move the car between them by hand to hide it
    env = gym.make("crosswalk-v0", config={**HIDDEN, "observation": slots(2, "last_seen")})
    obs, _ = env.reset(seed=0)
    unwrapped = env.unwrapped
    assert env.observation_space.shape == (4 + 2 * 9,)
    seen = slot(obs, 0, 9).copy()
    assert seen[SlotFeature.AGE] == 0.0
    from highway_crosswalk.envs.occlusion import occluders

    unwrapped.scene.blockers = occluders([(-30.0, -5.0, -20.0, 20.0)])  # a wall: hides all
    obs, *_ = env.step(int(AVAction.BRAKE_HARD))
    remembered = slot(obs, 0, 9)
    assert remembered[SlotFeature.PRESENCE] == 1.0
    assert remembered[SlotFeature.AGE] == pytest.approx(0.1)
    # its remembered position, relative to where the AV is now
    moved = unwrapped.av.position[0] - (seen_av_x := -40.0)
    assert remembered[SlotFeature.DX] == pytest.approx(seen[SlotFeature.DX] - moved, abs=1e-5)
    assert seen_av_x < unwrapped.av.position[0]


# ----------------------------------------------------------------- slots


def test_slots_hold_the_nearest_pedestrians_first():
    config = {
        "pedestrians": {"count": 3, "x": [10.0, -5.0, 30.0]},
        "observation": slots(2),
        "normalize_observation": False,
        "av_noise": 0.0,
    }
    env = gym.make("crosswalk-v0", config=config)
    obs, _ = env.reset(seed=2)
    assert env.observation_space.shape == (4 + 2 * 8,)
    av = env.unwrapped.av
    assert obs[AVFeature.AV_SPEED] == pytest.approx(av.speed)
    distances = sorted(np.hypot(*(p.position - av.position)) for p in env.unwrapped.pedestrians)
    for k in range(2):
        got = np.hypot(slot(obs, k)[SlotFeature.DX], slot(obs, k)[SlotFeature.DY])
        assert got == pytest.approx(distances[k], rel=1e-6)
    assert obs[AVFeature.OCCLUDER_AHEAD] == 80.0  # no parked car


def test_noise_leaves_flags_exact():
    config = {**HIDDEN, "av_noise": 0.3}
    env = gym.make("crosswalk-v0", config=config)
    obs, _ = env.reset(seed=4)
    first, second = slot(obs, 0), slot(obs, 1)
    assert first[SlotFeature.PRESENCE] == 1.0 and first[SlotFeature.SIDE] == 1.0
    assert not np.any(second)  # an absent slot stays zero
    truth = env.unwrapped.pedestrians[1].position[0] - env.unwrapped.av.position[0]
    assert first[SlotFeature.DX] != pytest.approx(truth, rel=1e-9)


# ----------------------------------------------------------------- collisions and rewards


WALKERS = {
    "street_widths": (6.0,),
    "sides": ("right",),
    "initial_speed_range": (40.0, 40.0),
    "initial_ttc_range": (0.9, 0.9),
    "pedestrians": {"count": 2, "x": [25.0, 0.0]},
    "observation": slots(2),
    "pedestrian_policy": WalkAtOncePedestrian(),
}


def test_hitting_any_pedestrian_ends_the_episode_and_names_it():
    env = gym.make("crosswalk-v0", config=WALKERS)
    env.reset(seed=0)
    for _ in range(40):
        _, reward, terminated, truncated, info = env.step(int(AVAction.ACCELERATE))
        if terminated or truncated:
            break
    assert terminated and info["collision"] and info["hit_pedestrian"] == 1
    assert reward == pytest.approx(-0.01 - 10.0 - 0.0, abs=0.06)


def test_the_controlled_pedestrian_is_penalised_only_when_it_is_hit():
    env = gym.make("crosswalk-pedestrian-v0", config={**WALKERS, "av_policy": "cautious"})
    env.reset(seed=0)
    # pedestrian 1 (at the line, walking at once) walks into an AV too close to stop;
    # pedestrian 0, the controlled one, waits
    for _ in range(40):
        _, reward, terminated, truncated, info = env.step(0)
        if terminated or truncated:
            break
    assert info["collision"] and info["hit_pedestrian"] == 1
    assert reward == pytest.approx(-0.01)


# ----------------------------------------------------------------- the rules


def test_cautious_rule_slows_near_parked_cars_and_yields_to_walkers():
    layout = SlotObservation(2)
    rule = CautiousAV(layout, normalized=False)
    open_road = np.zeros(layout.size)
    open_road[: len(AVFeature)] = (13.0, 0.0, 6.0, 80.0)
    assert rule.target_speed(open_road[None])[0] == pytest.approx(50 / 3.6)
    near_car = open_road.copy()
    near_car[AVFeature.OCCLUDER_AHEAD] = 12.0
    assert rule.target_speed(near_car[None])[0] == pytest.approx(30 / 3.6)
    walker = open_road.copy()
    # from the right (side 1, heading -y), 1 m to the AV's right, 22.5 m ahead
    walker[len(AVFeature) :][:8] = (1.0, 2.0, 1.4, 1.4, 22.5, 1.0, 7.0, 1.0)
    # its front + 1 m reaches the line (22.5 - 2.5 - 1 m) as the pedestrian is 1 m beyond
    # the AV's far side (1 + 1 + 1 m to walk at 1.4 m/s)
    assert rule.target_speed(walker[None])[0] == pytest.approx(19.0 / (3.0 / 1.4))
    assert rule.predict(walker)[0] == int(AVAction.BRAKE_HARD)
    past = walker.copy()
    past[len(AVFeature) + SlotFeature.DY] = -2.5  # already beyond the AV's far side
    assert rule.target_speed(past[None])[0] == pytest.approx(50 / 3.6)
    close = walker.copy()
    close[len(AVFeature) + SlotFeature.DX] = 6.0  # cannot stop short at 13 m/s: drives on
    assert rule.target_speed(close[None])[0] == pytest.approx(50 / 3.6)
    crawling = close.copy()
    crawling[AVFeature.AV_SPEED] = 1.0  # but crawling it can: it stops
    crawling[len(AVFeature) + SlotFeature.DX] = 3.5  # 0 m short of its margin
    assert rule.target_speed(crawling[None])[0] == 0.0
    with pytest.raises(ValueError, match=r"expects an observation of shape \(20,\)"):
        rule.predict(np.zeros(10))


def test_nearest_pedestrian_view_feeds_a_paper_policy():
    seen = []

    class Paper:
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            seen.append(obs)
            return np.zeros(len(obs), dtype=np.int64), state

    layout = SlotObservation(2)
    view = NearestPedestrianView(Paper(), layout)
    obs = np.zeros(layout.size, dtype=np.float32)
    obs[: len(AVFeature)] = (0.5, 0.1, 0.6, 1.0)
    obs[len(AVFeature) :][:8] = (1.0, 0.3, 0.7, 0.7, 0.25, 0.1, 0.65, 1.0)
    action, _ = view.predict(obs)
    assert action == 0
    paper = seen[-1][0]
    assert paper[Obs.TTC] == pytest.approx(0.3) and paper[Obs.DX] == pytest.approx(0.25)
    assert paper[Obs.AV_SPEED] == pytest.approx(0.5) and paper[Obs.SIDE] == 1.0
    view.predict(np.zeros(layout.size, dtype=np.float32))  # nobody in sight
    assert seen[-1][0][Obs.DX] == pytest.approx(1.0) and seen[-1][0][Obs.PDTC] == 0.0


# ----------------------------------------------------------------- evaluation


def test_evaluate_on_the_street_labels_each_collision():
    config = street_scene("urban-v1")
    rule = CautiousAV(SlotObservation(3))
    result = evaluate(
        "1", ped_noise=0.1, episodes=60, env_config=config, av_model=rule, progress=False
    )
    assert result.episodes == 60
    assert result.avoidable_collisions + result.unavoidable_collisions == result.collisions
    assert result.av_arrivals > 40


# ----------------------------------------------------------------- rendering


def red_pixels(frame: np.ndarray) -> int:
    r, g, b = (frame[..., i].astype(int) for i in range(3))
    return int(np.sum((r > 200) & (g < 110) & (b < 110)))


@pytest.mark.parametrize("occlusion", [True, False])
def test_frames_show_parked_cars_and_who_is_hidden(occlusion):
    from highway_crosswalk.envs.rendering import PARKED_CAR_COLOR

    config = {**HIDDEN, "occlusion": occlusion, "screen_width": 900, "screen_height": 300}
    env = gym.make("crosswalk-v0", config=config, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.std() > 20 and len(np.unique(frame.reshape(-1, 3), axis=0)) > 50
    assert np.all(frame == np.array(PARKED_CAR_COLOR), axis=-1).sum() > 200
    # a hidden pedestrian's sight line and ring are red; with nothing hidden, nothing is
    assert (red_pixels(frame) > 100) == occlusion
    env.close()


def test_a_pedestrian_not_yet_at_its_curb_is_not_drawn():
    config = {
        "pedestrians": {"count": 2, "x": [0.0, 5.0], "start_delay": [5.0, 5.0]},
        "observation": slots(2),
        "show_hud": False,
    }
    env = gym.make("crosswalk-v0", config=config, render_mode="rgb_array")
    env.reset(seed=0)
    viewer_pedestrians = []
    env.render()
    viewer = env.unwrapped.viewer
    original = viewer._draw_pedestrian
    viewer._draw_pedestrian = lambda surface, ped: viewer_pedestrians.append(ped)
    env.render()
    viewer._draw_pedestrian = original
    assert viewer_pedestrians == [env.unwrapped.pedestrians[0]]
    env.close()


# ----------------------------------------------------------------- command line


def test_cli_evaluates_the_rules_and_a_paper_av_on_a_named_street(capsys):
    from highway_crosswalk.cli import main

    base = ["evaluate", "--street", "urban-v1", "--ped-noise", "0.1", "--episodes", "20"]
    assert main([*base, "--setting", "X", "--json", "--no-progress"]) == 0
    rules = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rules["episodes"] == 20 and rules["setting"] == "X"
    assert main([*base, "--pretrained", "setting-1_ped-0.1", "--json", "--no-progress"]) == 0
    paper = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert paper["setting"] == "1" and paper["env_steps"] != rules["env_steps"]


def test_cli_refuses_an_unknown_street(capsys):
    from highway_crosswalk.cli import main

    assert main(["evaluate", "--setting", "X", "--street", "downtown", "--ped-noise", "0.1"]) == 2
    error = capsys.readouterr().err
    assert "invalid choice: 'downtown' (choose from" in error and "'urban-v1'" in error


def test_video_of_a_street(tmp_path):
    from highway_crosswalk.evaluation.video import record_video

    out = tmp_path / "street.gif"
    result = record_video(
        out, setting="X", ped_noise=0.1, episodes=1, env_config=street_scene("urban-v1")
    )
    assert out.stat().st_size > 10_000 and result.total_frames > 10


# ----------------------------------------------------------------- PettingZoo


def test_pettingzoo_on_a_street_passes_the_api_test():
    from pettingzoo.test import parallel_api_test

    from highway_crosswalk import parallel_env

    env = parallel_env(**street_scene("urban-v1"))
    assert env.possible_agents == ["av", "pedestrian", "pedestrian_1", "pedestrian_2"]
    assert env.observation_space("av").shape == (4 + 3 * 8,)
    assert env.observation_space("pedestrian_2").shape == (10,)
    parallel_api_test(env, num_cycles=200)


@pytest.mark.parametrize("decision", [0, 1])
def test_pettingzoo_pedestrians_act_as_their_agents_say(decision):
    from highway_crosswalk import parallel_env

    config = {
        **HIDDEN,
        "pedestrians": {"count": 3, "x": [0.0, 12.0, 20.0], "group_size": 2},
        "observation": slots(3),
    }
    env = parallel_env(**config)
    assert env.possible_agents == ["av", "pedestrian", "pedestrian_2"]  # 1 follows 0
    env.reset(seed=0)
    peds = env.env.pedestrians
    for _ in range(8):
        actions = {agent: 0 for agent in env.agents}  # the AV brakes; pedestrians wait
        actions["pedestrian_2"] = decision
        observations, rewards, *_ = env.step(actions)
        # the TTC rule would walk (the AV is far): only the agent's decision moves it
        assert peds[2].walking == bool(decision)
        assert not peds[0].walking and not peds[1].walking
        assert rewards["pedestrian_2"] == pytest.approx(-0.01)
        truth = env.env.scene.views[2]
        np.testing.assert_array_equal(observations["pedestrian_2"], truth)
        assert truth[Obs.DX] > 0  # its own view (physical here): the AV before its crossing


# ----------------------------------------------------------------- committed results


def test_the_docs_show_the_committed_street_results():
    root = pathlib.Path(__file__).resolve().parent.parent
    readme = (root / "results" / "street" / "README.md").read_text(encoding="utf-8")
    table = "\n".join(line for line in readme.splitlines() if line.startswith("|"))
    assert table in (root / "docs" / "street.md").read_text(encoding="utf-8")
    rows = json.loads((root / "results" / "street" / "street.json").read_text())
    assert {row["episodes"] for row in rows} == {8000}
    assert {row["scene"] for row in rows} == {"urban-v1"}
    rule = next(row for row in rows if row["name"] == "cautious rule")
    assert rule["avoidable_rate"] <= 0.001 and rule["av_timeout_rate"] <= 0.01


def test_the_bounding_box_prefilter_changes_no_answer():
    from highway_crosswalk.envs.occlusion import PREFILTER_PAIRS, occluders, sight_clear

    rng = np.random.default_rng(3)
    corners = rng.uniform(-20, 20, size=(6, 2))
    boxes = [(x, y, x + rng.uniform(0.5, 5), y + rng.uniform(0.5, 3)) for x, y in corners]
    blockers = occluders(boxes)
    eyes, targets = rng.uniform(-25, 25, size=(400, 2)), rng.uniform(-25, 25, size=(400, 2))
    assert 400 * len(boxes) > PREFILTER_PAIRS
    batched = sight_clear(eyes, targets, blockers)
    one_by_one = [sight_clear(e, t[None], blockers)[0] for e, t in zip(eyes, targets, strict=True)]
    lines = [shapely.LineString([e, t]) for e, t in zip(eyes, targets, strict=True)]
    truth = [not any(line.intersects(shapely.box(*b)) for b in boxes) for line in lines]
    assert list(batched) == one_by_one == truth
    assert 50 < sum(truth) < 390  # both kinds of line occur


def test_goal_distance_tells_the_av_where_it_is():
    from highway_crosswalk.envs.observations import GOAL_DISTANCE

    config = {**HIDDEN, "observation": {**slots(2), "goal_distance": True}}
    env = gym.make("crosswalk-v0", config=config)
    obs, _ = env.reset(seed=0)
    u = env.unwrapped
    assert env.observation_space.shape == (5 + 2 * 8,)
    assert obs[GOAL_DISTANCE] == pytest.approx(u.street.av_goal_x - u.av.position[0])
    first = obs[5:][:8]  # the slots follow the AV's five components
    assert first[SlotFeature.PRESENCE] == 1.0
    assert first[SlotFeature.DX] == pytest.approx(12.0 - u.av.position[0])
    for _ in range(5):
        obs, *_ = env.step(int(AVAction.ACCELERATE))
    assert obs[GOAL_DISTANCE] == pytest.approx(u.street.av_goal_x - u.av.position[0], rel=1e-6)
    rule = CautiousAV(SlotObservation(2, goal=True), normalized=False)
    assert rule.predict(obs)[0] in range(6)


@pytest.mark.parametrize(
    "observation",
    [
        {"type": "CrosswalkObservation", "goal_distance": True},
        {"type": "CrosswalkObservation", "pedestrians_count": 2, "goal_distance": 1},
    ],
)
def test_goal_distance_needs_slots_and_a_bool(observation):
    with pytest.raises(ValueError, match="'goal_distance' of True or False"):
        gym.make("crosswalk-v0", config={"observation": observation})
