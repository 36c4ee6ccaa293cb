"""The street (several pedestrians, parked cars, occlusion, slots) in the vector engine.

The equivalence tests step a CrosswalkVectorEnv on a street and, for each of its episodes, the
reference env replaying it (``reference_env``: the same layout, the same noise), with the same
actions, and compare every observation, reward, end flag and info, bit for bit.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import shapely

import highway_crosswalk  # noqa: F401
from highway_crosswalk import evaluate
from highway_crosswalk.envs.actions import AVAction
from highway_crosswalk.envs.batch_street import StreetBatch
from highway_crosswalk.envs.observations import Obs, SlotFeature, SlotObservation
from highway_crosswalk.envs.occlusion import DRIVER_EYE
from highway_crosswalk.envs.random_streams import EpisodeStream, StreetDraws
from highway_crosswalk.envs.rules import CautiousAV
from highway_crosswalk.envs.settings import get_setting
from highway_crosswalk.envs.street import LayoutDraws, street_scene
from highway_crosswalk.envs.vector_env import CrosswalkVectorEnv
from highway_crosswalk.evaluation.evaluator import (
    episode_seed,
    evaluation_config,
    resolve_policies,
)
from tests.test_street import HIDDEN, slot, slots
from tests.test_vector_env import INFO_KEYS, _actions, _agent_obs, _assert_same, _slot_action

STREET_INFO_KEYS = (*INFO_KEYS, "pedestrians_arrived", "pedestrians_visible", "hit_pedestrian")


def _assert_info(reference: dict[str, Any], vector: dict[str, Any], slot: int, what: str) -> None:
    for key in STREET_INFO_KEYS:
        assert vector[f"_{key}"][slot]
        _assert_same(reference[key], vector[key][slot], f"{what} info[{key!r}]")


def replay_street(
    config: dict[str, Any], num_envs: int = 6, steps: int = 60, walk: float = 0.4, seed: int = 3
) -> dict[str, int]:
    """Step the vector env and each episode's reference replay side by side; count the
    episode ends and the sight lines seen blocked and clear."""
    venv = CrosswalkVectorEnv(num_envs=num_envs, config=config)
    obs, infos = venv.reset(seed=seed)
    refs = []
    for slot_ in range(num_envs):
        ref = venv.reference_env(slot_)
        _assert_same(ref.observation_type.observe(), _agent_obs(obs, slot_), f"reset {slot_}")
        _assert_info(ref._info(None), infos, slot_, f"reset {slot_}")
        refs.append(ref)
    counts = {"collision": 0, "restarted": 0, "hidden": 0, "seen": 0}
    ended = np.zeros(num_envs, dtype=bool)
    rng = np.random.default_rng(seed)
    for step in range(steps):
        actions = _actions(venv, rng, walk)
        obs, rewards, terminated, truncated, infos = venv.step(actions)
        for slot_ in range(num_envs):
            what = f"step {step} env {slot_}"
            if ended[slot_]:  # NEXT_STEP: this step started the next episode
                refs[slot_] = ref = venv.reference_env(slot_)
                _assert_same(ref.observation_type.observe(), _agent_obs(obs, slot_), what)
                _assert_info(ref._info(None), infos, slot_, what)
                counts["restarted"] += 1
                continue
            r_obs, r_reward, r_term, r_trunc, r_info = refs[slot_].step(
                _slot_action(actions, slot_)
            )
            _assert_same(r_obs, _agent_obs(obs, slot_), f"{what} obs")
            assert r_reward == rewards[slot_], what
            assert (r_term, r_trunc) == (terminated[slot_], truncated[slot_]), what
            _assert_info(r_info, infos, slot_, what)
            counts["collision"] += r_info["collision"]
        visible = infos["pedestrians_visible"]
        counts["hidden"] += int((~visible).sum())
        counts["seen"] += int(visible.sum())
        ended = terminated | truncated
    return counts


URBAN = street_scene("urban-v1")


class HurriedPedestrian:
    """A model-like pedestrian policy (not a rule): walks while the observed TTC is above
    0.5 s (scaled observations), whatever its speed."""

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        obs = np.atleast_2d(obs)
        return (obs[:, Obs.TTC] * 10.0 > 0.5).astype(np.int64), state


#: Groups, start delays, fixed cars on the paths of a crossing span (crossing points drawn
#: again), a random row at the left curb, 'sidewalk' stops and two integration steps.
CROWD = {
    "pedestrians": {
        "count": 5,
        "group_size": 2,
        "crossing_span": 16.0,
        "start_delay": [0.0, 2.0],
    },
    "parked_cars": {
        "right": [-6.0, 3.0],
        "left": [-1.0],
        "random": {"sides": ["left"], "count": 3},
    },
    "observation": slots(4, "last_seen"),
    "pedestrian_stops": "sidewalk",
    "pedestrian_noise": 0.2,
    "simulation_frequency": 20,
    "exploring_starts": 0.3,
}


@pytest.mark.parametrize(
    "config",
    [
        pytest.param({**URBAN, "pedestrian_noise": 0.2}, id="av-urban"),
        pytest.param(
            {**URBAN, "controlled": "pedestrian", "av_policy": "cautious", "av_noise": 0.1},
            id="pedestrian-urban",
        ),
        pytest.param(
            {**URBAN, "controlled": "both", "pedestrian_noise": 0.3, "collision_margin": 1.0},
            id="multi-agent-urban",
        ),
        pytest.param(
            {**URBAN, "observation": slots(3, "last_seen"), "pedestrian_noise": 0.1},
            id="av-urban-last-seen",
        ),
        pytest.param(CROWD, id="av-crowd"),
        pytest.param({**URBAN, "pedestrian_policy": HurriedPedestrian()}, id="av-urban-model"),
        pytest.param(
            {**HIDDEN, "initial_ttc_range": (1.0, 3.0), "pedestrian_stops": "never"},
            id="av-hidden-noiseless-physical",
        ),
    ],
)
def test_vector_env_replays_street_episodes_bit_for_bit(config):
    counts = replay_street(config)
    assert counts["restarted"] > 0 and counts["collision"] > 0  # episodes end and restart
    assert counts["hidden"] > 0 and counts["seen"] > 0  # the parked cars hide someone


@pytest.mark.slow
@pytest.mark.parametrize("controlled", ["av", "pedestrian", "both"])
def test_vector_env_replays_many_urban_episodes(controlled):
    config = {**URBAN, "controlled": controlled, "av_policy": "cautious", "pedestrian_noise": 0.1}
    counts = replay_street(config, num_envs=24, steps=200, seed=11)
    assert counts["restarted"] > 24


def test_ids_give_the_slot_space_to_the_av_only():
    for env_id, av_space in (
        ("crosswalk-v0", (4, 8 * 3 + 4)),
        ("crosswalk-multi-agent-v0", (4, 8 * 3 + 4)),
    ):
        venv = gym.make_vec(env_id, num_envs=4, config=URBAN)
        space = venv.single_observation_space
        assert (space[0] if isinstance(space, gym.spaces.Tuple) else space).shape == (28,)
        obs, _ = venv.reset(seed=0)
        av = obs[0] if isinstance(obs, tuple) else obs
        assert av.shape == av_space and av.dtype == np.float32
        if isinstance(obs, tuple):
            assert obs[1].shape == (4, 10)
    config = {**URBAN, "controlled": "pedestrian", "av_policy": "cautious"}
    venv = gym.make_vec("crosswalk-pedestrian-v0", num_envs=2, config=config)
    assert venv.single_observation_space.shape == (10,)
    assert isinstance(venv.unwrapped.batch, StreetBatch)


def test_reconfiguring_to_the_street_and_same_step_autoreset():
    venv = CrosswalkVectorEnv(num_envs=4, autoreset_mode="SameStep")
    obs, _ = venv.reset(seed=0)
    assert obs.shape == (4, 10) and "hit_pedestrian" not in venv.step(np.zeros(4, int))[4]
    obs, _ = venv.reset(seed=1, options={"config": URBAN})
    assert obs.shape == (4, 28) and venv.single_observation_space.shape == (28,)
    ended = 0
    for _ in range(80):
        obs, _, terminated, truncated, infos = venv.step(np.full(4, int(AVAction.ACCELERATE)))
        final = infos.get("final_info", {})
        for slot_ in np.flatnonzero(terminated | truncated):
            assert final["pedestrians_visible"][slot_].shape == (3,)
            assert (final["hit_pedestrian"][slot_] >= 0) == final["collision"][slot_]
            ended += 1
        assert (infos["time"][terminated | truncated] == 0.0).all()  # restarted at once
    assert ended >= 4


def test_advance_steps_only_the_live_environments():
    config = CrosswalkVectorEnv(num_envs=1, config=URBAN).config
    keys = np.array([11, 12, 13], dtype=np.uint64)
    every, some = StreetBatch(3, config), StreetBatch(3, config)
    for batch in (every, some):
        batch.start(np.arange(3), keys)
        batch.observe(slice(None))
    live = np.array([True, False, True])
    frozen = {name: getattr(some, name)[1].copy() for name in ("y", "av_x", "steps", "taken")}
    for _ in range(15):
        actions = np.full(3, int(AVAction.ACCELERATE)), np.ones(3, dtype=np.int64)
        every.advance(*actions)
        some.advance(*actions, live=live)
        every.observe(slice(None))
        some.observe(np.flatnonzero(live))
    for name, before in frozen.items():
        assert np.array_equal(getattr(some, name)[1], before), name
    for name in ("y", "x", "av_x", "walking", "arrived", "rewards", "slot_obs", "views"):
        assert np.array_equal(getattr(some, name)[live], getattr(every, name)[live]), name


# ----------------------------------------------------------------- occlusion


def _sight_line_clear(venv: CrosswalkVectorEnv, env: int, ped: int) -> bool:
    """The test's own sight line: shapely on the batch's parked cars, from the driver's eye."""
    batch = venv.batch
    eye = np.array([batch.av_x[env], batch.av_y[env]]) + np.array(DRIVER_EYE)
    line = shapely.LineString([eye, (batch.x[env, ped], batch.y[env, ped])])
    cars = batch.boxes[env][batch.parked[env]]
    return not any(line.intersects(shapely.box(*box)) for box in cars)


def test_pedestrian_behind_a_parked_car_is_unseen_one_in_the_open_is_seen():
    venv = CrosswalkVectorEnv(num_envs=3, config=HIDDEN)
    obs, info = venv.reset(seed=0)
    batch = venv.batch
    for env in range(3):
        assert not _sight_line_clear(venv, env, 0) and _sight_line_clear(venv, env, 1)
        assert list(info["pedestrians_visible"][env]) == [False, True]
        first, second = slot(obs[env], 0), slot(obs[env], 1)
        assert first[SlotFeature.PRESENCE] == 1.0 and second[SlotFeature.PRESENCE] == 0.0
        assert first[SlotFeature.DX] == pytest.approx(batch.x[env, 1] - batch.av_x[env])
        # the hidden pedestrian cannot see the AV: it reads a car far away
        view = batch.views[env, 0]
        assert view[Obs.TTC] == venv.config["ttc_max"]
        assert view[Obs.AV_SPEED] == 0.0 and view[Obs.DX] == 0.0
        assert batch.views[env, 1][Obs.AV_SPEED] == pytest.approx(10.0, rel=1e-6)


def test_without_occlusion_the_parked_car_hides_nothing():
    venv = CrosswalkVectorEnv(num_envs=2, config={**HIDDEN, "occlusion": False})
    _, info = venv.reset(seed=0)
    assert info["pedestrians_visible"].all()


def test_a_pedestrian_stepping_out_is_seen_on_the_first_step_its_centre_is_in_sight():
    # the hidden pedestrian cannot see the AV, so the TTC rule walks at once
    venv = CrosswalkVectorEnv(num_envs=2, config=HIDDEN)
    venv.reset(seed=0)
    history = []
    for _ in range(30):
        obs, _, terminated, truncated, info = venv.step(np.full(2, int(AVAction.BRAKE_HARD)))
        expected = _sight_line_clear(venv, 0, 0)
        assert bool(info["pedestrians_visible"][0, 0]) == expected
        dx = venv.batch.x[0, 0] - venv.batch.av_x[0]
        shown = [
            slot(obs[0], k)[SlotFeature.PRESENCE] == 1.0
            and slot(obs[0], k)[SlotFeature.DX] == pytest.approx(dx)
            for k in range(2)
        ]
        assert any(shown) == expected
        history.append(expected)
        if terminated[0] or truncated[0]:
            break
    assert history[0] is False and True in history  # it steps out into sight
    assert all(history[history.index(True) :])


# ----------------------------------------------------------------- random numbers


def test_environment_i_of_a_batch_runs_as_the_only_environment_seeded_s_plus_i():
    config = {**URBAN, "controlled": "both", "pedestrian_noise": 0.2}
    batch = CrosswalkVectorEnv(num_envs=4, config=config)
    alone = [CrosswalkVectorEnv(num_envs=1, config=config) for _ in range(4)]
    obs, infos = batch.reset(seed=20)
    single = [env.reset(seed=20 + i) for i, env in enumerate(alone)]
    rng = np.random.default_rng(0)
    for step in range(40):
        for i, (one_obs, one_info) in enumerate(single):
            for part, one in zip(obs, one_obs, strict=True):
                assert np.array_equal(part[i], one[0]), (step, i)
            for key in STREET_INFO_KEYS:
                assert np.array_equal(infos[key][i], one_info[key][0]), (step, i, key)
        av, ped = rng.integers(0, 6, size=4), rng.integers(0, 2, size=4)
        obs, rewards, terminated, truncated, infos = batch.step((av, ped))
        single = []
        for i, env in enumerate(alone):
            one_obs, one_reward, *_, one_info = env.step((av[i : i + 1], ped[i : i + 1]))
            assert one_reward[0] == rewards[i]
            single.append((one_obs, one_info))


def test_street_draws_keep_the_layout_block_after_the_start_and_steps_after_it():
    config = gym.make("crosswalk-v0", config=URBAN).unwrapped.config
    batch = StreetBatch(2, config)
    layout = LayoutDraws(groups=3, tries=1, row_sides=2, row_cars=6)
    assert batch.layout_draws == layout and layout.count == 3 * 2 + 3 * 1 + 2 * 6
    draws = batch.draws
    assert draws == StreetDraws(layout.count, 28, 3)
    assert draws.step_first(np.array([0]))[0] == 8 + layout.count
    assert draws.step_draws == 14 + 3 * 5
    assert list(draws.pedestrian_first(np.array([1]))[0]) == [
        8 + 21 + 29 + 14 + 5 * k for k in range(3)
    ]


def test_episode_stream_refuses_calls_no_street_episode_makes():
    stream = EpisodeStream(5, StreetDraws(layout=4, av=28, pedestrians=3))
    assert stream.random(4).shape == (4,)
    with pytest.raises(RuntimeError, match="no street layout's block"):
        stream.random(5)
    with pytest.raises(RuntimeError, match="AV normals"):
        stream.standard_normal(20)
    with pytest.raises(RuntimeError, match="pedestrians"):
        stream.standard_normal((2, 9))
    with pytest.raises(RuntimeError, match="no street layout's block"):
        EpisodeStream(5).random(4)


# ----------------------------------------------------------------- evaluation


class SteadyAV:
    """An AV that keeps its speed whoever crosses (it hits pedestrians, not only the first)."""

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return np.full(len(np.atleast_2d(obs)), int(AVAction.COAST), dtype=np.int64), state


def _replayed_outcome(config: dict[str, Any], seed: int, episode: int, av_policy, ped_policy):
    """Episode ``episode`` of a vector evaluation seeded ``seed``, replayed in the reference
    env: (collided, AV time to goal or NaN, the walk state the evaluator judges, the index of
    the pedestrian hit)."""
    venv = CrosswalkVectorEnv(num_envs=1, config=config, autoreset_mode="Disabled")
    venv.reset(seed=[episode_seed(seed, episode)])
    env = venv.reference_env(0)
    terminated = truncated = False
    while not (terminated or truncated):
        av_obs, ped_obs = env.observe_agent("av"), env.observe_agent("pedestrian")
        av = int(np.asarray(av_policy.predict(av_obs[None], deterministic=True)[0])[0])
        ped = int(np.asarray(ped_policy.predict(ped_obs[None], deterministic=True)[0])[0])
        _, _, terminated, truncated, info = env.step((av, ped))
    ttg = info["av_time_to_goal"]
    walk_state = env.scene.walk_states[max(env.scene.hit, 0)]
    return bool(info["collision"]), (ttg if ttg >= 0.0 else np.nan), walk_state, env.scene.hit


@pytest.mark.parametrize("av", ["cautious", "steady"])
def test_vector_evaluation_on_the_street_replays_in_the_reference_env(av):
    rule = CautiousAV(SlotObservation(3)) if av == "cautious" else SteadyAV()
    kwargs = {"env_config": URBAN, "av_model": rule, "progress": False}
    result = evaluate("1", 0.3, episodes=24, seed=4, engine="vector", batch_size=8, **kwargs)
    setting = get_setting("1")
    config = evaluation_config(setting, 0.3, 0.05, URBAN, "test")
    full = CrosswalkVectorEnv(num_envs=1, config=config).config  # every key, for the rules
    av_policy, ped_policy = resolve_policies(setting, rule, None, full, False)
    hits = []
    for episode in range(24):
        collided, ttg, walk_state, hit = _replayed_outcome(
            config, 4, episode, av_policy, ped_policy
        )
        assert collided == result.collided[episode], episode
        assert np.array_equal(ttg, result.av_durations[episode], equal_nan=True), episode
        assert np.array_equal(walk_state, result.walk_state[episode], equal_nan=True), episode
        hits.append(hit)
    assert np.isfinite(result.walk_state[:, Obs.TTC]).any()
    if av == "steady":  # it hits pedestrians other than the first, judged at their start
        assert any(hit > 0 for hit in hits) and result.collisions > 4
    else:
        assert result.av_arrivals > 12


def test_the_batch_size_does_not_change_a_street_evaluation():
    rule = CautiousAV(SlotObservation(3))
    kwargs = {"env_config": URBAN, "av_model": rule, "progress": False, "engine": "vector"}
    small = evaluate("1", 0.2, episodes=30, batch_size=7, **kwargs)
    large = evaluate("1", 0.2, episodes=30, batch_size=30, **kwargs)
    assert np.array_equal(small.collided, large.collided)
    assert np.array_equal(small.av_durations, large.av_durations, equal_nan=True)
    assert np.array_equal(small.walk_state, large.walk_state, equal_nan=True)


def _two_sided_close(a: float, b: float, se: float, sigmas: float = 4.0) -> bool:
    return abs(a - b) <= sigmas * se + 1e-12


@pytest.mark.slow
def test_both_engines_give_statistically_similar_street_results():
    # their random numbers differ, their model does not: rates within 4 standard errors
    rule = CautiousAV(SlotObservation(3))
    kwargs = {"env_config": URBAN, "av_model": rule, "progress": False, "seed": 1}
    episodes = 600
    ref = evaluate("1", 0.3, episodes=episodes, engine="reference", **kwargs)
    vec = evaluate("1", 0.3, episodes=episodes, engine="vector", **kwargs)
    for count in ("collisions", "timeouts", "av_arrivals", "ped_arrivals"):
        p1, p2 = getattr(ref, count) / episodes, getattr(vec, count) / episodes
        pooled = (p1 + p2) / 2
        se = np.sqrt(2 * pooled * (1 - pooled) / episodes)
        assert _two_sided_close(p1, p2, se), (count, p1, p2)
    for durations in ("av_durations", "ped_durations"):
        a, b = getattr(ref, durations), getattr(vec, durations)
        a, b = a[~np.isnan(a)], b[~np.isnan(b)]
        se = np.sqrt(a.var() / len(a) + b.var() / len(b))
        assert _two_sided_close(a.mean(), b.mean(), se), (durations, a.mean(), b.mean())
    assert ref.collisions + vec.collisions > 0
