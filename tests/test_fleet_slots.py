"""Tests of fleets with slots: at most N runs at a time, pending runs taking freed members."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
import torch as th
from fleet_helpers import TINY, read_log

from highway_crosswalk.agents import load_agent
from highway_crosswalk.agents.hyperparams import DEFAULTS
from highway_crosswalk.common import signing
from highway_crosswalk.training.common import learner_spaces
from highway_crosswalk.training.fleet import FleetRun, FleetTrainer, train_fleet
from highway_crosswalk.training.fleet import slots as fleet_slots
from highway_crosswalk.training.fleet.learners import build_learners
from highway_crosswalk.training.fleet.slots import occupants

#: Per-member hyperparameters, so that a refilled member differs from the one it replaces.
OTHER = {
    "gamma": 0.95,
    "learning_rate": 1e-3,
    "tau": 0.5,
    "learning_starts": 25,
    "huber_delta": 0.3,
    "exploration_zeta": 2.0,
    "max_grad_norm": 0.5,
    "random_episodes": 1,
    "epsilon_decay_end": 3,
    # (where the package has it: a per-member array that is None while every member's is 0)
    **({"advantage_learning": 0.6} if "advantage_learning" in DEFAULTS else {}),
}


def _agents(setting: str) -> tuple[str, ...]:
    return ("av",) if setting == "1" else ("av", "pedestrian")


def _run_files(run_dir, agents) -> tuple[dict, dict, dict | None]:
    """A run's logs, final weights and evaluation (without its wall time)."""
    logs = {a: read_log(run_dir / f"{a}_log.csv") for a in agents}
    weights = {a: load_agent(run_dir / f"{a}.zip", agent=a).policy.state_dict() for a in agents}
    path = run_dir / "eval.json"
    evaluation = json.loads(path.read_text()) if path.is_file() else None
    if evaluation is not None:
        evaluation.pop("wall_time", None)
    return logs, weights, evaluation


def _assert_same_run(ours, theirs, agents) -> None:
    (our_logs, our_weights, our_eval), (logs, weights, evaluation) = (
        _run_files(ours, agents),
        _run_files(theirs, agents),
    )
    assert our_logs == logs
    assert our_eval == evaluation
    for agent in agents:
        assert our_weights[agent].keys() == weights[agent].keys()
        for key, value in weights[agent].items():
            assert th.equal(our_weights[agent][key], value), (agent, key)


def test_a_refilled_run_trains_exactly_as_a_fleet_of_its_own(tmp_path, monkeypatch) -> None:
    """The third run takes over the member of the first, which ended after 3 episodes (past
    learning_starts), with other per-member hyperparameters: its log, weights and evaluation
    are those of the run trained alone."""
    placed = []
    replace = fleet_slots.replace_member
    monkeypatch.setattr(
        fleet_slots,
        "replace_member",
        lambda stack, k, fresh: (placed.append((stack.agent, k)), replace(stack, k, fresh)),
    )
    runs = [
        FleetRun("1", 0.1, seed=0, out=tmp_path / "r0", episodes=3),
        FleetRun("1", 0.2, seed=1, out=tmp_path / "r1"),
        FleetRun("1", 0.3, seed=2, out=tmp_path / "r2", hyperparams=OTHER),
    ]
    trainer = FleetTrainer(runs, episodes=5, eval_episodes=2, progress=False, slots=2, **TINY)
    assert {name: f.net.members for name, f in trainer.fleets.items()} == {"av": 2}
    assert occupants(trainer) == {"av": [0, 1]}
    results = trainer.train()
    assert placed == [("av", 0)]  # run 2 in run 0's member
    assert [r.episodes for r in results] == [3, 5, 5] and all(r.finished for r in results)
    assert all(r.evaluation is not None for r in results)
    status = json.loads((tmp_path / "r0" / "status.json").read_text())
    assert status["finished"] and status["timesteps"]["av"] > TINY["learning_starts"]
    config = json.loads((tmp_path / "r2" / "config.json").read_text())
    assert config["fleet"]["slots"] == 2 and config["fleet"]["members"] == {"av": 2}
    for i, run in enumerate(runs):
        alone = FleetRun(run.setting, run.ped_noise, seed=run.seed, out=tmp_path / f"alone{i}")
        train_fleet([alone], episodes=run.episodes or 5, eval_episodes=2, progress=False,
                    **{**TINY, **run.hyperparams})  # fmt: skip
        _assert_same_run(tmp_path / f"r{i}", tmp_path / f"alone{i}", ("av",))


def _per_member(name: str, ours, fresh, k: int) -> list[tuple[str, object, object]]:
    """(name, member k of ``ours``, member 0 of ``fresh``) for each per-member attribute:
    tensor lists, arrays and lists with one entry per member."""
    members = ours.members if hasattr(ours, "members") else len(ours.seeds)
    pairs = []
    for key, theirs in vars(fresh).items():
        value = getattr(ours, key)
        if isinstance(theirs, np.ndarray) and theirs.shape[:1] == (1,):
            assert value.shape[0] == members, key
            pairs.append((f"{name}.{key}", value[k], theirs[0]))
        elif isinstance(theirs, list) and theirs and isinstance(theirs[0], th.Tensor):
            for i, (v, t) in enumerate(zip(value, theirs, strict=True)):
                pairs.append((f"{name}.{key}[{i}]", v[k], t[0]))
        elif isinstance(theirs, list) and len(theirs) == 1 and len(value) == members:
            pairs.append((f"{name}.{key}", value[k], theirs[0]))
    return pairs


def _same(a: object, b: object) -> bool:
    if isinstance(a, th.Tensor):
        return th.equal(a, b)  # type: ignore[arg-type]
    if isinstance(a, np.ndarray):
        return np.array_equal(a, b)  # type: ignore[arg-type]
    if isinstance(a, np.random.Generator):
        return a.bit_generator.state == b.bit_generator.state  # type: ignore[attr-defined]
    if hasattr(a, "__dict__"):
        return vars(a) == vars(b)
    return a == b


def test_a_replaced_member_is_in_every_per_member_state_the_fresh_one(tmp_path) -> None:
    """Every per-member array, tensor and list of a stack, its networks and its buffer (found
    by shape, so that one added later is checked too) is the fresh member's after a
    replacement, though the member had trained (Adam steps, a filled buffer, a held action)."""
    runs = [
        FleetRun("2", 0.1, seed=s, out=tmp_path / f"r{s}", hyperparams=OTHER if s else {})
        for s in range(3)
    ]
    trainer = FleetTrainer(runs, episodes=50, eval_episodes=0, progress=False, **TINY)
    trainer.open_runs()
    for _ in range(80):
        trainer.step()
    trainer._close_logs()
    for agent in ("av", "pedestrian"):
        stack = trainer.fleets[agent]
        assert stack.n_updates[1] > 0 and stack.net.adam_steps[1] > 0
        state = trainer.runs[0]  # run 0's learners (other hyperparameters) into member 1
        spaces = [learner_spaces(state.env, agent)]
        fresh = build_learners(agent, [state.seeds[agent]], spaces, [state.hyper], "cpu")
        snapshot = build_learners(agent, [state.seeds[agent]], spaces, [state.hyper], "cpu")
        fleet_slots.replace_member(stack, 1, fresh)
        pairs = [
            *_per_member("learners", stack, snapshot, 1),
            *_per_member("net", stack.net, snapshot.net, 1),
            *_per_member("buffer", stack.buffer, snapshot.buffer, 1),
        ]
        assert len(pairs) > 30
        different = [name for name, ours, theirs in pairs if not _same(ours, theirs)]
        assert different == [], different


def _cut_and_whole(root, slots):
    return [
        FleetRun("2", 0.1, seed=0, out=root / "a", episodes=2),
        FleetRun("1", 0.2, seed=1, out=root / "b", episodes=3),
        FleetRun("2", 0.3, seed=2, out=root / "c", episodes=4),
        FleetRun("1", 0.1, seed=3, out=root / "d", hyperparams=OTHER),
        FleetRun("2", 0.2, seed=4, out=root / "e", episodes=2, hyperparams=OTHER),
    ]


def test_a_fleet_resumed_after_a_refill_plays_on_as_the_uninterrupted_one(tmp_path) -> None:
    """Interrupted after a refill (the checkpoint records who holds each member, who is
    pending and who finished), with a run finished and one placed after the checkpoint (the
    lost session), the resumed fleet ends with the uninterrupted one's logs, weights and
    evaluations."""
    options = dict(episodes=3, eval_episodes=2, progress=False, slots=2, **TINY)
    FleetTrainer(_cut_and_whole(tmp_path / "whole", 2), **options).train()
    checkpoint = tmp_path / "fleet.ckpt"
    cut = FleetTrainer(_cut_and_whole(tmp_path / "cut", 2), checkpoint=checkpoint, **options)
    cut.open_runs()
    while not any(s.finished for s in cut.runs) or all(s.start_episode for s in cut.runs):
        cut.step()  # to a refill, and mid-episode
    finished = [s.finished for s in cut.runs]
    table = occupants(cut)
    cut.save_checkpoint(checkpoint)
    payload = th.load(
        io.BytesIO(signing.verified(checkpoint.read_bytes(), "ckpt")), weights_only=False
    )
    assert payload["fingerprint"]["slots"] == 2
    assert [s.finished for s in payload["runs"]] == finished and finished[0]
    assert [s.members for s in payload["runs"]] == [s.members for s in cut.runs]
    assert not payload["runs"][-1].members  # still pending
    while sum(s.finished for s in cut.runs) < sum(finished) + 1:
        cut.step()  # a run finished, another placed: lost with this session
    cut._close_logs()
    resumed = FleetTrainer(
        _cut_and_whole(tmp_path / "cut", 2), checkpoint=checkpoint, resume=True, **options
    )
    resumed.load_checkpoint(checkpoint)
    assert occupants(resumed) == table
    resumed._close_logs()
    results = FleetTrainer(
        _cut_and_whole(tmp_path / "cut", 2), checkpoint=checkpoint, resume=True, **options
    ).train()
    assert not checkpoint.exists() and all(r.finished and r.evaluation for r in results)
    for run in _cut_and_whole(tmp_path, 2):
        name = run.out.name  # type: ignore[union-attr]
        _assert_same_run(tmp_path / "cut" / name, tmp_path / "whole" / name, _agents(run.setting))


@pytest.mark.slow
def test_mixed_settings_with_slots_train_as_without(tmp_path) -> None:
    """Setting-1 and setting-2 runs and a stack of another shape, 2 runs at a time: each stack
    has min(2, runs needing it) members, and every run trains as in the fleet without slots;
    a pending run stopped before its turn is finished untrained, unevaluated."""

    def runs(root):  # fmt: skip
        return [
            FleetRun("1", 0.1, seed=0, out=root / "a"),
            FleetRun("2", 0.2, seed=1, out=root / "b", episodes=2),
            FleetRun("2", 0.1, seed=2, out=root / "c", hyperparams={"net_arch": [16]}),
            FleetRun("1", 0.2, seed=3, out=root / "d", episodes=2, hyperparams=OTHER),
            FleetRun("2", 0.3, seed=4, out=root / "e", episodes=2),
            FleetRun("1", 0.3, seed=5, out=root / "f"),
        ]

    options = dict(episodes=3, eval_episodes=2, progress=False, **TINY)
    slotted = FleetTrainer(runs(tmp_path / "slots"), slots=2, **options)
    sizes = {name: fleet.net.members for name, fleet in slotted.fleets.items()}
    assert sizes == {"av": 2, "pedestrian": 2, "av#1": 1, "pedestrian#1": 1}
    slotted.stop_run(5)
    results = slotted.train()
    assert [r.finished for r in results] == [True] * 5 + [False]
    assert results[5].episodes == 0 and results[5].evaluation is None
    assert not (tmp_path / "slots" / "f" / "eval.json").exists()
    assert read_log(tmp_path / "slots" / "f" / "av_log.csv")[1:] == []
    train_fleet(runs(tmp_path / "all"), **options)
    for run in runs(tmp_path)[:5]:
        name = run.out.name  # type: ignore[union-attr]
        _assert_same_run(tmp_path / "slots" / name, tmp_path / "all" / name, _agents(run.setting))


@pytest.mark.parametrize("slots", [0, -1, "x", True, 1.5])
def test_a_bad_slots_value_is_refused_naming_slots(tmp_path, slots) -> None:
    from highway_crosswalk.experiments.specs import make_specs
    from highway_crosswalk.experiments.sweep import run_sweep

    runs = [FleetRun("1", 0.0, seed=s, out=tmp_path / f"r{s}") for s in range(2)]
    with pytest.raises(ValueError, match=r"slots must be a positive integer"):
        FleetTrainer(runs, progress=False, slots=slots, **TINY)
    with pytest.raises(ValueError, match=r"slots must be a positive integer"):
        run_sweep(make_specs(["1"], [0.0], 1), tmp_path / "sweep", slots=slots)


def test_slots_for_every_run_are_a_fleet_without_slots(tmp_path) -> None:
    runs = [FleetRun("1", 0.0, seed=s, out=tmp_path / f"r{s}") for s in range(2)]
    assert FleetTrainer(runs, progress=False, slots=2, **TINY).slots is None
    assert FleetTrainer(runs, progress=False, slots=1, **TINY).slots == 1


def test_checkpoints_without_slots_resume_and_slots_must_match(tmp_path) -> None:
    """A checkpoint whose fingerprint names no slots (written before slots) resumes in a
    fleet without slots; one written with slots only in a fleet with the same."""
    from highway_crosswalk.training.fleet import CheckpointMismatch

    def runs():  # fmt: skip
        return [FleetRun("1", 0.1, seed=s, out=tmp_path / f"r{s}") for s in range(3)]

    checkpoint = tmp_path / "fleet.ckpt"
    options = dict(episodes=3, eval_episodes=0, progress=False, checkpoint=checkpoint, **TINY)
    trainer = FleetTrainer(runs(), **options)
    trainer.open_runs()
    trainer.step()
    trainer.save_checkpoint(checkpoint)
    trainer._close_logs()
    payload = th.load(
        io.BytesIO(signing.verified(checkpoint.read_bytes(), "c")), weights_only=False
    )
    del payload["fingerprint"]["slots"]
    buffer = io.BytesIO()
    th.save(payload, buffer)
    checkpoint.write_bytes(signing.sign(buffer.getvalue()))
    with pytest.raises(CheckpointMismatch, match="slots"):
        FleetTrainer(runs(), resume=True, slots=2, **options).load_checkpoint(checkpoint)
    resumed = FleetTrainer(runs(), resume=True, **options)
    resumed.load_checkpoint(checkpoint)
    resumed._close_logs()
    assert [s.done for s in resumed.runs] == [s.done for s in trainer.runs]


def _fleet_specs(episodes=(2, 3, 2)):
    import dataclasses

    from highway_crosswalk.experiments.specs import make_specs

    options = {"episodes": 3, "eval_episodes": 2, "select": "final", **TINY}
    specs = make_specs(["1", "2"], [0.1], 2, options=options)
    # runs of other lengths, so that the first ends early and the pending one takes its place
    return [dataclasses.replace(s, episodes=e) for s, e in zip(specs, (*episodes, 3), strict=True)]


@pytest.mark.slow
def test_sweep_resumes_a_fleet_with_slots_that_finished_runs_before_its_checkpoint(
    tmp_path,
) -> None:
    """A sweep whose fleet with slots was killed after finishing a run (evaluated, but no
    record yet) and refilling: the fleet resumes with all its runs (the finished one taken
    back, not recorded apart), and every run ends as in the uninterrupted sweep."""
    from highway_crosswalk.experiments.sweep import fleet_id, run_sweep

    specs = _fleet_specs()
    whole = run_sweep(specs, tmp_path / "whole", workers=1, progress=False, slots=2)
    assert whole.failed == []
    run_log = tmp_path / "whole" / "runs" / specs[0].run_id / "run.log"
    assert "4 runs, 2 at a time" in run_log.read_text()
    out = tmp_path / "cut"
    fleets_dir = out / "fleets"
    runs = [
        FleetRun(spec.setting, spec.ped_noise, spec.av_noise, spec.seed,
                 out / "runs" / spec.run_id, spec.episodes,
                 hyperparams=spec.hyperparameters)
        for spec in specs
    ]  # fmt: skip
    trainer = FleetTrainer(
        runs, episodes=3, eval_episodes=2, progress=False, overwrite=True, slots=2, **TINY
    )
    trainer.open_runs()
    while not any(s.finished for s in trainer.runs):
        trainer.step()
    trainer.save_checkpoint(fleets_dir / f"{fleet_id(specs)}.ckpt", seconds=1000.0)
    trainer._close_logs()
    done = {
        s.rundir.path.name: s.rundir.status_path.read_text() for s in trainer.runs if s.finished
    }
    (fleets_dir / f"{fleet_id(specs)}.json").write_text(
        json.dumps({"runs": [s.run_id for s in specs], "slots": 2})
    )
    outcome = run_sweep(specs, out, workers=1, progress=False)  # (slots from the checkpoint)
    assert outcome.failed == [] and sorted(outcome.executed) == sorted(s.run_id for s in specs)
    assert list(fleets_dir.iterdir()) == []
    for spec in specs:  # resumed, not started over: the finished run left as it was
        status = out / "runs" / spec.run_id / "status.json"
        if spec.run_id in done:
            assert status.read_text() == done[spec.run_id]
        else:
            assert json.loads(status.read_text())["train_seconds"] >= 1000.0
        _assert_same_run(
            out / "runs" / spec.run_id,
            tmp_path / "whole" / "runs" / spec.run_id,
            _agents(spec.setting),
        )


def test_sweep_slots_through_the_command_line(tmp_path, capsys) -> None:
    from highway_crosswalk.cli import main

    argv = ["sweep", "--settings", "1", "--ped-noise", "0.1", "--seeds", "3", "--episodes", "2",
            "--eval-episodes", "2", "--out", str(tmp_path), "--workers", "1",
            "--select", "final", "--slots", "2"]  # fmt: skip
    assert main(argv) == 0
    logs = [(d / "run.log").read_text() for d in sorted((tmp_path / "runs").iterdir())]
    assert len(logs) == 3 and all("3 runs, 2 at a time" in log for log in logs)
    assert main([*argv[:-1], "0"]) == 2
    assert "--slots: the value must be a positive integer" in capsys.readouterr().err


def test_runs_stopped_before_the_first_step_are_finished_untrained(tmp_path) -> None:
    runs = [FleetRun("1", 0.0, seed=s, out=tmp_path / f"r{s}") for s in range(3)]
    trainer = FleetTrainer(runs, episodes=2, eval_episodes=2, progress=False, slots=1, **TINY)
    for i in range(3):
        trainer.stop_run(i)
    results = trainer.train()
    assert [(r.episodes, r.finished, r.evaluation) for r in results] == [(0, False, None)] * 3
    for i in range(3):
        status = json.loads((tmp_path / f"r{i}" / "status.json").read_text())
        assert status["stopped"] and not status["finished"]
