"""The batched vector env against the reference (highway-env) env, and its Gymnasium API.

The equivalence tests drive a CrosswalkVectorEnv and, for every one of its episodes, the
reference env replaying it (``reference_env``: the same starting state and noise draws), with
the same actions, and compare every observation, reward, end flag and info, bit for bit.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

from highway_crosswalk.envs.crosswalk_env import CrosswalkEnv
from highway_crosswalk.envs.random_streams import (
    EpisodeStream,
    episode_keys,
    standard_normals,
    uniforms,
)
from highway_crosswalk.envs.vector_env import CrosswalkVectorEnv

#: Info keys compared between the two envs (all of the reference env's but highway-env's
#: duplicates ``speed`` and ``crashed``, compared too, and ``action``).
INFO_KEYS = (
    "collision",
    "av_arrived",
    "pedestrian_arrived",
    "ttc",
    "time",
    "av_time_to_goal",
    "pedestrian_time_to_goal",
    "av_speed",
    "av_acceleration",
    "av_action",
    "pedestrian_action",
    "agents_rewards",
    "agents_terminated",
    "speed",
    "crashed",
    "action",
)


def _agent_obs(obs: Any, slot: int) -> Any:
    if isinstance(obs, tuple):
        return tuple(part[slot] for part in obs)
    return obs[slot]


def _assert_same(reference: Any, vector: Any, what: str) -> None:
    if isinstance(reference, tuple):
        for ref_part, vec_part in zip(reference, vector, strict=True):
            _assert_same(ref_part, vec_part, what)
        return
    ref, vec = np.asarray(reference, dtype=np.float64), np.asarray(vector, dtype=np.float64)
    assert np.array_equal(ref, vec), f"{what}: reference {reference!r} != vector {vector!r}"


def _assert_info(reference: dict[str, Any], vector: dict[str, Any], slot: int, what: str) -> None:
    for key in INFO_KEYS:
        assert vector[f"_{key}"][slot]
        _assert_same(reference[key], vector[key][slot], f"{what} info[{key!r}]")


def _actions(env: CrosswalkVectorEnv, rng: np.random.Generator, walk: float) -> Any:
    """Random actions, the pedestrian walking with probability ``walk`` (so that some
    episodes time out and some collide)."""
    n = env.num_envs
    av = rng.integers(0, 6, size=n)
    ped = (rng.random(n) < walk).astype(np.int64)
    controlled = env.config["controlled"]
    return {"av": av, "pedestrian": ped, "both": (av, ped)}[controlled]


def _slot_action(actions: Any, slot: int) -> Any:
    if isinstance(actions, tuple):
        return (int(actions[0][slot]), int(actions[1][slot]))
    return int(actions[slot])


def replay_against_reference(
    config: dict[str, Any], num_envs: int = 48, steps: int = 260, walk: float = 0.3, seed: int = 7
) -> dict[str, int]:
    """Step the vector env and each episode's reference replay side by side; count the
    episode ends seen, by kind."""
    venv = CrosswalkVectorEnv(num_envs=num_envs, config=config)
    obs, infos = venv.reset(seed=seed)
    refs: list[CrosswalkEnv] = []
    for slot in range(num_envs):
        ref = venv.reference_env(slot)
        ref_obs, ref_info = ref.observation_type.observe(), ref._info(None)
        _assert_same(ref_obs, _agent_obs(obs, slot), f"reset obs {slot}")
        _assert_info(ref_info, infos, slot, f"reset {slot}")
        refs.append(ref)
    ended = np.zeros(num_envs, dtype=bool)
    counts = {"collision": 0, "terminated": 0, "truncated": 0, "restarted": 0}
    rng = np.random.default_rng(seed)
    for step in range(steps):
        actions = _actions(venv, rng, walk)
        obs, rewards, terminated, truncated, infos = venv.step(actions)
        for slot in range(num_envs):
            what = f"step {step} env {slot}"
            if ended[slot]:  # NEXT_STEP: this step started its next episode
                refs[slot] = ref = venv.reference_env(slot)
                _assert_same(ref.observation_type.observe(), _agent_obs(obs, slot), what)
                _assert_info(ref._info(None), infos, slot, what)
                assert rewards[slot] == 0.0 and not terminated[slot] and not truncated[slot]
                counts["restarted"] += 1
                continue
            r_obs, r_reward, r_term, r_trunc, r_info = refs[slot].step(_slot_action(actions, slot))
            _assert_same(r_obs, _agent_obs(obs, slot), f"{what} obs")
            assert r_reward == rewards[slot], what
            assert (r_term, r_trunc) == (terminated[slot], truncated[slot]), what
            _assert_info(r_info, infos, slot, what)
            counts["collision"] += r_info["collision"]
            counts["terminated"] += r_term
            counts["truncated"] += r_trunc
        ended = terminated | truncated
    return counts


@pytest.mark.parametrize(
    "config",
    [
        pytest.param({"pedestrian_noise": 0.3}, id="setting-1"),
        pytest.param(
            {"controlled": "pedestrian", "av_noise": 0.2, "timeout": 8.0},
            id="pedestrian",
            marks=pytest.mark.slow,  # (the setting-1, multi-agent and exploring cases stay fast)
        ),
        pytest.param(
            {"controlled": "both", "collision_margin": 1.5, "pedestrian_noise": 0.1},
            id="multi-agent",
        ),
        pytest.param(
            {"pedestrian_stops": "sidewalk", "simulation_frequency": 30, "av_noise": 0.0},
            id="sidewalk-3-frames",
            marks=pytest.mark.slow,  # (the setting-1, multi-agent and exploring cases stay fast),
        ),
        pytest.param(
            {"controlled": "both", "pedestrian_stops": "never", "normalize_observation": False},
            id="never-unscaled",
            marks=pytest.mark.slow,  # (the setting-1, multi-agent and exploring cases stay fast),
        ),
        pytest.param(
            {"exploring_starts": 0.6, "exploring_positions": "uniform", "speed_limit": 30.0},
            id="exploring-uniform",
            marks=pytest.mark.slow,  # (the setting-1, multi-agent and exploring cases stay fast),
        ),
        pytest.param(
            {"exploring_starts": 1.0, "street_widths": (6.0,), "sides": ("right",)},
            id="exploring-ttc-one-street",
        ),
    ],
)
def test_vector_env_replays_the_reference_env_bit_for_bit(config: dict[str, Any]) -> None:
    counts = replay_against_reference(config)
    # the run saw every kind of end, so each code path was compared
    assert counts["terminated"] > 0 and counts["restarted"] > 0
    if config.get("controlled") != "pedestrian":
        assert counts["truncated"] > 0
    assert counts["collision"] > 0


def test_the_av_speed_clip_above_highway_envs_max_speed_matches_the_reference() -> None:
    # accelerating for 14 s from up to 50 km/h passes 40 m/s only with the goal far away
    counts = replay_against_reference(
        {"av_goal_distance": 500.0, "timeout": 14.0, "initial_speed_range": (140.0, 140.0)},
        num_envs=8,
        steps=150,
        walk=0.0,
    )
    assert counts["truncated"] > 0


def test_a_learned_policy_plays_the_other_agent_as_in_the_reference() -> None:
    class FixedPolicy:
        """A model stand-in: SB3's predict and action space, braking softly."""

        action_space = gym.spaces.Discrete(6)

        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            return np.full(len(np.atleast_2d(obs)), 2, dtype=np.int64), state

    counts = replay_against_reference(
        {"controlled": "pedestrian", "av_policy": FixedPolicy()}, num_envs=16, steps=120
    )
    assert counts["terminated"] > 0


def test_make_vec_returns_the_vector_env_for_every_id() -> None:
    for env_id, controlled in (
        ("crosswalk-v0", "av"),
        ("crosswalk-pedestrian-v0", "pedestrian"),
        ("crosswalk-multi-agent-v0", "both"),
    ):
        envs = gym.make_vec(env_id, num_envs=4, config={"pedestrian_noise": 0.2})
        assert isinstance(envs, CrosswalkVectorEnv)
        assert envs.config["controlled"] == controlled and envs.config["pedestrian_noise"] == 0.2
        obs, _ = envs.reset(seed=0)
        assert envs.observation_space.contains(obs)
        envs.action_space.seed(0)
        obs, *_ = envs.step(envs.action_space.sample())
        assert envs.observation_space.contains(obs)
        envs.close()
    sync = gym.make_vec("crosswalk-v0", num_envs=2, vectorization_mode="sync")
    assert isinstance(sync, gym.vector.SyncVectorEnv)
    sync.close()


#: The per-agent info keys, (N, 2) arrays of one numeric dtype in both vector envs.
PER_AGENT_INFOS = {"agents_rewards": np.float64, "agents_terminated": np.bool_}


@pytest.mark.parametrize("env_id", ["crosswalk-v0", "crosswalk-multi-agent-v0"])
@pytest.mark.parametrize("mode", ["sync", "vector_entry_point"])
def test_per_agent_infos_stack_to_n_by_2_arrays(env_id: str, mode: str) -> None:
    """``gymnasium.make_vec(..., vectorization_mode="sync")`` stacks the reference env's infos
    as the batched env gives them: not (N,) arrays of tuples (dtype object)."""
    envs = gym.make_vec(f"highway_crosswalk:{env_id}", num_envs=3, vectorization_mode=mode)
    envs.action_space.seed(0)
    _, info = envs.reset(seed=0)
    per_agent = {**PER_AGENT_INFOS, **({"action": np.int64} if "multi" in env_id else {})}
    for step in range(40):
        for key, dtype in per_agent.items():
            assert info[key].shape == (3, 2) and info[key].dtype == dtype, (key, step, mode)
        _, _, _, _, info = envs.step(envs.action_space.sample())
    assert info["agents_rewards"].sum() < 0.0  # the step penalties
    envs.close()
    single = gym.make(env_id)
    _, info = single.reset(seed=0)
    for key, dtype in per_agent.items():
        assert isinstance(info[key], np.ndarray) and info[key].shape == (2,)
        assert info[key].dtype == dtype


def test_environment_i_of_a_batch_runs_as_the_only_environment_seeded_s_plus_i() -> None:
    batch = CrosswalkVectorEnv(num_envs=5, config={"pedestrian_noise": 0.4})
    alone = CrosswalkVectorEnv(num_envs=1, config={"pedestrian_noise": 0.4})
    batch_obs, _ = batch.reset(seed=10)
    alone_obs, _ = alone.reset(seed=13)
    rng = np.random.default_rng(0)
    for _ in range(300):  # several episodes each, through autoresets
        actions = rng.integers(0, 6, size=5)
        assert np.array_equal(batch_obs[3], alone_obs[0])
        batch_obs, batch_reward, *_ = batch.step(actions)
        alone_obs, alone_reward, *_ = alone.step(actions[3:4])
        assert batch_reward[3] == alone_reward[0]


def test_seeds_reproduce_and_unseeded_batches_differ() -> None:
    first, again, other = (CrosswalkVectorEnv(num_envs=3) for _ in range(3))
    assert np.array_equal(first.reset(seed=4)[0], again.reset(seed=4)[0])
    assert not np.array_equal(first.reset(seed=4)[0], other.reset()[0])
    listed = CrosswalkVectorEnv(num_envs=3)
    assert np.array_equal(listed.reset(seed=[4, 5, 6])[0], first.reset(seed=4)[0])
    # seed=None goes on to the next episodes, not the same ones again
    assert not np.array_equal(first.reset()[0], again.reset(seed=4)[0])


def test_same_step_autoreset_returns_the_final_observation_in_the_info() -> None:
    same = CrosswalkVectorEnv(num_envs=6, autoreset_mode=AutoresetMode.SAME_STEP)
    nxt = CrosswalkVectorEnv(num_envs=6)
    same.reset(seed=1)
    next_obs, _ = nxt.reset(seed=1)
    ended_at_all = False
    for _ in range(200):
        actions = np.full(6, 5)  # accelerate: every AV arrives
        s_obs, s_rew, s_term, s_trunc, s_info = same.step(actions)
        n_obs, n_rew, n_term, n_trunc, n_info = nxt.step(actions)
        assert np.array_equal(s_rew, n_rew) and np.array_equal(s_term, n_term)
        ended = s_term | s_trunc
        for slot in np.flatnonzero(ended):
            ended_at_all = True
            assert np.array_equal(s_info["final_obs"][slot], n_obs[slot])
            assert s_info["final_info"]["av_arrived"][slot] == n_info["av_arrived"][slot]
        if ended.any():  # the next step of NEXT_STEP gives the new episodes' first obs
            n_obs, *_ = nxt.step(actions)
            assert np.array_equal(s_obs[ended], n_obs[ended])
            break
    assert ended_at_all


def test_disabled_autoreset_refuses_ended_episodes_until_reset_mask() -> None:
    envs = CrosswalkVectorEnv(num_envs=3, autoreset_mode="Disabled")
    envs.reset(seed=0)
    ended = np.zeros(3, dtype=bool)
    while not ended.any():
        _, _, terminated, truncated, _ = envs.step(np.full(3, 5))
        ended = terminated | truncated
    with pytest.raises(RuntimeError, match="reset_mask"):
        envs.step(np.full(3, 5))
    before = envs.batch.obs.copy()
    obs, infos = envs.reset(options={"reset_mask": ended})
    assert np.array_equal(obs[~ended], before[0][~ended])  # the others go on untouched
    assert infos["_collision"].tolist() == ended.tolist()
    envs.step(np.full(3, 3))


def test_the_reconfiguring_reset_applies_to_every_environment() -> None:
    envs = CrosswalkVectorEnv(num_envs=4)
    envs.reset(seed=0, options={"config": {"street_widths": (7.5,), "duration": 3.0}})
    assert np.all(envs.batch.width == 7.5) and envs.config["timeout"] == 3.0
    steps = 0
    truncated = np.zeros(4, dtype=bool)
    while not truncated.any():
        _, _, _, truncated, _ = envs.step(np.full(4, 0))  # brake: nobody arrives
        steps += 1
    assert steps == 30


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"num_envs": 0}, "num_envs"),
        ({"render_mode": "rgb_array"}, "does not render"),
        ({"config": {"observation": {"type": "Kinematics"}}}, "vectorises the paper's"),
        ({"config": {"action": {"type": "ContinuousAction"}}}, "vectorises the paper's"),
        ({"config": {"pedestrain_noise": 0.1}}, "pedestrian_noise"),
        ({"autoreset_mode": "sometimes"}, "autoreset_mode"),
    ],
)
def test_bad_arguments_raise_clear_errors(kwargs: dict[str, Any], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        CrosswalkVectorEnv(**{"num_envs": 2, **kwargs})


def test_bad_actions_seeds_and_options_raise_clear_errors() -> None:
    envs = CrosswalkVectorEnv(num_envs=2)
    with pytest.raises(RuntimeError, match="reset"):
        envs.step(np.zeros(2, dtype=np.int64))
    envs.reset(seed=0)
    for bad in (np.array([0, 6]), np.array([0.0, 1.0]), np.zeros(3, dtype=np.int64)):
        with pytest.raises(ValueError, match="Invalid av actions"):
            envs.step(bad)
    with pytest.raises(ValueError, match="one entry per environment"):
        envs.reset(seed=[1, 2, 3])
    with pytest.raises(ValueError, match="non-negative"):
        envs.reset(seed=-1)
    with pytest.raises(ValueError, match="Unknown reset option"):
        envs.reset(options={"mask": None})
    with pytest.raises(ValueError, match="slot"):
        envs.reference_env(2)
    both = CrosswalkVectorEnv(num_envs=2, defaults={"controlled": "both"})
    both.reset(seed=0)
    with pytest.raises(ValueError, match="pair of action arrays"):
        both.step(np.zeros(2, dtype=np.int64))


def test_counter_based_numbers_are_uniform_normal_and_independent_across_keys() -> None:
    keys = episode_keys(np.arange(2000), np.zeros(2000))
    u = uniforms(keys, np.zeros(2000, dtype=np.uint64), 50).ravel()
    assert 0.0 <= u.min() and u.max() < 1.0
    assert abs(u.mean() - 0.5) < 0.005 and abs(u.var() - 1 / 12) < 0.002
    z = standard_normals(keys, np.full(2000, 8, dtype=np.uint64), 50)
    assert abs(z.mean()) < 0.01 and abs(z.std() - 1.0) < 0.01
    # neighbouring keys and neighbouring draws are uncorrelated
    assert abs(np.corrcoef(z[:-1, 0], z[1:, 0])[0, 1]) < 0.05
    assert abs(np.corrcoef(z[:, 0], z[:, 1])[0, 1]) < 0.05
    assert len(np.unique(episode_keys(np.arange(100), np.arange(100) % 7))) == 100


def test_episode_stream_refuses_more_draws_than_a_starting_state_makes() -> None:
    stream = EpisodeStream(episode_keys(np.array([3]), np.array([0]))[0])
    for _ in range(3):
        assert 0 <= stream.integers(5) < 5
    with pytest.raises(RuntimeError, match="integers"):
        stream.integers(5)
