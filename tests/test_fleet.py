"""Tests of the fleet trainer: exactness against CrosswalkDQN, determinism, the run layout."""

from __future__ import annotations

import csv
import io
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch as th
from fleet_helpers import TINY, assert_logs_match, read_log
from gymnasium import spaces
from reference_loop import train as reference_train
from stable_baselines3.common.utils import polyak_update

from highway_crosswalk.agents import load_agent
from highway_crosswalk.agents.dqn import CrosswalkDQN
from highway_crosswalk.agents.hyperparams import resolve_hyperparams
from highway_crosswalk.common import signing
from highway_crosswalk.common.rundir import LOG_COLUMNS
from highway_crosswalk.training.fleet import CheckpointMismatch, FleetRun, FleetTrainer, train_fleet
from highway_crosswalk.training.fleet.buffer import FleetReplayBuffer
from highway_crosswalk.training.fleet.networks import StackedDQN
from highway_crosswalk.training.fleet.numerics import equal_runs

OBS_SPACE = spaces.Box(-np.inf, np.inf, (10,), np.float32)
CAPACITY = 40
BATCH = 8


def _model(seed: int, n_actions: int = 6, **hyper: object) -> CrosswalkDQN:
    return CrosswalkDQN(
        observation_space=OBS_SPACE,
        action_space=spaces.Discrete(n_actions),
        seed=seed,
        buffer_size=CAPACITY,
        batch_size=BATCH,
        learning_starts=0,
        **hyper,
    )  # type: ignore[arg-type]


def _fill(model: CrosswalkDQN, transitions: int, rng: np.random.Generator) -> None:
    """Add random transitions with episode ends (terminals and time-outs) to model's buffer."""
    n_actions = int(model.action_space.n)  # type: ignore[attr-defined]
    for _ in range(transitions):
        end = rng.random()
        done, timeout = end < 0.15, 0.15 <= end < 0.25
        model.replay_buffer.add(  # type: ignore[union-attr]
            rng.normal(size=(1, 10)).astype(np.float32),
            rng.normal(size=(1, 10)).astype(np.float32),
            np.array([rng.integers(n_actions)]),
            np.array([rng.normal()], dtype=np.float32),
            np.array([done or timeout]),
            [{"TimeLimit.truncated": timeout}],
        )


def _copy_buffer(model: CrosswalkDQN, fleet: FleetReplayBuffer, k: int) -> None:
    rb = model.replay_buffer
    fleet.observations[k] = rb.observations[:, 0]  # type: ignore[union-attr]
    fleet.next_observations[k] = rb.next_observations[:, 0]  # type: ignore[union-attr]
    fleet.actions[k] = rb.actions[:, 0, 0]  # type: ignore[union-attr]
    fleet.rewards[k] = rb.rewards[:, 0]  # type: ignore[union-attr]
    fleet.dones[k] = rb.dones[:, 0]  # type: ignore[union-attr]
    fleet.timeouts[k] = rb.timeouts[:, 0]  # type: ignore[union-attr]
    fleet.pos[k] = rb.pos  # type: ignore[union-attr]
    fleet.full[k] = rb.full  # type: ignore[union-attr]


def _member_params(net: StackedDQN, k: int) -> list[np.ndarray]:
    return [p[k].detach().cpu().numpy().copy() for p in (*net.online, *net.target)]


def _model_params(model: CrosswalkDQN, like: StackedDQN) -> list[np.ndarray]:
    probe = StackedDQN(1, 10, like.n_actions, _hyper_of(like))
    probe.load_member(0, model)
    return _member_params(probe, 0)


def _hyper_of(net: StackedDQN) -> dict[str, object]:
    return resolve_hyperparams(
        {
            "net_arch": net.net_arch,
            "dueling": net.dueling,
            "double_q": net.double_q,
            "huber_delta": None if net.huber_deltas is None else float(net.huber_deltas[0]),
            "learning_rate": float(net.learning_rates[0]),
            "max_grad_norm": float(net.max_grad_norms[0]),
            "tau": float(net.taus[0]),
        }
    )


@pytest.mark.parametrize("transitions", [25, 57])  # buffer filling, and wrapped around (full)
@pytest.mark.parametrize("n_steps", [1, 3])
def test_buffer_samples_equal_sb3(transitions: int, n_steps: int) -> None:
    model = _model(3, n_steps=n_steps)
    _fill(model, transitions, np.random.default_rng(0))
    fleet = FleetReplayBuffer(2, CAPACITY, 10, n_steps, [0.99, 0.99], [7, 3], combined=True)
    _copy_buffer(model, fleet, 1)
    # the same generator and calls: the same indices as CombinedNStepReplayBuffer.sample
    captured = []
    original = model.replay_buffer._get_samples  # type: ignore[union-attr]

    def spy(inds: np.ndarray, env: object = None) -> object:
        captured.append(inds.copy())
        return original(inds, env=env)

    model.replay_buffer._get_samples = spy  # type: ignore[union-attr,method-assign]
    for _ in range(3):
        reference = model.replay_buffer.sample(BATCH)  # type: ignore[union-attr]
        inds, ours = fleet.sample(np.array([1]), BATCH)
        np.testing.assert_array_equal(inds[0], captured[-1])
        assert inds[0, -1] == (model.replay_buffer.pos - 1) % CAPACITY  # type: ignore[union-attr]
        np.testing.assert_array_equal(ours.observations[0], reference.observations.numpy())
        np.testing.assert_array_equal(
            ours.next_observations[0], reference.next_observations.numpy()
        )
        np.testing.assert_array_equal(ours.actions[0], reference.actions.numpy()[:, 0])
        np.testing.assert_array_equal(ours.rewards[0], reference.rewards.numpy()[:, 0])
        np.testing.assert_array_equal(ours.dones[0], reference.dones.numpy()[:, 0])
        np.testing.assert_array_equal(ours.discounts[0], reference.discounts.numpy()[:, 0])
    # every index, including the newest slot and the one at pos
    every = np.arange(CAPACITY if transitions > CAPACITY else transitions)[None]
    reference = original(every[0])
    ours = fleet.get_samples(np.array([1]), every)
    np.testing.assert_array_equal(ours.rewards[0], reference.rewards.numpy()[:, 0])
    np.testing.assert_array_equal(ours.dones[0], reference.dones.numpy()[:, 0])
    np.testing.assert_array_equal(ours.discounts[0], reference.discounts.numpy()[:, 0])
    np.testing.assert_array_equal(ours.next_observations[0], reference.next_observations.numpy())


def test_buffer_add_wraps_like_sb3() -> None:
    fleet = FleetReplayBuffer(2, 3, 10, 1, [0.9, 0.9], [0, 1])
    for t in range(4):
        fleet.add(
            np.array([0]),
            np.full((1, 10), t),
            np.zeros((1, 10)),
            np.array([t]),
            np.array([t]),
            np.array([0.0]),
            np.array([0.0]),
        )
    assert fleet.pos.tolist() == [1, 0] and fleet.full.tolist() == [True, False]
    assert fleet.actions[0].tolist() == [3, 1, 2]
    with pytest.raises(ValueError, match="empty replay buffer of member 1"):
        fleet.sample_indices(np.array([1]), 4)


@pytest.mark.parametrize("double_q", [True, False])
@pytest.mark.parametrize("dueling", [True, False])
@pytest.mark.parametrize("n_steps", [1, 3])
@pytest.mark.parametrize("combined_replay", [True, False])
@pytest.mark.parametrize("huber_delta", [1.0, None])
@pytest.mark.parametrize(
    "fused_adam", [True, False]
)  # torch's fused kernel, or the vectorised formula
@pytest.mark.parametrize("advantage_learning", [0.0, 0.6])
def test_update_equals_crosswalk_dqn_train(
    double_q: bool,
    dueling: bool,
    n_steps: int,
    combined_replay: bool,
    huber_delta: float | None,
    fused_adam: bool,
    advantage_learning: float,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(StackedDQN, "fused_adam", fused_adam)
    hyper = {
        "advantage_learning": advantage_learning,
        "double_q": double_q,
        "dueling": dueling,
        "n_steps": n_steps,
        "combined_replay": combined_replay,
        "huber_delta": huber_delta,
        "net_arch": [16, 16],
        "max_grad_norm": 0.5,
        "learning_rate": 1e-2,
    }
    models = [_model(seed, **hyper) for seed in (11, 12, 13)]  # type: ignore[arg-type]
    reference = models[1]
    _fill(reference, 57, np.random.default_rng(1))
    # perturb the target net so that target and online differ (as after some learning)
    with th.no_grad():
        for p in reference.q_net_target.parameters():
            p.add_(0.1 * th.randn_like(p))
    net = StackedDQN(3, 10, 6, resolve_hyperparams(hyper))
    for k, model in enumerate(models):
        net.load_member(k, model)
    buffer = FleetReplayBuffer(
        3, CAPACITY, 10, n_steps, [0.99] * 3, [11, 12, 13], combined=combined_replay
    )
    _copy_buffer(reference, buffer, 1)
    before = [_member_params(net, k) for k in (0, 2)]
    rng = np.random.default_rng(5)
    for _ in range(3):  # Adam's step count and moments beyond the first step
        inds = rng.integers(0, CAPACITY, size=BATCH)
        reference.replay_buffer.sample = (  # type: ignore[union-attr,method-assign]
            lambda batch_size, env=None, inds=inds: reference.replay_buffer._get_samples(inds)  # type: ignore[union-attr]
        )
        reference.train(gradient_steps=1, batch_size=BATCH)
        loss = net.update(np.array([1]), buffer.get_samples(np.array([1]), inds[None]))
        assert loss[0] == pytest.approx(reference.recent_losses[-1], rel=1e-5, abs=1e-7)
    # On some CPUs (AVX2 kernels: an AMD EPYC Zen 2) the batched products and SB3's sum in
    # another order, and Adam normalises each gradient component: a near-zero one's rounding
    # can move its weight by a small part of the step size (there: one weight of 256 by 4.6e-5
    # at learning rate 1e-2). So all but at most 1 % of the weights (at least one) agree to
    # 1e-5, and every weight to 1 % of the learning rate.
    for ours, theirs in zip(_member_params(net, 1), _model_params(reference, net), strict=True):
        apart = ~np.isclose(ours, theirs, rtol=1e-5, atol=1e-6)
        assert apart.sum() <= max(1, ours.size // 100), (apart.sum(), ours.size)
        np.testing.assert_allclose(ours, theirs, rtol=1e-5, atol=0.01 * hyper["learning_rate"])
    assert net.adam_steps.tolist() == [0, 3, 0]
    # the members that did not learn are bit-identical (Adam with a zero gradient would move them)
    for k, params in zip((0, 2), before, strict=True):
        for ours, theirs in zip(_member_params(net, k), params, strict=True):
            np.testing.assert_array_equal(ours, theirs)


def test_update_of_all_members_at_once_equals_one_by_one() -> None:
    hyper = resolve_hyperparams({"net_arch": [16, 16]})
    models = [_model(seed, net_arch=[16, 16]) for seed in (1, 2)]  # type: ignore[arg-type]
    nets = [StackedDQN(2, 10, 6, hyper) for _ in range(2)]
    for net in nets:
        for k, model in enumerate(models):
            net.load_member(k, model)
    rng = np.random.default_rng(0)
    buffer = FleetReplayBuffer(2, CAPACITY, 10, 3, [0.99, 0.99], [1, 2])
    for _ in range(30):
        buffer.add(
            np.array([0, 1]),
            rng.normal(size=(2, 10)),
            rng.normal(size=(2, 10)),
            rng.integers(6, size=2),
            rng.normal(size=2),
            (rng.random(2) < 0.1).astype(np.float32),
            np.zeros(2),
        )
    inds = rng.integers(0, 30, size=(2, BATCH))
    nets[0].update(np.array([0, 1]), buffer.get_samples(np.array([0, 1]), inds))
    for k in (1, 0):
        nets[1].update(np.array([k]), buffer.get_samples(np.array([k]), inds[k : k + 1]))
    for k in (0, 1):
        for a, b in zip(_member_params(nets[0], k), _member_params(nets[1], k), strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("learning", [[0, 1, 2], [1]])  # everyone / one member (gathered)
def test_bf16_products_give_the_fp32_update_to_bfloat16_rounding(learning: list[int]) -> None:
    hyper = resolve_hyperparams({"net_arch": [64, 64]})
    models = [_model(seed, net_arch=[64, 64]) for seed in (1, 2, 3)]  # type: ignore[arg-type]
    nets = {p: StackedDQN(3, 10, 6, hyper, precision=p) for p in ("fp32", "bf16")}
    for net in nets.values():
        for k, model in enumerate(models):
            net.load_member(k, model)
    start = _member_params(nets["fp32"], 0)
    rng = np.random.default_rng(0)
    buffer = FleetReplayBuffer(3, CAPACITY, 10, 3, [0.99] * 3, [1, 2, 3])
    for _ in range(40):
        buffer.add(
            np.arange(3), rng.normal(size=(3, 10)), rng.normal(size=(3, 10)),
            rng.integers(6, size=3), rng.normal(size=3),
            (rng.random(3) < 0.1).astype(np.float32), np.zeros(3),
        )  # fmt: skip
    members = np.array(learning)
    for step in range(10):
        inds = rng.integers(0, 40, size=(len(members), BATCH))
        losses = {
            p: net.update(members, buffer.get_samples(members, inds)) for p, net in nets.items()
        }
        np.testing.assert_allclose(losses["bf16"], losses["fp32"], rtol=3e-2)
        if step == 0:  # the same weights: the gradients agree in direction and size
            for a, b in zip(nets["fp32"].grads, nets["bf16"].grads, strict=True):
                a, b = a[members].flatten(), b[members].flatten()
                assert th.dot(a, b) / (a.norm() * b.norm()) > 0.98  # a ReLU may flip
                assert (b.norm() / a.norm()).item() == pytest.approx(1.0, rel=3e-2)
        if step == 4:  # a target copy: the kept bf16 copy of the target follows it
            for net in nets.values():
                net.update_target(members)
    low = nets["bf16"]
    assert all(t.dtype == th.float32 for t in (*low.online, *low.exp_avg, *low.grads))
    for kept, target in zip(low._target_low(None), low.target, strict=True):
        assert th.equal(kept, target.to(th.bfloat16))
        assert not th.equal(target, low.target[0].new_zeros(target.shape))
    for k in members:  # each learner moved as the fp32 one did, to bfloat16 rounding
        moved = [b - a for a, b in zip(start, _member_params(nets["fp32"], k), strict=True)]
        error = [
            c - b for b, c in
            zip(_member_params(nets["fp32"], k), _member_params(low, k), strict=True)
        ]  # fmt: skip
        assert np.linalg.norm(np.concatenate([e.ravel() for e in error])) < 0.05 * np.linalg.norm(
            np.concatenate([m.ravel() for m in moved])
        )
    for k in set(range(3)) - set(learning):  # the idle members stay bit for bit
        for a, b in zip(_member_params(low, k), _model_params(models[k], low), strict=True):
            np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="precision"):
        StackedDQN(1, 10, 6, hyper, precision="fp16")


@pytest.mark.parametrize(
    "gather_share", [0.0, 1.0]
)  # the idle members computed along / not computed
def test_members_learning_alone_update_as_a_fleet_of_just_them(
    gather_share: float, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Nothing is shared between members: those learning at a step (in any order) update bit
    for bit as a fleet of only them would, and the others are not touched."""
    import highway_crosswalk.training.fleet.networks as fleet_module

    monkeypatch.setattr(fleet_module, "_GATHER_SHARE", gather_share)
    hyper = resolve_hyperparams({"net_arch": [32, 32]})
    models = [_model(30 + k, net_arch=[32, 32]) for k in range(5)]  # type: ignore[arg-type]
    whole, alone = StackedDQN(5, 10, 6, hyper), StackedDQN(2, 10, 6, hyper)
    for k, model in enumerate(models):
        whole.load_member(k, model)
    for k, model in enumerate((models[3], models[1])):  # in the order the fleet is given them
        alone.load_member(k, model)
    rng = np.random.default_rng(4)
    buffer = FleetReplayBuffer(5, CAPACITY, 10, 3, [0.99] * 5, list(range(5)))
    for _ in range(CAPACITY):
        buffer.add(
            np.arange(5),
            rng.normal(size=(5, 10)),
            rng.normal(size=(5, 10)),
            rng.integers(6, size=5),
            rng.normal(size=5),
            (rng.random(5) < 0.1).astype(np.float32),
            np.zeros(5),
        )
    untouched = [_member_params(whole, k) for k in (0, 2, 4)]
    learning = np.array([3, 1])
    for _ in range(5):
        batch = buffer.get_samples(learning, rng.integers(0, CAPACITY, size=(2, BATCH)))
        np.testing.assert_array_equal(
            whole.update(learning, batch), alone.update(np.arange(2), batch)
        )
    for k, j in ((3, 0), (1, 1)):
        for ours, theirs in zip(_member_params(whole, k), _member_params(alone, j), strict=True):
            np.testing.assert_array_equal(ours, theirs)
        for group in ("exp_avg", "exp_avg_sq"):
            for a, b in zip(getattr(whole, group), getattr(alone, group), strict=True):
                assert th.equal(a[k], b[j])
    for k, params in zip((0, 2, 4), untouched, strict=True):
        for ours, theirs in zip(_member_params(whole, k), params, strict=True):
            np.testing.assert_array_equal(ours, theirs)


def test_equal_runs_split_members_by_learning_and_step_count() -> None:
    learns = np.array([True, True, False, True, True, True, True])
    steps = np.array([3, 3, 0, 2, 2, 5, 5])
    assert equal_runs(learns, steps) == [(0, 2), (3, 5), (5, 7)]
    assert equal_runs(np.zeros(3, dtype=bool), np.zeros(3)) == []


@pytest.mark.parametrize(
    "members", [5, 7]
)  # member counts that put the last members in Adam's tail
def test_same_data_members_stay_bit_identical_wherever_they_sit(members: int) -> None:
    """Members with the same weights and batches stay bit-identical after many updates,
    first, in the middle and last (where the fused Adam kernel's vector tail falls), also
    when the members' Adam step counts differ."""
    hyper = resolve_hyperparams({"net_arch": [32, 32]})
    net = StackedDQN(members, 10, 6, hyper)
    model = _model(3, net_arch=[32, 32])  # type: ignore[arg-type]
    for k in range(members):
        net.load_member(k, model)
    rng = np.random.default_rng(0)
    buffer = FleetReplayBuffer(members, CAPACITY, 10, 3, [0.99] * members, list(range(members)))
    for _ in range(CAPACITY):
        row = (
            rng.normal(size=10),
            rng.normal(size=10),
            rng.integers(6),
            rng.normal(),
            float(rng.random() < 0.1),
        )
        buffer.add(
            np.arange(members),
            *(np.repeat(np.asarray(x)[None], members, axis=0) for x in row),
            np.zeros(members),
        )
    same = [0, members // 2, members - 1]
    everyone = np.arange(members)
    for step in range(60):
        inds = np.repeat(rng.integers(0, CAPACITY, size=(1, BATCH)), members, axis=0)
        # member 1 sits out a few steps, so that the step counts differ from member to member
        learning = everyone if step % 7 else everyone[everyone != 1]
        net.update(learning, buffer.get_samples(learning, inds[learning]))
    assert net.adam_steps[1] < net.adam_steps[0]
    for k in same[1:]:
        for ours, theirs in zip(_member_params(net, k), _member_params(net, same[0]), strict=True):
            np.testing.assert_array_equal(ours, theirs)
    for tensors in (net.exp_avg, net.exp_avg_sq):
        for t in tensors:
            assert all(th.equal(t[k], t[0]) for k in same[1:])


@pytest.mark.parametrize("tau", [1.0, 0.3])
def test_target_update_equals_polyak(tau: float) -> None:
    hyper = resolve_hyperparams({"net_arch": [8], "tau": tau})
    models = [_model(seed, net_arch=[8], tau=tau) for seed in (1, 2)]  # type: ignore[arg-type]
    with th.no_grad():
        for p in models[0].q_net.parameters():
            p.add_(1.0)
    net = StackedDQN(2, 10, 6, hyper)
    for k, model in enumerate(models):
        net.load_member(k, model)
    untouched = _member_params(net, 1)
    net.update_target(np.array([0]))
    polyak_update(models[0].q_net.parameters(), models[0].q_net_target.parameters(), tau)
    for ours, theirs in zip(_member_params(net, 0), _model_params(models[0], net), strict=True):
        np.testing.assert_allclose(ours, theirs, rtol=1e-6, atol=1e-7)
    for ours, theirs in zip(_member_params(net, 1), untouched, strict=True):
        np.testing.assert_array_equal(ours, theirs)


@pytest.mark.parametrize("zeta", [None, 2.0])
def test_fleet_runs_follow_the_reference_loop_step_for_step(tmp_path, zeta) -> None:
    """A fleet of a setting-1 run and a setting-2 run plays the very episodes the reference
    loop (tests/reference_loop.py: SB3's pieces driven by hand) plays
    (same actions: exploration draws, held random actions where ``exploration_zeta`` is set,
    greedy choices after episode 2, same returns and counts), with the same losses up to
    float rounding."""
    runs = [
        FleetRun("1", 0.1, seed=0, out=tmp_path / "f1"),
        FleetRun("2", 0.2, seed=1, out=tmp_path / "f2"),
    ]
    tiny = {**TINY, "exploration_zeta": zeta}
    train_fleet(runs, episodes=5, eval_episodes=0, progress=False, **tiny)
    reference_train("1", 0.1, seed=0, episodes=5, out=tmp_path / "t1", eval_episodes=0, **tiny)
    reference_train("2", 0.2, seed=1, episodes=5, out=tmp_path / "t2", eval_episodes=0, **tiny)
    assert_logs_match(
        read_log(tmp_path / "f1" / "av_log.csv"), read_log(tmp_path / "t1" / "av_log.csv")
    )
    for agent in ("av", "pedestrian"):
        assert_logs_match(
            read_log(tmp_path / "f2" / f"{agent}_log.csv"),
            read_log(tmp_path / "t2" / f"{agent}_log.csv"),
        )
    for run in ("f2", "t2"):  # the setting reached both loops
        config = json.loads((tmp_path / run / "config.json").read_text())
        assert config["hyperparameters"]["exploration_zeta"] == zeta
    # the fleet did learn: losses were logged once past learning_starts
    assert any(
        row[LOG_COLUMNS.index("mean_loss")] for row in read_log(tmp_path / "f1" / "av_log.csv")[1:]
    )


def test_same_seed_members_have_identical_logs(tmp_path) -> None:
    runs = [
        FleetRun("1", 0.2, seed=4, out=tmp_path / "a"),
        FleetRun("1", 0.3, seed=5, out=tmp_path / "other"),
        FleetRun("1", 0.2, seed=4, out=tmp_path / "b"),
    ]
    train_fleet(runs, episodes=4, eval_episodes=0, progress=False, **TINY)
    a, b = read_log(tmp_path / "a" / "av_log.csv"), read_log(tmp_path / "b" / "av_log.csv")
    assert a == b and len(a) == 5
    assert a != read_log(tmp_path / "other" / "av_log.csv")


def test_saved_members_load_and_act_in_the_run_layout(tmp_path) -> None:
    runs = [
        {"setting": "1", "ped_noise": 0.0, "seed": 2, "out": str(tmp_path / "s1")},
        {"setting": "2", "ped_noise": 0.3, "seed": 3, "out": str(tmp_path / "s2"), "episodes": 3},
    ]
    trainer = FleetTrainer(runs, episodes=5, eval_episodes=4, progress=False, **TINY)
    results = trainer.train()
    assert [r.episodes for r in results] == [5, 3] and all(r.finished for r in results)
    for run_dir, agents in ((tmp_path / "s1", ("av",)), (tmp_path / "s2", ("av", "pedestrian"))):
        config = json.loads((run_dir / "config.json").read_text())
        assert config["trainer"] == "fleet" and config["learners"] == list(agents)
        assert config["hyperparameters"]["net_arch"] == [32, 32]
        status = json.loads((run_dir / "status.json").read_text())
        assert status["finished"] is True
        evaluation = json.loads((run_dir / "eval.json").read_text())
        assert evaluation["episodes"] == 4
        for agent in agents:
            log = read_log(run_dir / f"{agent}_log.csv")
            assert log[0] == list(LOG_COLUMNS) and len(log) == status["episodes_done"] + 1
            model = load_agent(run_dir / f"{agent}.zip", agent=agent)
            assert model.num_timesteps == status["timesteps"][agent] == int(log[-1][-1])
            assert model._episode_num == status["episodes_done"]
            action, _ = model.predict(np.zeros(10, dtype=np.float32), deterministic=True)
            assert 0 <= int(action) < (6 if agent == "av" else 2)
    # the saved weights are the member's: same greedy Q-values as the fleet's network
    model = load_agent(tmp_path / "s2" / "pedestrian.zip", agent="pedestrian")
    obs = np.random.default_rng(0).normal(size=(5, 10)).astype(np.float32)
    with th.no_grad():
        q_model = model.q_net(th.as_tensor(obs)).numpy()
        net = trainer.fleets["pedestrian"].net
        q_fleet = net.q_values([p[0:1] for p in net.online], th.as_tensor(obs)[None])[0].numpy()
    np.testing.assert_allclose(q_model, q_fleet, rtol=1e-5, atol=1e-6)


def test_snapshots_are_the_members_after_so_many_episodes(tmp_path) -> None:
    train_fleet(
        [FleetRun("2", 0.1, seed=6, out=tmp_path / "long")],
        episodes=6,
        eval_episodes=0,
        progress=False,
        snapshot_every=2,
        **TINY,
    )
    train_fleet(
        [FleetRun("2", 0.1, seed=6, out=tmp_path / "short")],
        episodes=4,
        eval_episodes=0,
        progress=False,
        **TINY,
    )
    snapshots = tmp_path / "long" / "snapshots"
    assert sorted(p.name for p in snapshots.iterdir()) == [
        "ep2_av.zip",
        "ep2_pedestrian.zip",
        "ep4_av.zip",
        "ep4_pedestrian.zip",
    ]  # the end is av.zip
    for agent in ("av", "pedestrian"):
        snapshot = load_agent(snapshots / f"ep4_{agent}.zip", agent=agent)
        final = load_agent(tmp_path / "short" / f"{agent}.zip", agent=agent)
        assert snapshot._episode_num == final._episode_num == 4
        for key, value in final.policy.state_dict().items():
            assert th.equal(snapshot.policy.state_dict()[key], value), key
    with pytest.raises(ValueError, match="snapshot_every must be a positive integer"):
        FleetTrainer([FleetRun("1", 0.0, out=tmp_path / "bad")], snapshot_every=0)


#: Per-member hyperparameters of one stack: every one a member may have of its own.
MEMBER_HYPERPARAMETERS = (
    {"gamma": 0.95, "learning_rate": 1e-3, "tau": 0.5, "target_update_interval": 30,
     "learning_starts": 25, "max_grad_norm": 0.5, "huber_delta": 0.3, "random_episodes": 1,
     "epsilon_decay_end": 3, "exploration_final_eps": 0.2},
    {},
    {"gamma": 0.999, "learning_rate": 2e-4, "max_grad_norm": 3.0, "huber_delta": 2.0,
     "exploration_zeta": 2.0, "advantage_learning": 0.8, "learning_rate_drop": [3, 0.5]},
)  # fmt: skip


def _run_files(run_dir, agents):
    models = {a: load_agent(run_dir / f"{a}.zip", agent=a) for a in agents}
    weights = {
        a: {k: v.clone() for k, v in m.policy.state_dict().items()} for a, m in models.items()
    }
    return {a: read_log(run_dir / f"{a}_log.csv") for a in agents}, weights


@pytest.mark.parametrize("setting", ["1", pytest.param("2", marks=pytest.mark.slow)])
def test_per_member_hyperparameters_learn_exactly_as_independent_runs(tmp_path, setting) -> None:
    agents = ("av",) if setting == "1" else ("av", "pedestrian")
    runs = [
        FleetRun(setting, 0.2, seed=10 + i, out=tmp_path / f"fleet{i}", hyperparams=h)
        for i, h in enumerate(MEMBER_HYPERPARAMETERS)
    ]
    trainer = FleetTrainer(runs, episodes=6, eval_episodes=0, progress=False, **TINY)
    assert sorted(trainer.fleets) == sorted(agents)  # one stack per agent kind
    trainer.train()
    for i, hyper in enumerate(MEMBER_HYPERPARAMETERS):
        alone = FleetRun(setting, 0.2, seed=10 + i, out=tmp_path / f"alone{i}")
        train_fleet([alone], episodes=6, eval_episodes=0, progress=False, **{**TINY, **hyper})
        logs, weights = _run_files(tmp_path / f"fleet{i}", agents)
        alone_logs, alone_weights = _run_files(tmp_path / f"alone{i}", agents)
        assert logs == alone_logs, i
        for agent in agents:
            for key, value in alone_weights[agent].items():
                assert th.equal(weights[agent][key], value), (i, agent, key)
        config = json.loads((tmp_path / f"fleet{i}" / "config.json").read_text())
        assert {k: config["hyperparameters"][k] for k in hyper} == hyper
    # the runs learned differently: the hyperparameters reached their members
    assert _run_files(tmp_path / "fleet0", agents)[0] != _run_files(tmp_path / "fleet1", agents)[0]


def test_members_that_differ_in_shape_form_their_own_stack(tmp_path) -> None:
    runs = [
        FleetRun("2", 0.1, seed=1, out=tmp_path / "a"),
        FleetRun("2", 0.1, seed=2, out=tmp_path / "b", hyperparams={"net_arch": [16]}),
        FleetRun("1", 0.1, seed=3, out=tmp_path / "c", hyperparams={"gamma": 0.9}),
    ]
    trainer = FleetTrainer(runs, episodes=3, eval_episodes=0, progress=False, **TINY)
    assert {name: f.net.members for name, f in trainer.fleets.items()} == {
        "av": 2, "av#1": 1, "pedestrian": 1, "pedestrian#1": 1}  # fmt: skip
    trainer.train()
    train_fleet([FleetRun("2", 0.1, seed=2, out=tmp_path / "alone")], episodes=3,
                eval_episodes=0, progress=False, **{**TINY, "net_arch": [16]})  # fmt: skip
    assert _run_files(tmp_path / "b", ("av", "pedestrian"))[0] == _run_files(
        tmp_path / "alone", ("av", "pedestrian"))[0]  # fmt: skip
    with pytest.raises(ValueError, match=r"FleetRun 0: Unknown hyperparameter\(s\) \['gama'\]"):
        FleetTrainer([FleetRun("1", 0.0, out=tmp_path / "bad", hyperparams={"gama": 1})])


def test_select_best_keeps_the_best_validated_models(tmp_path) -> None:
    run = FleetRun("2", 0.1, seed=3, out=tmp_path / "best")
    train_fleet([run], episodes=6, eval_episodes=5, progress=False, select="best",
                validate_every=2, validation_episodes=6, **TINY)  # fmt: skip
    run_dir = tmp_path / "best"
    with open(run_dir / "validation.csv", newline="", encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    assert [int(r["episode"]) for r in rows] == [2, 4, 6] and rows[0]["best"] == "1"
    chosen = max(int(r["episode"]) for r in rows if r["best"] == "1")
    status = json.loads((run_dir / "status.json").read_text())
    assert status["selected"] == {"select": "best", "episode": chosen}
    for agent in ("av", "pedestrian"):
        assert (run_dir / f"{agent}.zip").read_bytes() == (
            run_dir / "best" / f"{agent}.zip"
        ).read_bytes()
        final = load_agent(run_dir / "final" / f"{agent}.zip", agent=agent)
        assert final._episode_num == 6
        assert load_agent(run_dir / f"{agent}.zip", agent=agent)._episode_num == chosen
    # the validations are scored as documented, on episodes of their own
    from highway_crosswalk.training.common import run_seeds, validation_score

    scores = [validation_score({k: float(r[k]) if r[k] else None for k in r if k != "best"})
              for r in rows]  # fmt: skip
    assert chosen == [2, 4, 6][min(range(3), key=scores.__getitem__)]
    assert len({run_seeds(3)["validation"], run_seeds(3)["evaluation"], run_seeds(3)["env"]}) == 3
    config = json.loads((run_dir / "config.json").read_text())
    assert config["seeds"]["validation"] == run_seeds(3)["validation"]


def _mean_q_weights(paths, agent):
    states = [load_agent(p, agent=agent).q_net.state_dict() for p in paths]
    return {k: sum(s[k] for s in states) / len(states) for k in states[0]}


def test_select_average_keeps_the_weight_average_of_the_last_models(tmp_path, monkeypatch) -> None:
    """select='average': the run's models are the mean of the online weights of its models
    after the averaged episodes (here 2, 4 and the final 6), the final ones in RUN/final/."""
    import highway_crosswalk.training.common as common

    monkeypatch.setattr(common, "AVERAGE_EVERY", 2)
    monkeypatch.setattr(common, "AVERAGED_MODELS", 3)
    assert common.averaged_episodes(6) == [2, 4, 6] and common.averaged_episodes(3) == [1, 3]
    run_dir = tmp_path / "avg"
    train_fleet([FleetRun("2", 0.1, seed=3, out=run_dir)], episodes=6, eval_episodes=3,
                progress=False, select="average", **TINY)  # fmt: skip
    status = json.loads((run_dir / "status.json").read_text())
    assert status["selected"] == {"select": "average", "episode": 6}
    assert (run_dir / "eval.json").is_file()
    for agent in ("av", "pedestrian"):
        kept = [run_dir / "average" / f"ep{e}_{agent}.zip" for e in (2, 4)]
        assert sorted(p.name for p in (run_dir / "average").glob(f"*_{agent}.zip")) == sorted(
            p.name for p in kept
        )
        final = run_dir / "final" / f"{agent}.zip"
        assert load_agent(final, agent=agent)._episode_num == 6
        mean = _mean_q_weights([*kept, final], agent)
        model = load_agent(run_dir / f"{agent}.zip", agent=agent)
        for key, value in model.q_net.state_dict().items():
            assert th.allclose(value, mean[key], atol=1e-7), (agent, key)
        for key, value in model.q_net_target.state_dict().items():
            assert th.allclose(value, mean[key], atol=1e-7), (agent, key)
        # the average is not one of its models
        alone = load_agent(final, agent=agent).q_net.state_dict()
        assert any(not th.equal(alone[k], v) for k, v in model.q_net.state_dict().items())


def test_validated_choice_keeps_the_average_unless_another_fails_clearly_less() -> None:
    from highway_crosswalk.training.common import validated_choice

    def m(collisions, timeouts, duration=5.0):
        return {
            "collision_rate": collisions,
            "timeout_rate": timeouts,
            "av_duration_mean": duration,
        }

    # the held grid's alpha_ped 0.2 seed 0: the average stands, its models do not
    assert validated_choice({"average": m(0, 0.59), "ep7000": m(0, 0), "final": m(0, 0.014)},
                            500) == "ep7000"  # fmt: skip
    # within two standard errors (0.6 % against 0 % in 500 episodes): the average stays
    assert validated_choice({"average": m(0.002, 0.004), "final": m(0, 0)}, 500) == "average"
    assert validated_choice({"average": m(0.002, 0.004), "final": m(0, 0)}, 5000) == "final"
    # a faster model that fails as often is no reason to leave the average
    assert validated_choice({"average": m(0, 0, 6.0), "final": m(0, 0, 4.0)}, 500) == "average"
    assert validated_choice({"average": m(0.5, 0)}, 500) == "average"


@pytest.mark.parametrize("trainer", ["fleet", "train"])
def test_select_validated_average_validates_every_candidate(tmp_path, monkeypatch, trainer):
    """select='validated-average' (train()'s default): the average of 'average' plus a
    validation of it and of each averaged model, in selection.json; the run's model is the
    chosen one (forced here to the final model by a z of 0 and a final model that validates
    better)."""
    import highway_crosswalk.training.common as common
    from highway_crosswalk import train

    monkeypatch.setattr(common, "AVERAGE_EVERY", 2)
    monkeypatch.setattr(common, "AVERAGED_MODELS", 3)
    monkeypatch.setattr(common, "VALIDATED_AVERAGE_Z", -1.0)  # any better candidate wins
    validate = common.validate
    calls = []

    def rigged(setting, ped_noise, av_noise, seed, models, episodes, *rest):
        calls.append(episodes)
        metrics = validate(setting, ped_noise, av_noise, seed, models, episodes, *rest)
        # the candidates are validated in order: average, ep2, ep4, final; the last wins
        return {**metrics, "collision_rate": 0.0, "timeout_rate": 0.4 - 0.1 * len(calls)}

    monkeypatch.setattr(common, "validate", rigged)
    run_dir = tmp_path / "run"
    options = {"episodes": 6, "eval_episodes": 3, "progress": False, "validation_episodes": 7}
    if trainer == "fleet":
        train_fleet([FleetRun("2", 0.1, seed=3, out=run_dir)], select="validated-average",
                    **options, **TINY)  # fmt: skip
    else:  # its default selection
        train("2", 0.1, seed=3, out=run_dir, tensorboard=False, **options, **TINY)
    assert calls == [7, 7, 7, 7]
    selection = json.loads((run_dir / "selection.json").read_text())
    assert list(selection["candidates"]) == ["average", "ep2", "ep4", "final"]
    assert selection["chosen"] == "final"
    for agent in ("av", "pedestrian"):
        assert (run_dir / f"{agent}.zip").read_bytes() == (
            run_dir / "final" / f"{agent}.zip"
        ).read_bytes()
        kept = [run_dir / "average" / f"ep{e}_{agent}.zip" for e in (2, 4)]
        mean = _mean_q_weights([*kept, run_dir / "final" / f"{agent}.zip"], agent)
        average = load_agent(run_dir / "average" / f"averaged_{agent}.zip", agent=agent)
        for key, value in average.q_net.state_dict().items():
            assert th.allclose(value, mean[key], atol=1e-7), (agent, key)


def test_select_final_validates_without_choosing(tmp_path) -> None:
    run = FleetRun("1", 0.1, seed=3, out=tmp_path / "final")
    train_fleet([run], episodes=4, eval_episodes=0, progress=False, validate_every=2,
                validation_episodes=4, **TINY)  # fmt: skip
    assert (tmp_path / "final" / "validation.csv").is_file()
    assert not (tmp_path / "final" / "final").exists()
    status = json.loads((tmp_path / "final" / "status.json").read_text())
    assert status["selected"] == {"select": "final", "episode": 4}
    allowed = r"\['final', 'best', 'average', 'validated-average'\]"
    with pytest.raises(ValueError, match=rf"Unknown select 'worst'; allowed: {allowed}"):
        FleetTrainer([run], select="worst")


def test_bad_arguments_raise_clear_errors(tmp_path) -> None:
    run = FleetRun("1", 0.0, out=tmp_path / "r")
    with pytest.raises(ValueError, match="device must be one of"):
        FleetTrainer([run], device="tpu")
    with pytest.raises(ValueError, match="train_freq must be 1"):
        FleetTrainer([run], train_freq=4)
    with pytest.raises(ValueError, match="no learner"):
        FleetTrainer([FleetRun("X", 0.0, out=tmp_path / "x")])
    with pytest.raises(ValueError, match="same directory"):
        FleetTrainer([run, FleetRun("2", 0.1, out=tmp_path / "r")])
    with pytest.raises(ValueError, match="ped_noise"):
        FleetTrainer([FleetRun("1", -1.0, out=tmp_path / "n")])
    with pytest.raises(ValueError, match="Unknown hyperparameter"):
        FleetTrainer([run], not_a_parameter=1)


def test_existing_run_is_not_overwritten_without_overwrite(tmp_path) -> None:
    run = FleetRun("1", 0.0, out=tmp_path / "r")
    train_fleet([run], episodes=1, eval_episodes=0, progress=False, **TINY)
    with pytest.raises(ValueError, match="finished training run"):
        train_fleet([run], episodes=1, eval_episodes=0, progress=False, **TINY)
    train_fleet([run], episodes=2, eval_episodes=0, progress=False, overwrite=True, **TINY)
    assert len(read_log(tmp_path / "r" / "av_log.csv")) == 3


def test_sweep_trains_runs_of_other_hyperparameters_in_one_fleet(tmp_path) -> None:
    import dataclasses

    from highway_crosswalk.experiments.specs import make_specs
    from highway_crosswalk.experiments.sweep import run_sweep

    options = {"episodes": 2, "eval_episodes": 2, "select": "final", **TINY}
    (base,) = make_specs(["1"], [0.0], [0], options=options)
    specs = [dataclasses.replace(base, seed=seed, gamma=g) for seed, g in ((0, 0.9), (1, 0.97))]
    assert specs[0].train_options == {**base.train_options, "gamma": 0.9}
    outcome = run_sweep(specs, tmp_path, workers=1, progress=False)
    assert outcome.failed == []
    for spec, gamma in zip(specs, (0.9, 0.97), strict=True):
        run_dir = tmp_path / "runs" / spec.run_id
        assert (
            json.loads((run_dir / "config.json").read_text())["hyperparameters"]["gamma"] == gamma
        )
        assert "trained in a fleet of 2 runs" in (run_dir / "run.log").read_text()


def test_sweep_select_best_through_the_command_line(tmp_path) -> None:
    from highway_crosswalk.cli import main

    argv = ["sweep", "--settings", "1", "--ped-noise", "0.1", "--seeds", "1", "--episodes", "4",
            "--eval-episodes", "3", "--out", str(tmp_path), "--workers", "1"]  # fmt: skip
    assert main([*argv, "--select", "best", "--validate-every", "2",
                 "--validation-episodes", "10"]) == 0  # fmt: skip
    (run_dir,) = (tmp_path / "runs").iterdir()
    assert run_dir.name.startswith("setting-1_ped-0.10_av-0.05_seed-0_opt-")
    assert json.loads((run_dir / "status.json").read_text())["selected"]["select"] == "best"
    assert (run_dir / "best" / "av.zip").is_file() and (run_dir / "final" / "av.zip").is_file()


def test_sweep_takes_the_learners_hyperparameters_from_the_command_line(tmp_path, capsys) -> None:
    from highway_crosswalk.cli import main

    argv = ["sweep", "--settings", "1", "--ped-noise", "0.1", "--seeds", "1", "--episodes", "2",
            "--eval-episodes", "3", "--out", str(tmp_path), "--workers", "1"]  # fmt: skip
    given = ["--exploration-zeta", "2", "--gamma", "0.995", "--no-dueling", "--select", "final"]
    assert main([*argv, *given]) == 0
    (run_dir,) = (tmp_path / "runs").iterdir()
    assert run_dir.name.startswith("setting-1_ped-0.10_av-0.05_seed-0_opt-")
    hyper = json.loads((run_dir / "config.json").read_text())["hyperparameters"]
    assert (hyper["exploration_zeta"], hyper["gamma"], hyper["dueling"]) == (2.0, 0.995, False)
    # a bad value is refused before any run starts
    assert main([*argv[:-4], "--out", str(tmp_path / "bad"), "--gamma", "1.5"]) == 2
    assert "gamma must be a number in (0, 1]; got 1.5" in capsys.readouterr().err
    assert not (tmp_path / "bad" / "runs").exists()


def test_sweep_trains_settings_1_and_2_as_one_fleet(tmp_path) -> None:
    from highway_crosswalk.experiments.specs import make_specs
    from highway_crosswalk.experiments.sweep import run_sweep

    options = {"episodes": 2, "eval_episodes": 2, "select": "final", **TINY}
    specs = make_specs(["1", "2", "X"], [0.0], [0], options=options)
    outcome = run_sweep(specs, tmp_path, workers=1, progress=False)
    assert outcome.failed == [] and len(outcome.executed) == 3
    for spec in specs[:2]:
        run_dir = tmp_path / "runs" / spec.run_id
        assert json.loads((run_dir / "config.json").read_text())["trainer"] == "fleet"
        assert json.loads((run_dir / "result.json").read_text())["status"] == "ok"
    with open(tmp_path / "results.csv", newline="", encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    assert [r["status"] for r in rows] == ["ok"] * 3 and {r["trainer"] for r in rows} == {"fleet"}
    record = json.loads((tmp_path / "sweep.json").read_text())
    (interval,) = record["training_intervals"]  # the one fleet of settings 1 and 2
    assert record["training_wall_seconds"] > 0
    assert record["training_wall_seconds"] == pytest.approx(interval[1] - interval[0], abs=1e-3)
    assert [r["run_id"] for r in record["runs"]] == [s.run_id for s in specs]
    again = run_sweep(specs, tmp_path, workers=1, progress=False)
    assert again.executed == [] and len(again.skipped) == 3
    # a session that trains nothing keeps the earlier sessions' time
    assert json.loads((tmp_path / "sweep.json").read_text())["training_intervals"] == [interval]


def test_sweep_records_a_failed_fleet(tmp_path, monkeypatch) -> None:
    from highway_crosswalk.experiments.specs import make_specs
    from highway_crosswalk.experiments.sweep import run_sweep

    with pytest.raises(ValueError, match=r"Unknown option\(s\) \['not_a_parameter'\]"):
        make_specs(["1"], [0.0], [0], options={"not_a_parameter": 1})  # refused up front
    options = {"episodes": 1, "eval_episodes": 1, "select": "final", **TINY}
    specs = make_specs(["1"], [0.0, 0.1], [0], options=options)

    def failing_step(self) -> int:
        raise RuntimeError("the fleet broke down")

    monkeypatch.setattr(FleetTrainer, "_joint_step", failing_step)
    outcome = run_sweep(specs, tmp_path, workers=1, progress=False)
    assert sorted(outcome.failed) == sorted(s.run_id for s in specs)
    record = json.loads((tmp_path / "runs" / specs[0].run_id / "result.json").read_text())
    assert record["status"] == "failed" and "the fleet broke down" in record["error"]


def test_flushed_denormals_is_scoped_and_leaves_the_setting() -> None:
    from highway_crosswalk.training.fleet.numerics import _flushes_denormals, flushed_denormals

    if not th.set_flush_denormal(False):
        pytest.skip("this CPU cannot flush denormals")
    tiny = th.tensor([1e-39])
    assert not _flushes_denormals() and (tiny * 2.0).item() > 0
    with flushed_denormals():
        assert _flushes_denormals() and (tiny * 2.0).item() == 0.0
        with flushed_denormals():  # nested: the inner one leaves it on
            pass
        assert _flushes_denormals()
    assert not _flushes_denormals()
    with flushed_denormals(enabled=False):
        assert not _flushes_denormals()
    th.set_flush_denormal(True)
    try:
        with flushed_denormals():
            pass
        assert _flushes_denormals()  # was on before: stays on
    finally:
        th.set_flush_denormal(False)


def _fleet_runs(root) -> list[FleetRun]:
    return [
        FleetRun("1", 0.1, seed=0, out=root / "f1"),
        FleetRun("2", 0.2, seed=1, out=root / "f2"),
    ]


# True: the run directories moved elsewhere before resuming (slow: make test-slow)
@pytest.mark.parametrize("moved", [False, pytest.param(True, marks=pytest.mark.slow)])
def test_resumed_fleet_plays_on_exactly_as_the_uninterrupted_one(tmp_path, moved: bool) -> None:
    train_fleet(
        _fleet_runs(tmp_path / "whole"), episodes=6, eval_episodes=0, progress=False, **TINY
    )
    checkpoint = tmp_path / "fleet.ckpt"
    interrupted = FleetTrainer(
        _fleet_runs(tmp_path / "cut"),
        episodes=6,
        eval_episodes=0,
        progress=False,
        checkpoint=checkpoint,
        **TINY,
    )
    interrupted.open_runs()
    while sum(s.done for s in interrupted.runs) < 4:
        interrupted.step()
    for _ in range(7):  # mid-episode, and past learning_starts
        interrupted.step()
    assert any(not s.start_episode for s in interrupted.runs)
    interrupted.save_checkpoint(checkpoint, seconds=12.5)
    status = json.loads((tmp_path / "cut" / "f1" / "status.json").read_text())
    assert status["finished"] is False and status["episodes_done"] == interrupted.runs[0].done
    while sum(s.done for s in interrupted.runs) < 7:  # episodes the resumed fleet must drop again
        interrupted.step()
    interrupted._close_logs()  # the process dies here
    cut = tmp_path / "cut"
    if moved:  # e.g. the sweep directory copied to another machine
        cut = tmp_path / "elsewhere" / "cut"
        shutil.move(tmp_path / "cut", cut)

    resumed = FleetTrainer(
        _fleet_runs(cut),
        episodes=6,
        eval_episodes=0,
        progress=False,
        checkpoint=checkpoint,
        resume=True,
        **TINY,
    )
    results = resumed.train()
    assert not checkpoint.exists() and all(r.finished for r in results)
    for run, agents in (("f1", ("av",)), ("f2", ("av", "pedestrian"))):
        for agent in agents:
            assert read_log(cut / run / f"{agent}_log.csv") == read_log(
                tmp_path / "whole" / run / f"{agent}_log.csv"
            )
            ours, theirs = (
                load_agent(d / run / f"{agent}.zip", agent) for d in (cut, tmp_path / "whole")
            )
            for a, b in zip(ours.policy.parameters(), theirs.policy.parameters(), strict=True):
                assert th.equal(a, b)
    status = json.loads((cut / "f1" / "status.json").read_text())
    assert (
        status["finished"]
        and status["train_seconds"] >= 12.5 + status["last_session_seconds"] - 0.1
    )


class _Killed(BaseException):
    """The process dying at a file operation (a BaseException: nothing may catch it)."""


@pytest.mark.slow
def test_a_fleet_killed_at_any_file_operation_of_its_checkpoint_resumes_exactly(
    tmp_path, monkeypatch
) -> None:
    """Fault injection: a fleet checkpoints after 2 and after 4 of its runs' episodes; the
    second checkpoint dies at each of its file operations in turn (halfway through each write,
    or before each replace, of the checkpoint and of the runs' status.json). The resumed fleet
    continues from
    whichever checkpoint is complete and ends with the uninterrupted fleet's logs."""
    train_fleet(
        _fleet_runs(tmp_path / "whole"), episodes=6, eval_episodes=0, progress=False, **TINY
    )
    operations = {"write_bytes": Path.write_bytes, "write_text": Path.write_text}
    real_replace = os.replace

    def interrupted_at(at: int | None, root) -> int:
        """Run the fleet into ``root``, killed at its ``at``-th file operation of the second
        checkpoint (None: never); the number of operations that checkpoint made."""
        checkpoint = root / "fleet.ckpt"
        trainer = FleetTrainer(_fleet_runs(root), episodes=6, eval_episodes=0, progress=False,
                               checkpoint=checkpoint, **TINY)  # fmt: skip
        trainer.open_runs()
        while sum(s.done for s in trainer.runs) < 2:
            trainer.step()
        trainer.save_checkpoint(checkpoint)
        while sum(s.done for s in trainer.runs) < 4:
            trainer.step()
        count = 0

        def counted(operation, torn: bool):
            def run(*args, **kwargs):
                nonlocal count
                count += 1
                if count == at:
                    if torn:  # dies halfway through the write: half the data on disk
                        target, data = args[:2]
                        operation(target, data[: len(data) // 2])
                    raise _Killed
                return operation(*args, **kwargs)

            return run

        with monkeypatch.context() as patch:
            for name, operation in operations.items():
                patch.setattr(Path, name, counted(operation, torn=True))
            patch.setattr(os, "replace", counted(real_replace, torn=False))
            try:
                trainer.save_checkpoint(checkpoint)
            except _Killed:
                pass
        trainer._close_logs()  # the process dies here
        return count

    operations_made = interrupted_at(None, tmp_path / "counting")
    assert operations_made >= 6  # the checkpoint's write and replace, two status.json each
    for at in range(1, operations_made + 1):
        root = tmp_path / f"killed-{at}"
        interrupted_at(at, root)
        resumed = FleetTrainer(_fleet_runs(root), episodes=6, eval_episodes=0, progress=False,
                               checkpoint=root / "fleet.ckpt", resume=True, **TINY)  # fmt: skip
        assert all(r.finished for r in resumed.train())
        for run, agents in (("f1", ("av",)), ("f2", ("av", "pedestrian"))):
            for agent in agents:
                assert read_log(root / run / f"{agent}_log.csv") == read_log(
                    tmp_path / "whole" / run / f"{agent}_log.csv"
                ), (at, run, agent)


def _read_checkpoint(path) -> dict:
    """A checkpoint's payload (our own file: its signature checked, then unpickled)."""
    return th.load(io.BytesIO(signing.verified(path.read_bytes(), str(path))), weights_only=False)


def _write_checkpoint(path, payload: dict) -> None:
    """``payload`` as a checkpoint signed with the suite's key."""
    buffer = io.BytesIO()
    th.save(payload, buffer)
    path.write_bytes(signing.sign(buffer.getvalue()))


def test_checkpoint_naming_its_runs_by_path_resumes_where_the_names_match(tmp_path) -> None:
    """A checkpoint whose fingerprint names each run by its whole directory path resumes
    where the directories' names match."""
    checkpoint = tmp_path / "fleet.ckpt"
    trainer = FleetTrainer(
        _fleet_runs(tmp_path / "sweep"),
        episodes=6,
        eval_episodes=0,
        progress=False,
        checkpoint=checkpoint,
        **TINY,
    )
    trainer.open_runs()
    trainer.step()
    trainer.save_checkpoint(checkpoint)
    trainer._close_logs()
    payload = _read_checkpoint(checkpoint)
    payload["fingerprint"]["runs"] = [
        {**run, "out": f"/somewhere/else/{run['out']}"} for run in payload["fingerprint"]["runs"]
    ]
    _write_checkpoint(checkpoint, payload)
    FleetTrainer(
        _fleet_runs(tmp_path / "sweep"),
        episodes=6,
        eval_episodes=0,
        progress=False,
        checkpoint=checkpoint,
        resume=True,
        **TINY,
    ).load_checkpoint(checkpoint)
    renamed = [
        FleetRun("1", 0.1, seed=0, out=tmp_path / "sweep" / "f1"),
        FleetRun("2", 0.2, seed=1, out=tmp_path / "sweep" / "other"),
    ]
    with pytest.raises(ValueError, match="different fleet.*runs"):
        FleetTrainer(
            renamed,
            episodes=6,
            eval_episodes=0,
            progress=False,
            checkpoint=checkpoint,
            resume=True,
            **TINY,
        ).load_checkpoint(checkpoint)


class _OldLayoutObject:
    """Stands for an object of the package's earlier layout in a pickled checkpoint."""


@pytest.mark.parametrize("missing", ["module", "class"])
def test_checkpoint_of_the_earlier_layout_is_refused_as_a_mismatch(
    tmp_path, monkeypatch, missing: str
) -> None:
    """A checkpoint naming modules (``highway_crosswalk.agents.fleet``) or classes that no
    longer exist is refused with CheckpointMismatch, which the sweep answers by starting the
    fleet afresh."""
    import sys
    import types

    import highway_crosswalk.training.fleet.trainer as trainer_module

    if missing == "module":
        name = "highway_crosswalk.agents.fleet"  # the fleet's module in the earlier layout
        module = types.ModuleType(name)
        monkeypatch.setitem(sys.modules, name, module)
        holder: object = module
    else:
        name = trainer_module.__name__
        holder = trainer_module
    monkeypatch.setattr(_OldLayoutObject, "__module__", name)
    monkeypatch.setattr(holder, "_OldLayoutObject", _OldLayoutObject, raising=False)
    checkpoint = tmp_path / "fleet.ckpt"
    _write_checkpoint(
        checkpoint,
        {
            "format": 1,
            "fingerprint": {},
            "fleets": {"av": _OldLayoutObject()},
            "runs": [],
            "seconds": 0.0,
        },
    )
    monkeypatch.undo()  # the module (or the class) is gone, as after an upgrade
    trainer = FleetTrainer(
        _fleet_runs(tmp_path),
        episodes=6,
        eval_episodes=0,
        progress=False,
        checkpoint=checkpoint,
        resume=True,
        **TINY,
    )
    with pytest.raises(
        CheckpointMismatch,
        match=r"earlier version of highway-crosswalk \(format 1\); "
        "start the fleet afresh",
    ):
        trainer.train()
    # nothing written for a refused checkpoint (only the directory's lock was taken)
    assert [p.name for p in (tmp_path / "f1").iterdir()] == [".lock"]


def test_checkpoint_of_another_fleet_is_refused(tmp_path) -> None:
    checkpoint = tmp_path / "fleet.ckpt"
    trainer = FleetTrainer(
        _fleet_runs(tmp_path),
        episodes=6,
        eval_episodes=0,
        progress=False,
        checkpoint=checkpoint,
        **TINY,
    )
    trainer.open_runs()
    trainer.step()
    trainer.save_checkpoint(checkpoint)
    trainer._close_logs()
    other = FleetTrainer(
        _fleet_runs(tmp_path),
        episodes=6,
        eval_episodes=0,
        progress=False,
        checkpoint=checkpoint,
        resume=True,
        **{**TINY, "batch_size": 8},
    )
    with pytest.raises(ValueError, match="different fleet.*hyperparams"):
        other.train()
    with pytest.raises(ValueError, match="resume needs a checkpoint"):
        FleetTrainer(_fleet_runs(tmp_path), resume=True, progress=False)
    with pytest.raises(ValueError, match="checkpoint_every"):
        FleetTrainer(
            _fleet_runs(tmp_path), checkpoint=checkpoint, checkpoint_every=0, progress=False
        )


def test_bf16_fleet_trains_and_its_checkpoint_resumes_only_in_bf16(tmp_path, monkeypatch) -> None:
    import highway_crosswalk.training.fleet.numerics as numerics

    # as on a CPU with bfloat16 units (torch emulates them elsewhere, slower: the same numbers)
    monkeypatch.setattr(numerics, "has_bf16_units", lambda device: True)
    checkpoint = tmp_path / "fleet.ckpt"
    options = dict(episodes=6, eval_episodes=0, progress=False, checkpoint=checkpoint, **TINY)
    trainer = FleetTrainer(_fleet_runs(tmp_path), precision="bf16", **options)
    assert {fleet.net.precision for fleet in trainer.fleets.values()} == {"bf16"}
    trainer.open_runs()
    for _ in range(60):  # past learning_starts: bf16 updates
        trainer.step()
    assert trainer.fleets["av"].n_updates.sum() > 0
    trainer.save_checkpoint(checkpoint)
    trainer._close_logs()
    config = json.loads((tmp_path / "f2" / "config.json").read_text())
    assert config["fleet"]["precision"] == "bf16"
    with pytest.raises(ValueError, match="different fleet.*precision"):
        FleetTrainer(_fleet_runs(tmp_path), resume=True, **options).train()
    results = FleetTrainer(_fleet_runs(tmp_path), resume=True, precision="bf16", **options).train()
    assert all(result.finished for result in results)
    with pytest.raises(ValueError, match="precision"):
        FleetTrainer(_fleet_runs(tmp_path), precision="half", progress=False)


def test_sweep_resumes_an_interrupted_fleet_from_its_checkpoint(tmp_path) -> None:
    from highway_crosswalk.experiments.specs import make_specs
    from highway_crosswalk.experiments.sweep import fleet_id, run_sweep

    specs = make_specs(
        ["1", "2"], [0.1], [0], options={"episodes": 5, "eval_episodes": 2, "select": "final",
                                         **TINY}
    )  # fmt: skip
    run_sweep(specs, tmp_path / "whole", workers=1, progress=False)
    # a sweep whose one fleet was killed after a checkpoint, mid-way
    out = tmp_path / "cut"
    fleets_dir = out / "fleets"
    runs = [
        FleetRun(
            spec.setting,
            spec.ped_noise,
            spec.av_noise,
            spec.seed,
            out / "runs" / spec.run_id,
            spec.episodes,
        )
        for spec in specs
    ]
    trainer = FleetTrainer(
        runs, episodes=5, eval_episodes=2, progress=False, overwrite=True, **TINY
    )
    trainer.open_runs()
    while sum(s.done for s in trainer.runs) < 4:
        trainer.step()
    trainer.save_checkpoint(fleets_dir / f"{fleet_id(specs)}.ckpt", seconds=1000.0)
    trainer._close_logs()
    (fleets_dir / f"{fleet_id(specs)}.json").write_text(
        json.dumps({"runs": [s.run_id for s in specs]})
    )
    # a stale checkpoint of runs that are not pending is dropped
    (fleets_dir / "stale.json").write_text(json.dumps({"runs": ["no-such-run"]}))
    (fleets_dir / "stale.ckpt").write_bytes(b"")
    outcome = run_sweep(specs, out, workers=1, progress=False)
    assert outcome.failed == [] and sorted(outcome.executed) == sorted(s.run_id for s in specs)
    assert list(fleets_dir.iterdir()) == []
    for spec in specs:  # resumed (the checkpoint's training time carried on), not started over
        status = json.loads((out / "runs" / spec.run_id / "status.json").read_text())
        assert status["finished"] and status["train_seconds"] >= 1000.0
        for agent in ("av", "pedestrian") if spec.setting == "2" else ("av",):
            assert read_log(out / "runs" / spec.run_id / f"{agent}_log.csv") == read_log(
                tmp_path / "whole" / "runs" / spec.run_id / f"{agent}_log.csv"
            )


def test_a_resumed_sweep_keeps_the_training_interval_of_its_interrupted_session(
    tmp_path, monkeypatch
) -> None:
    import os
    import signal
    import time

    from highway_crosswalk.experiments.results import INTERRUPTED
    from highway_crosswalk.experiments.specs import make_specs
    from highway_crosswalk.experiments.sweep import run_sweep, union_seconds

    specs = make_specs(
        ["1", "2"], [0.1], [0], options={"episodes": 5, "eval_episodes": 2, "select": "final",
                                         **TINY}
    )  # fmt: skip
    joint_step = FleetTrainer._joint_step
    calls = []

    def step_then_ctrl_c(self: FleetTrainer) -> int:
        calls.append(1)
        if len(calls) == 30:  # Ctrl-C, once, in the first session
            os.kill(os.getpid(), signal.SIGINT)
        return joint_step(self)

    monkeypatch.setattr(FleetTrainer, "_joint_step", step_then_ctrl_c)
    before = time.time()
    with pytest.raises(KeyboardInterrupt):
        run_sweep(specs, tmp_path, workers=1, progress=False)
    after = time.time()
    first = json.loads((tmp_path / "sweep.json").read_text())
    (cut,) = first["training_intervals"]  # the fleet's time up to its interruption
    assert before - 1e-3 <= cut[0] < cut[1] <= after + 1e-3
    assert first["training_wall_seconds"] > 0
    assert first["training_wall_seconds"] == pytest.approx(cut[1] - cut[0], abs=1e-3)
    result = json.loads((tmp_path / "runs" / specs[0].run_id / "result.json").read_text())
    assert result["error"] == INTERRUPTED
    outcome = run_sweep(specs, tmp_path, workers=1, progress=False)
    assert outcome.failed == [] and len(calls) > 30
    second = json.loads((tmp_path / "sweep.json").read_text())
    intervals = second["training_intervals"]
    assert intervals[0] == cut and len(intervals) == 2 and intervals[1][0] >= after - 1e-3
    assert second["training_wall_seconds"] == pytest.approx(union_seconds(intervals), abs=1e-3)
    assert second["training_wall_seconds"] > first["training_wall_seconds"]


def test_interrupt_checkpoints_between_joint_steps_and_resume_finishes(
    tmp_path, monkeypatch
) -> None:
    import os
    import signal

    train_fleet(
        _fleet_runs(tmp_path / "whole"), episodes=5, eval_episodes=0, progress=False, **TINY
    )
    checkpoint = tmp_path / "fleet.ckpt"
    trainer = FleetTrainer(
        _fleet_runs(tmp_path / "cut"),
        episodes=5,
        eval_episodes=0,
        progress=False,
        checkpoint=checkpoint,
        **TINY,
    )
    joint_step = trainer._joint_step
    calls = []

    def step_then_ctrl_c() -> int:
        calls.append(1)
        if len(calls) == 150:  # Ctrl-C arrives in the middle of a joint step
            os.kill(os.getpid(), signal.SIGINT)
        return joint_step()

    monkeypatch.setattr(trainer, "_joint_step", step_then_ctrl_c)
    # the handler train() found (Python's default; SIG_IGN under a shell's background job)
    before = signal.getsignal(signal.SIGINT)
    with pytest.raises(KeyboardInterrupt):
        trainer.train()
    assert len(calls) == 150 and checkpoint.is_file()  # the step finished, then it stopped
    assert signal.getsignal(signal.SIGINT) is before  # restored
    FleetTrainer(
        _fleet_runs(tmp_path / "cut"),
        episodes=5,
        eval_episodes=0,
        progress=False,
        checkpoint=checkpoint,
        resume=True,
        **TINY,
    ).train()
    for run, agents in (("f1", ("av",)), ("f2", ("av", "pedestrian"))):
        for agent in agents:
            assert read_log(tmp_path / "cut" / run / f"{agent}_log.csv") == read_log(
                tmp_path / "whole" / run / f"{agent}_log.csv"
            )


def test_a_fingerprint_without_model_selection_is_that_of_the_final_models(tmp_path) -> None:
    from highway_crosswalk.training.fleet.checkpoint import _by_name, fingerprint

    trainer = FleetTrainer([FleetRun("1", 0.0, out=tmp_path / "a")], progress=False, **TINY)
    ours = fingerprint(trainer)
    older = {key: value for key, value in ours.items() if key != "selection"}
    assert _by_name(older) == ours
    best = FleetTrainer(
        [FleetRun("1", 0.0, out=tmp_path / "b")], progress=False, select="best", **TINY
    )
    assert _by_name(older)["selection"] != fingerprint(best)["selection"]
