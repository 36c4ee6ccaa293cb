"""Unit tests of the level-2 DQN components on hand-made batches (highway_crosswalk.agents)."""

from __future__ import annotations

import zipfile

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from torch import nn

import highway_crosswalk  # noqa: F401  (registers the env ids)
from highway_crosswalk.agents import (
    AV_RANDOM_ACTION_PROBABILITIES,
    PEDESTRIAN_RANDOM_ACTION_PROBABILITIES,
    EpisodeEpsilonSchedule,
    load_agent,
)
from highway_crosswalk.agents import hyperparams as hp
from highway_crosswalk.agents.dqn import CombinedNStepReplayBuffer, CrosswalkDQN, DuelingQNetwork
from highway_crosswalk.agents.exploration import (
    MAX_HELD_DECISIONS,
    HeldRandomAction,
    expected_random_acceleration,
)
from highway_crosswalk.envs.actions import AV_ACCELERATIONS

OBS_SPACE = spaces.Box(-np.inf, np.inf, (10,), np.float32)


def make_model(n_actions: int = 6, **kwargs) -> CrosswalkDQN:
    return CrosswalkDQN(
        observation_space=OBS_SPACE, action_space=spaces.Discrete(n_actions), seed=0, **kwargs
    )


class Table(nn.Module):
    """A fake Q-network: row ``int(obs[:, 0])`` of a fixed table of Q-values."""

    def __init__(self, table: list[list[float]]) -> None:
        super().__init__()
        self.table = th.tensor(table, dtype=th.float32)

    def forward(self, obs: th.Tensor) -> th.Tensor:
        return self.table[obs[:, 0].long()]


# ----------------------------------------------------------------- double DQN target


def test_double_dqn_target_equals_its_formula():
    model = make_model(n_actions=3, gamma=0.9)
    # Online net: argmax at s'=0 is action 2, at s'=1 action 0. Target net values differ.
    model.q_net = Table([[0.0, 1.0, 5.0], [9.0, 1.0, 2.0]])
    model.q_net_target = Table([[10.0, 20.0, 3.0], [4.0, 30.0, 6.0]])
    next_obs = th.zeros(3, 10)
    next_obs[1, 0] = 1.0
    next_obs[2, 0] = 1.0
    rewards = th.tensor([[1.0], [-0.5], [2.0]])
    dones = th.tensor([[0.0], [0.0], [1.0]])
    discounts = th.tensor([[0.9], [0.81], [0.729]])
    target = model.td_target(rewards, dones, discounts, next_obs)
    # y = r + (1 - d) * discount * Q_target(s', argmax_a Q_online(s', a))
    expected = th.tensor([[1.0 + 0.9 * 3.0], [-0.5 + 0.81 * 4.0], [2.0]])
    assert th.allclose(target, expected)

    model.double_q = False  # plain DQN: max over the target net
    plain = model.td_target(rewards, dones, discounts, next_obs)
    assert th.allclose(plain, th.tensor([[1.0 + 0.9 * 20.0], [-0.5 + 0.81 * 30.0], [2.0]]))


def test_advantage_learning_target_subtracts_alpha_times_the_action_gap():
    model = make_model(n_actions=3, gamma=0.9, advantage_learning=0.75)
    model.q_net = Table([[0.0, 1.0, 5.0], [9.0, 1.0, 2.0]])
    model.q_net_target = Table([[10.0, 20.0, 3.0], [4.0, 30.0, 6.0]])
    obs = th.zeros(2, 10)
    obs[1, 0] = 1.0  # the first transition from state 0, the second from state 1
    next_obs = th.zeros(2, 10)
    actions = th.tensor([[1], [2]])
    rewards = th.tensor([[1.0], [-0.5]])
    dones = th.tensor([[0.0], [1.0]])
    target = model.td_target(rewards, dones, 0.9, next_obs, obs, actions)
    # double DQN from s' = 0 (online argmax 2: target value 3), then minus alpha times
    # max_b Q_target(s, b) - Q_target(s, a): 20 - 20 = 0 and 30 - 6 = 24
    expected = th.tensor([[1.0 + 0.9 * 3.0 - 0.0], [-0.5 - 0.75 * 24.0]])
    assert th.allclose(target, expected)
    with pytest.raises(ValueError, match="observations and actions"):
        model.td_target(rewards, dones, 0.9, next_obs)
    model.advantage_learning = 0.0  # the paper's target: no observations needed
    assert th.allclose(
        model.td_target(rewards, dones, 0.9, next_obs), th.tensor([[1.0 + 0.9 * 3.0], [-0.5]])
    )


@pytest.mark.parametrize("alpha", [-0.1, 1.0, 1.5, float("nan"), True, "0.5"])
def test_bad_advantage_learning_is_refused(alpha):
    with pytest.raises(ValueError, match="advantage_learning must be a number in"):
        make_model(6, advantage_learning=alpha)


def test_double_q_is_the_default_and_an_argument():
    assert make_model().double_q is True
    assert make_model(double_q=False).double_q is False


# ----------------------------------------------------------------- dueling head


def test_dueling_output_equals_v_plus_a_minus_mean_a():
    model = make_model()
    q_net = model.q_net
    assert isinstance(q_net, DuelingQNetwork) and q_net.dueling
    obs = th.randn(7, 10, generator=th.Generator().manual_seed(1))
    with th.no_grad():
        hidden = q_net.trunk(obs)
        value = q_net.value_head(hidden)
        advantage = q_net.advantage_head(hidden)
        q = q_net(obs)
    assert value.shape == (7, 1) and advantage.shape == (7, 6)
    assert th.allclose(q, value + advantage - advantage.mean(dim=1, keepdim=True), atol=1e-6)
    # The mean advantage is removed: the mean Q-value over actions is V.
    assert th.allclose(q.mean(dim=1, keepdim=True), value, atol=1e-6)


def test_dueling_combine_on_hand_made_numbers():
    value = th.tensor([[2.0], [-1.0]])
    advantage = th.tensor([[1.0, 2.0, 3.0], [0.0, 0.0, 6.0]])
    q = DuelingQNetwork.combine(value, advantage)
    assert th.allclose(q, th.tensor([[1.0, 2.0, 3.0], [-3.0, -3.0, 3.0]]))


def test_dueling_false_is_sb3s_plain_q_network():
    model = make_model(dueling=False)
    assert not model.q_net.dueling
    assert isinstance(model.q_net.q_net, nn.Sequential)
    assert not hasattr(model.q_net, "value_head")


# ----------------------------------------------------------------- combined replay, n-step


def fill(buffer: CombinedNStepReplayBuffer, n: int, episode_length: int = 10) -> None:
    for i in range(n):
        obs = np.full((1, 10), i, dtype=np.float32)
        done = (i + 1) % episode_length == 0
        buffer.add(
            obs,
            obs + 1,
            np.array([i % 6]),
            np.array([float(i)]),
            np.array([done]),
            [{"TimeLimit.truncated": False}],
        )


@pytest.mark.parametrize("n_added", [1, 5, 100, 250])  # 250 > capacity: wrapped around
def test_every_sampled_batch_holds_the_newest_transition(n_added):
    buffer = CombinedNStepReplayBuffer(
        200, OBS_SPACE, spaces.Discrete(6), n_steps=3, gamma=0.9, combined=True, seed=0
    )
    fill(buffer, n_added)
    newest_obs = float(n_added - 1)
    for _ in range(50):
        batch = buffer.sample(32)
        assert batch.observations.shape == (32, 10)
        assert batch.observations[-1, 0].item() == newest_obs
        assert (batch.observations[:, 0] == newest_obs).any()


def test_uniform_replay_when_combined_is_off():
    buffer = CombinedNStepReplayBuffer(1000, OBS_SPACE, spaces.Discrete(6), combined=False, seed=0)
    fill(buffer, 1000)
    hits = sum(bool((buffer.sample(8).observations[:, 0] == 999.0).any()) for _ in range(50))
    assert hits < 10  # about 50 * 8 / 999 = 0.4 expected


def test_sampling_uses_the_buffers_own_generator():
    def draws(seed):
        buffer = CombinedNStepReplayBuffer(500, OBS_SPACE, spaces.Discrete(6), seed=seed)
        fill(buffer, 300)
        np.random.seed(123)  # noqa: NPY002 - the global generator must not matter
        return buffer.sample(16).observations[:, 0].numpy()

    np.testing.assert_array_equal(draws(1), draws(1))
    assert not np.array_equal(draws(1), draws(2))


def short_trajectory(gamma: float, last_timeout: bool) -> CombinedNStepReplayBuffer:
    """One 5-step episode with rewards 1..5, then one step of the next episode."""
    buffer = CombinedNStepReplayBuffer(
        100, OBS_SPACE, spaces.Discrete(6), n_steps=3, gamma=gamma, combined=False, seed=0
    )
    for t in range(5):
        obs = np.full((1, 10), t, dtype=np.float32)
        buffer.add(
            obs,
            obs + 1,
            np.array([0]),
            np.array([t + 1.0]),
            np.array([t == 4]),
            [{"TimeLimit.truncated": t == 4 and last_timeout}],
        )
    obs = np.full((1, 10), 100, dtype=np.float32)
    buffer.add(obs, obs + 1, np.array([0]), np.array([50.0]), np.array([False]), [{}])
    return buffer


def test_n_step_return_of_a_short_trajectory():
    gamma = 0.9
    batch = short_trajectory(gamma, last_timeout=False)._get_samples(np.array([0, 2, 3, 4]))
    rewards = batch.rewards.numpy().ravel()
    # t=0: 1 + 0.9*2 + 0.81*3, bootstrapping from s_3 with gamma^3.
    np.testing.assert_allclose(rewards[0], 1 + gamma * 2 + gamma**2 * 3, rtol=1e-6)
    # t=2: 3 + 0.9*4 + 0.81*5, the episode ends at t=4 (terminal): no bootstrap.
    np.testing.assert_allclose(rewards[1], 3 + gamma * 4 + gamma**2 * 5, rtol=1e-6)
    # t=3: 4 + 0.9*5, cut at the terminal step, never across into the next episode.
    np.testing.assert_allclose(rewards[2], 4 + gamma * 5, rtol=1e-6)
    np.testing.assert_allclose(rewards[3], 5.0, rtol=1e-6)
    np.testing.assert_allclose(batch.next_observations[:, 0].numpy(), [3.0, 5.0, 5.0, 5.0])
    np.testing.assert_allclose(batch.dones.numpy().ravel(), [0.0, 1.0, 1.0, 1.0])
    np.testing.assert_allclose(
        batch.discounts.numpy().ravel(), [gamma**3, gamma**3, gamma**2, gamma], rtol=1e-6
    )


def test_n_step_return_bootstraps_after_a_timeout():
    batch = short_trajectory(0.9, last_timeout=True)._get_samples(np.array([3]))
    np.testing.assert_allclose(batch.rewards.numpy().ravel(), [4 + 0.9 * 5], rtol=1e-6)
    assert batch.dones.item() == 0.0  # truncated: the target bootstraps from s_5
    np.testing.assert_allclose(batch.discounts.item(), 0.81, rtol=1e-6)


def test_n_steps_argument_reaches_the_buffer():
    assert make_model(n_steps=5).replay_buffer.n_steps == 5
    assert make_model().replay_buffer.combined is True
    assert make_model(combined_replay=False).replay_buffer.combined is False
    assert make_model().replay_buffer.buffer_size == 50_000


# ----------------------------------------------------------------- exploration


def test_epsilon_schedule_at_the_papers_episodes():
    schedule = EpisodeEpsilonSchedule(250, 800, 0.01)
    assert schedule(0) == 1.0
    assert schedule(249) == 1.0
    assert schedule(250) == 1.0
    assert schedule(800) == pytest.approx(0.01)
    assert schedule(8000) == pytest.approx(0.01)
    # exponential: halfway through the decay (in episodes) epsilon is the geometric mean.
    assert schedule(525) == pytest.approx(0.1)
    values = [schedule(e) for e in range(250, 801)]
    assert all(a > b for a, b in zip(values, values[1:], strict=False))


def test_epsilon_schedule_rejects_bad_values():
    with pytest.raises(ValueError, match="floor"):
        EpisodeEpsilonSchedule(250, 800, 0.0)
    with pytest.raises(ValueError, match="random_episodes"):
        EpisodeEpsilonSchedule(900, 800, 0.1)


def test_model_epsilon_follows_its_episode_counter():
    model = make_model()
    floor = hp.EXPLORATION_FINAL_EPS
    for episode, epsilon in ((0, 1.0), (250, 1.0), (525, floor**0.5), (800, floor), (8000, floor)):
        model._episode_num = episode
        assert model.current_epsilon() == pytest.approx(epsilon)


def test_av_random_actions_have_non_negative_expected_acceleration():
    p = np.asarray(AV_RANDOM_ACTION_PROBABILITIES)
    assert p.sum() == pytest.approx(1.0)
    assert expected_random_acceleration() >= 0.0
    assert expected_random_acceleration() == pytest.approx(float(p @ AV_ACCELERATIONS))
    assert p[4] + p[5] > 0.5  # acceleration actions get more mass
    # uniform would brake on average
    assert float(np.full(6, 1 / 6) @ AV_ACCELERATIONS) < 0


def test_random_actions_follow_the_documented_distribution():
    av = make_model(6)
    ped = make_model(2)
    av_draws = av.random_actions(60_000)
    ped_draws = ped.random_actions(20_000)
    np.testing.assert_allclose(
        np.bincount(av_draws, minlength=6) / 60_000, AV_RANDOM_ACTION_PROBABILITIES, atol=0.01
    )
    np.testing.assert_allclose(
        np.bincount(ped_draws, minlength=2) / 20_000,
        PEDESTRIAN_RANDOM_ACTION_PROBABILITIES,
        atol=0.015,
    )
    assert AV_ACCELERATIONS[av_draws].mean() >= 0.0


def test_fully_random_episodes_draw_from_the_biased_distribution():
    model = make_model(6, exploration_zeta=None)  # independent draws, one per decision
    obs = np.zeros(10, dtype=np.float32)
    actions = np.array([int(model.predict(obs)[0]) for _ in range(3000)])
    np.testing.assert_allclose(
        np.bincount(actions, minlength=6) / 3000, AV_RANDOM_ACTION_PROBABILITIES, atol=0.03
    )
    # past the decay, greedy but for the floor's share of random actions
    model._episode_num = 8000
    greedy = int(model.predict(obs, deterministic=True)[0])
    actions = np.array([int(model.predict(obs)[0]) for _ in range(3000)])
    random_share = hp.EXPLORATION_FINAL_EPS * (1 - AV_RANDOM_ACTION_PROBABILITIES[greedy])
    assert (actions != greedy).mean() == pytest.approx(random_share, abs=0.015)


def test_exploration_does_not_touch_the_global_numpy_generator():
    model = make_model(6)
    np.random.seed(7)  # noqa: NPY002 - the test checks it stays untouched
    before = np.random.get_state()[1].copy()  # noqa: NPY002
    for _ in range(50):
        model.predict(np.zeros(10, dtype=np.float32))
    model.predict(np.zeros((4, 10), dtype=np.float32))
    np.testing.assert_array_equal(np.random.get_state()[1], before)  # noqa: NPY002


def test_predict_batches_flip_one_coin_per_observation():
    model = make_model(6, exploration_final_eps=0.01, exploration_zeta=None)
    model._episode_num = 525  # epsilon 0.1
    obs = np.zeros((2000, 10), dtype=np.float32)
    greedy = model.predict(obs, deterministic=True)[0]
    actions = model.predict(obs)[0]
    assert actions.shape == (2000,)
    changed = (actions != greedy).mean()
    assert 0.03 < changed < 0.15  # about 0.1 * (1 - p[greedy])


def test_bad_random_action_probabilities_are_rejected():
    with pytest.raises(ValueError, match="random_action_probabilities"):
        make_model(6, random_action_probabilities=(0.5, 0.5))


def _run_lengths(actions: np.ndarray) -> np.ndarray:
    """Lengths of the runs of equal consecutive actions."""
    edges = np.flatnonzero(np.diff(actions)) + 1
    return np.diff(np.concatenate([[0], edges, [len(actions)]]))


def test_held_random_actions_come_in_zeta_distributed_runs():
    """With exploration_zeta, a random action is kept for n ~ Zeta(mu) decisions (at most
    MAX_HELD_DECISIONS); without it, consecutive random actions are independent."""
    obs = np.zeros(10, dtype=np.float32)
    held = make_model(6, exploration_zeta=2.0)
    fresh = make_model(6, exploration_zeta=None)
    held_actions = np.array([int(held.predict(obs)[0]) for _ in range(20_000)])
    fresh_actions = np.array([int(fresh.predict(obs)[0]) for _ in range(20_000)])
    # independent draws repeat with probability sum(p^2) = 0.25; held ones far more often
    assert np.mean(fresh_actions[1:] == fresh_actions[:-1]) == pytest.approx(0.25, abs=0.02)
    assert np.mean(held_actions[1:] == held_actions[:-1]) > 0.6
    assert _run_lengths(held_actions).max() <= 2 * MAX_HELD_DECISIONS  # two holds may match
    # the actions still follow the agent's distribution
    np.testing.assert_allclose(
        np.bincount(held_actions, minlength=6) / 20_000, AV_RANDOM_ACTION_PROBABILITIES, atol=0.04
    )


def test_hold_decides_as_documented():
    """HeldRandomAction: the coin, the action and the length drawn in that order; the held
    action repeated without a draw; a new episode ends the hold; a greedy decision draws the
    coin only."""
    rng, twin = np.random.default_rng(3), np.random.default_rng(3)
    hold = HeldRandomAction(2.0)
    action = hold.decide(rng, 1.0, 0, lambda: int(rng.integers(6)))
    assert twin.random() < 1.0
    assert action == int(twin.integers(6))
    length = min(int(twin.zipf(2.0)), MAX_HELD_DECISIONS)
    assert hold.left == length - 1
    for _ in range(length - 1):  # repeated, nothing drawn
        assert hold.decide(rng, 1.0, 0, lambda: 99) == action
    assert rng.random() == twin.random()
    hold.left = 5
    assert hold.decide(rng, 0.0, 1, lambda: 99) is None  # a new episode: coin flip, greedy
    assert hold.left == 0
    assert rng.random() == (twin.random(), twin.random())[1]


def test_held_actions_are_not_saved_and_exploration_zeta_is(tmp_path):
    model = make_model(6, exploration_zeta=1.5)
    for _ in range(10):
        model.predict(np.zeros(10, dtype=np.float32))
    model.save(tmp_path / "m.zip")
    with zipfile.ZipFile(tmp_path / "m.zip") as archive:
        data = archive.read("data").decode()
    assert "_held_actions" not in data
    loaded = load_agent(tmp_path / "m.zip", agent="av")
    assert loaded.exploration_zeta == 1.5
    assert int(loaded.predict(np.zeros(10, dtype=np.float32))[0]) in range(6)


@pytest.mark.parametrize("zeta", [1.0, 0.5, -2, float("inf"), "2", True])
def test_bad_exploration_zeta_is_refused(zeta):
    with pytest.raises(ValueError, match="exploration_zeta"):
        make_model(6, exploration_zeta=zeta)


# ----------------------------------------------------------------- learning, save, load


def test_learns_through_sb3s_own_loop_and_counts_episodes():
    env = gym.make("crosswalk-v0", config={"collision_margin": 1.5})
    model = CrosswalkDQN(
        env=env, seed=0, learning_starts=50, random_episodes=2, epsilon_decay_end=5
    )
    model.learn(400)
    assert model._episode_num > 5
    assert model._n_updates == 400 - 50  # one gradient step per env step past learning_starts
    assert model.exploration_rate == pytest.approx(hp.EXPLORATION_FINAL_EPS)


def test_save_and_load_give_the_same_actions(tmp_path):
    model = make_model(6)
    model._episode_num = 321
    path = tmp_path / "av.zip"
    model.save(path)
    loaded = CrosswalkDQN.load(path)  # no custom_objects
    assert type(loaded.policy).__name__ == "DuelingDQNPolicy"
    assert loaded.agent == "av" and loaded._episode_num == 321
    obs = np.random.default_rng(0).normal(size=(64, 10)).astype(np.float32)
    np.testing.assert_array_equal(
        model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0]
    )
    via_helper = load_agent(path, agent="av")
    np.testing.assert_array_equal(
        via_helper.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0]
    )
    # the ".zip" suffix may be left out, as in SB3
    assert load_agent(tmp_path / "av", agent="av").agent == "av"


def test_load_agent_errors_name_the_file_and_the_expectation(tmp_path):
    with pytest.raises(ValueError, match=r"missing\.zip.*does not exist.*av model"):
        load_agent(tmp_path / "missing.zip", agent="av")
    junk = tmp_path / "junk.zip"
    junk.write_bytes(b"not a zip at all")
    with pytest.raises(ValueError, match=r"junk\.zip.*not a zip archive"):
        load_agent(junk, agent="av")
    foreign = tmp_path / "foreign.zip"
    with zipfile.ZipFile(foreign, "w") as archive:
        archive.writestr("hello.txt", "hi")
    with pytest.raises(ValueError, match=r"foreign\.zip.*could not be loaded as a CrosswalkDQN"):
        load_agent(foreign, agent="av")
    ped = tmp_path / "pedestrian.zip"
    make_model(2).save(ped)
    with pytest.raises(
        ValueError, match=r"pedestrian\.zip.*model of the pedestrian \(2 actions\).*expected an av"
    ):
        load_agent(ped, agent="av")
    with pytest.raises(ValueError, match="Unknown agent"):
        load_agent(ped, agent="cyclist")


def test_hyperparameter_defaults_are_the_models_signature():
    import inspect

    from highway_crosswalk.agents.hyperparams import DEFAULTS, resolve_hyperparams

    not_hyperparameters = {
        "self",
        "policy",
        "env",
        "observation_space",
        "action_space",
        "seed",
        "device",
        "_init_setup_model",
        "kwargs",
        "agent",
    }
    signature = {
        name: parameter.default
        for name, parameter in inspect.signature(CrosswalkDQN.__init__).parameters.items()
        if name not in not_hyperparameters
    }
    assert signature == DEFAULTS
    assert resolve_hyperparams({"gamma": 0.5})["gamma"] == 0.5
    assert resolve_hyperparams({})["net_arch"] == list(DEFAULTS["net_arch"])
    with pytest.raises(ValueError, match=r"Unknown hyperparameter\(s\) \['gama'\]"):
        resolve_hyperparams({"gama": 0.5})


@pytest.mark.parametrize(
    "name, value, words",
    [
        ("gamma", 2.0, r"gamma must be a number in \(0, 1\]"),
        ("tau", 0.0, r"tau must be a number in \(0, 1\]"),
        ("target_update_interval", 0, "target_update_interval must be an integer >= 1"),
        ("max_grad_norm", -1.0, "max_grad_norm must be a finite number > 0"),
        ("learning_rate", 1e9, "learning_rate must be a number in"),
        ("learning_starts", -5, "learning_starts must be an integer >= 0"),
        ("batch_size", 0, "batch_size must be an integer >= 1"),
        ("buffer_size", 0, "buffer_size must be an integer >= 1"),
        ("n_steps", 0, "n_steps must be an integer >= 1"),
        ("exploration_final_eps", 1.5, "exploration_final_eps must be a number in"),
        ("net_arch", [], "net_arch must be a non-empty list"),
        ("epsilon_decay_end", 100, "epsilon_decay_end .* must be >= random_episodes"),
    ],
)
def test_hyperparameters_out_of_range_are_refused_by_api_and_cli(
    name: str, value: object, words: str, tmp_path, capsys: pytest.CaptureFixture
) -> None:
    from highway_crosswalk.agents.hyperparams import resolve_hyperparams
    from highway_crosswalk.cli import main

    with pytest.raises(ValueError, match=words):
        resolve_hyperparams({name: value})
    env = gym.make("crosswalk-v0")
    with pytest.raises(ValueError, match=words):
        CrosswalkDQN("MlpPolicy", env, **{name: value})  # type: ignore[arg-type]
    if name == "net_arch":
        return  # the flag takes comma-separated sizes
    flag = "--" + name.replace("_", "-")
    code = main(["train", "--setting", "1", "--ped-noise", "0", "--seed", "0",
                 "--out", str(tmp_path / "run"), "--episodes", "2", flag, str(value)])  # fmt: skip
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and name in err and f"{flag}:" in err  # names the flag
    assert not (tmp_path / "run").exists()  # refused before anything was written


def test_numpy_scalars_are_valid_hyperparameters() -> None:
    from highway_crosswalk.agents.hyperparams import resolve_hyperparams

    hyper = resolve_hyperparams({"gamma": np.float32(0.95), "n_steps": np.int64(2)})
    assert hyper["n_steps"] == 2
