"""Training of settings 1 and 2: the two-learner loop, the run directory, resume, the CLI."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from highway_crosswalk.agents import load_agent
from highway_crosswalk.agents.dqn import CrosswalkDQN
from highway_crosswalk.cli import main
from highway_crosswalk.common.rundir import LOG_COLUMNS
from highway_crosswalk.envs.settings import get_setting
from highway_crosswalk.training.common import make_training_env
from highway_crosswalk.training.sb3 import run_episode, train

#: Tiny budgets: learning starts after 30 transitions so the updates run too.
FAST = {"learning_starts": 30, "eval_episodes": 20, "progress": False, "tensorboard": False}


def read_log(path):
    with open(path, newline="", encoding="utf-8") as handle:
        return list(csv.reader(handle))


# ----------------------------------------------------------------- the two-learner loop


def two_learners(env, learning_starts=10_000):
    return {
        agent: CrosswalkDQN(
            observation_space=env.observation_space[i],
            action_space=env.action_space[i],
            agent=agent,
            seed=i,
            learning_starts=learning_starts,
        )
        for i, agent in enumerate(("av", "pedestrian"))
    }


def stored(model):
    buffer = model.replay_buffer
    n = buffer.pos
    return buffer.dones[:n, 0].copy(), buffer.timeouts[:n, 0].copy(), buffer.rewards[:n, 0].copy()


def test_the_timeout_is_stored_as_a_truncation_not_a_terminal_state():
    env = make_training_env(get_setting("2"), ped_noise=0.0, av_noise=0.05)
    env.configure({"timeout": 0.5, "initial_ttc_range": (4.0, 5.0)})  # 5 steps: nobody arrives
    models = two_learners(env)
    records = run_episode(env, models, episode=0, seed=3)
    for agent, model in models.items():
        dones, timeouts, _ = stored(model)
        assert records[agent].timeout and not records[agent].collision
        assert len(dones) == 5 == records[agent].length
        np.testing.assert_array_equal(dones, [0, 0, 0, 0, 1])  # ends the trajectory ...
        np.testing.assert_array_equal(timeouts, [0, 0, 0, 0, 1])  # ... as a time-out
        batch = model.replay_buffer._get_samples(np.array([4]))
        assert batch.dones.item() == 0.0  # so the target bootstraps


def test_an_arrived_agent_stops_adding_while_the_other_goes_on():
    env = make_training_env(get_setting("2"), ped_noise=0.0, av_noise=0.05)
    for seed in range(40):
        models = two_learners(env)
        records = run_episode(env, models, episode=0, seed=seed)
        av, ped = records["av"], records["pedestrian"]
        if av.collision or av.length == ped.length or not (av.arrived or ped.arrived):
            continue
        first, second = ("av", "pedestrian") if av.length < ped.length else ("pedestrian", "av")
        assert records[first].arrived
        dones, timeouts, rewards = stored(models[first])
        assert len(dones) == records[first].length
        assert dones[-1] == 1 and timeouts[-1] == 0  # a real terminal: its goal
        assert dones[:-1].sum() == 0
        other_dones, _, _ = stored(models[second])
        assert len(other_dones) == records[second].length > records[first].length
        assert rewards.sum() == pytest.approx(records[first].ret)
        break
    else:
        pytest.fail("no episode where one agent arrived before the other in 40 seeds")


def test_a_collision_is_terminal_for_both_learners():
    env = make_training_env(get_setting("2"), ped_noise=0.0, av_noise=0.05)
    for seed in range(40):
        models = two_learners(env)
        records = run_episode(env, models, episode=0, seed=seed)
        if not records["av"].collision:
            continue
        for agent, model in models.items():
            dones, timeouts, rewards = stored(model)
            if len(dones) == records[agent].length and not records[agent].arrived:
                assert dones[-1] == 1 and timeouts[-1] == 0
                assert rewards[-1] <= -10.0
        break
    else:
        pytest.fail("no collision in 40 random episodes")


def test_training_env_uses_the_training_margin_and_the_rule_pedestrian():
    env = make_training_env(get_setting("1"), ped_noise=0.2, av_noise=0.05)
    assert env.config["collision_margin"] == 1.5
    assert env.config["controlled"] == "av"
    assert env.config["pedestrian_policy"] == "ttc_rule"
    assert env.config["pedestrian_noise"] == 0.2
    assert make_training_env(get_setting("2"), 0.0, 0.05).config["controlled"] == "both"
    with pytest.raises(ValueError, match="settings 1 and 2"):
        make_training_env(get_setting("X"), 0.0, 0.05)


# ----------------------------------------------------------------- the CLI


@pytest.mark.parametrize("setting", ["1", "2"])
def test_train_through_the_cli(tmp_path, capsys, setting):
    run = tmp_path / "run"
    code = main(
        [
            "train",
            "--setting",
            setting,
            "--ped-noise",
            "0.1",
            "--seed",
            "0",
            "--episodes",
            "5",
            "--out",
            str(run),
            "--eval-episodes",
            "20",
            "--no-progress",
            "--learning-starts",
            "30",
            "--gamma",
            "0.95",
            "--net-arch",
            "32,32",
            "--checkpoint-every",
            "2",
        ]
    )
    assert code == 0, capsys.readouterr().err
    learners = ["av"] if setting == "1" else ["av", "pedestrian"]
    for agent in learners:
        log = read_log(run / f"{agent}_log.csv")
        assert tuple(log[0]) == LOG_COLUMNS and len(log) == 6
        assert [row[0] for row in log[1:]] == ["0", "1", "2", "3", "4"]
        assert all(float(row[LOG_COLUMNS.index("epsilon")]) == 1.0 for row in log[1:])
        model = load_agent(run / f"{agent}.zip", agent=agent)
        assert model.gamma == 0.95 and model.policy.net_arch == [32, 32]
        assert (run / "tensorboard" / agent).is_dir()
        assert (run / "checkpoints" / f"{agent}_replay_buffer.pkl").is_file()
    assert (run / "pedestrian.zip").exists() == (setting == "2")
    config = json.loads((run / "config.json").read_text())
    assert (
        config["setting"] == setting and config["ped_noise"] == 0.1 and config["av_noise"] == 0.05
    )
    assert config["env_config"]["collision_margin"] == 1.5
    assert config["hyperparameters"]["gamma"] == 0.95
    assert config["hyperparameters"]["buffer_size"] == 50_000
    assert "stable-baselines3" in config["versions"] and "torch" in config["versions"]
    evaluation = json.loads((run / "eval.json").read_text())
    assert evaluation["episodes"] == 20 and evaluation["collision_margin"] == 0.5
    assert evaluation["setting"] == setting
    assert json.loads((run / "status.json").read_text())["finished"] is True

    # a finished run is not overwritten unless asked
    again = [
        "train",
        "--setting",
        setting,
        "--ped-noise",
        "0.1",
        "--seed",
        "0",
        "--episodes",
        "3",
        "--out",
        str(run),
        "--eval-episodes",
        "0",
        "--no-progress",
    ]
    capsys.readouterr()
    assert main(again) == 2
    assert "finished training run" in capsys.readouterr().err
    assert len(read_log(run / "av_log.csv")) == 6
    assert main([*again, "--overwrite"]) == 0
    assert len(read_log(run / "av_log.csv")) == 4
    assert not (run / "eval.json").exists()


def test_cli_rejects_bad_input(capsys):
    assert main(["train", "--setting", "X", "--ped-noise", "0", "--seed", "0", "--out", "r"]) == 2
    assert main(["train", "--setting", "1", "--ped-noise", "-1", "--seed", "0", "--out", "r"]) == 2
    assert (
        main(
            [
                "train",
                "--setting",
                "1",
                "--ped-noise",
                "0",
                "--seed",
                "0",
                "--out",
                "r",
                "--net-arch",
                "a,b",
            ]
        )
        == 2
    )


def test_unknown_hyperparameters_are_rejected(tmp_path):
    with pytest.raises(ValueError, match="Unknown hyperparameter"):
        train("1", 0.0, out=tmp_path / "r", episodes=1, lerning_rate=1e-3, **FAST)


# ----------------------------------------------------------------- reproducibility, resume


def test_same_seed_twice_gives_identical_logs(tmp_path):
    logs = []
    for name, seed in (("a", 4), ("b", 4), ("c", 5)):
        train("2", 0.1, seed=seed, episodes=6, out=tmp_path / name, **FAST)
        logs.append(
            [read_log(tmp_path / name / f"{agent}_log.csv") for agent in ("av", "pedestrian")]
        )
    assert logs[0] == logs[1]
    assert logs[0] != logs[2]
    losses = [row[LOG_COLUMNS.index("mean_loss")] for row in logs[0][0][1:]]
    assert any(losses)  # the updates ran, and their losses are reproduced too


def test_resume_continues_from_the_checkpoint(tmp_path):
    common = dict(seed=2, episodes=7, checkpoint_every=3, **FAST)
    full = train("2", 0.0, out=tmp_path / "full", **common)
    assert full.finished

    # Interrupted after episode 5: the last checkpoint is at episode 3.
    stopped = train("2", 0.0, out=tmp_path / "cut", callback=lambda done, _: done < 5, **common)
    assert not stopped.finished and stopped.episodes == 5
    assert len(read_log(tmp_path / "cut" / "av_log.csv")) == 6
    state = json.loads((tmp_path / "cut" / "checkpoints" / "state.json").read_text())
    assert state["episodes_done"] == 3
    with pytest.raises(ValueError, match="unfinished training run"):
        train("2", 0.0, out=tmp_path / "cut", **common)
    with pytest.raises(ValueError, match="different configuration"):
        train("2", 0.3, out=tmp_path / "cut", resume=True, **common)

    seen = []
    resumed = train(
        "2",
        0.0,
        out=tmp_path / "cut",
        resume=True,
        callback=lambda done, records: seen.append((done, records["av"].epsilon)),
        **common,
    )
    assert resumed.finished and resumed.episodes == 7
    assert [done for done, _ in seen] == [4, 5, 6, 7]  # continued from the checkpoint's counter
    for agent in ("av", "pedestrian"):
        assert read_log(tmp_path / "cut" / f"{agent}_log.csv") == read_log(
            tmp_path / "full" / f"{agent}_log.csv"
        )
        a = load_agent(tmp_path / "cut" / f"{agent}.zip", agent)
        b = load_agent(tmp_path / "full" / f"{agent}.zip", agent)
        assert a._episode_num == b._episode_num == 7
        assert a.num_timesteps == b.num_timesteps
    assert resumed.evaluation == {**full.evaluation, "wall_time": resumed.evaluation["wall_time"]}
    with pytest.raises(ValueError, match="already finished"):
        train("2", 0.0, out=tmp_path / "cut", resume=True, **common)


def test_ctrl_c_checkpoints_the_finished_episode_and_resume_finishes(tmp_path, monkeypatch):
    """Ctrl-C in the middle of an episode: the episode ends, is checkpointed (not only the
    last periodic checkpoint), KeyboardInterrupt follows, SIGINT's handler is restored; the
    resumed run ends as the uninterrupted one."""
    import os
    import signal

    import highway_crosswalk.training.sb3 as sb3

    common = dict(seed=2, episodes=6, checkpoint_every=4, **FAST)
    train("2", 0.0, out=tmp_path / "full", **common)
    played = sb3.run_episode
    count = []

    def episode_with_ctrl_c(*args, **kwargs):
        count.append(1)
        if len(count) == 3:  # in the middle of episode index 2
            os.kill(os.getpid(), signal.SIGINT)
        return played(*args, **kwargs)

    monkeypatch.setattr(sb3, "run_episode", episode_with_ctrl_c)
    before = signal.getsignal(signal.SIGINT)
    with pytest.raises(KeyboardInterrupt):
        train("2", 0.0, out=tmp_path / "cut", **common)
    assert signal.getsignal(signal.SIGINT) is before
    state = json.loads((tmp_path / "cut" / "checkpoints" / "state.json").read_text())
    assert state["episodes_done"] == 3  # the interrupted episode was finished and kept
    monkeypatch.setattr(sb3, "run_episode", played)
    resumed = train("2", 0.0, out=tmp_path / "cut", resume=True, **common)
    assert resumed.finished and resumed.episodes == 6
    for agent in ("av", "pedestrian"):
        assert read_log(tmp_path / "cut" / f"{agent}_log.csv") == read_log(
            tmp_path / "full" / f"{agent}_log.csv"
        )


def test_resume_needs_a_run(tmp_path):
    with pytest.raises(ValueError, match="holds no training run"):
        train("1", 0.0, out=tmp_path / "nothing", resume=True, **FAST)


# ----------------------------------------------------------------- learning


@pytest.mark.slow
def test_setting_1_learns_to_avoid_the_rule_pedestrian(tmp_path):
    """A short setting-1 run at alpha_ped = 0 (4-12 minutes, by machine load): far fewer
    collisions than a random AV, in an evaluation with eta = 0.5 m."""
    result = train(
        "1",
        0.0,
        seed=0,
        episodes=1200,
        out=tmp_path / "run",
        eval_episodes=2000,
        progress=False,
        tensorboard=False,
        random_episodes=100,
        epsilon_decay_end=400,
    )
    log = read_log(tmp_path / "run" / "av_log.csv")
    early = np.mean([int(row[3]) for row in log[1:101]])  # random episodes
    assert early > 0.1
    assert result.evaluation["collision_rate"] < 0.02
    assert result.evaluation["timeout_rate"] < 0.05


def test_train_select_best_keeps_the_best_validation(tmp_path):
    import csv

    from highway_crosswalk.cli import main

    out = tmp_path / "run"
    argv = ["train", "--setting", "1", "--ped-noise", "0.1", "--seed", "2", "--episodes", "6",
            "--out", str(out), "--eval-episodes", "3", "--no-progress", "--no-tensorboard",
            "--learning-starts", "40", "--select", "best", "--validate-every", "2"]  # fmt: skip
    assert main(argv) == 0
    with open(out / "validation.csv", newline="", encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    assert [int(r["episode"]) for r in rows] == [2, 4, 6]
    chosen = max(int(r["episode"]) for r in rows if r["best"] == "1")
    status = json.loads((out / "status.json").read_text())
    assert status["selected"] == {"select": "best", "episode": chosen}
    assert (out / "av.zip").read_bytes() == (out / "best" / "av.zip").read_bytes()
    assert (out / "final" / "av.zip").is_file()


class _Killed(BaseException):
    """A process's death at a file operation (not an Exception: nothing handles it)."""


class _Dying:
    """``os`` or ``shutil`` for the run directory's code, whose ``replace`` / ``rmtree``
    counts its calls and dies at call number ``at`` (before doing it)."""

    def __init__(self, module: object, name: str, counter: list[int], at: int | None) -> None:
        self._module, self._name, self._counter, self._at = module, name, counter, at

    def __getattr__(self, attr: str) -> object:
        real = getattr(self._module, attr)
        if attr != self._name:
            return real

        def operation(*args: object, **kwargs: object) -> object:
            self._counter[0] += 1
            if self._counter[0] == self._at:
                raise _Killed
            return real(*args, **kwargs)

        return operation


def test_a_training_killed_at_any_checkpoint_file_operation_resumes_exactly(tmp_path, monkeypatch):
    import os
    import shutil

    from highway_crosswalk.common import rundir

    common = dict(seed=4, episodes=5, checkpoint_every=2, **FAST)
    full = train("1", 0.1, out=tmp_path / "full", **common)

    def patch(counter: list[int], at: int | None) -> None:
        monkeypatch.setattr(rundir, "os", _Dying(os, "replace", counter, at))
        monkeypatch.setattr(rundir, "shutil", _Dying(shutil, "rmtree", counter, at))

    counter = [0]
    patch(counter, None)
    train("1", 0.1, out=tmp_path / "count", **common)
    operations = counter[0]
    assert operations >= 6  # two rotations at least: rmtree and two replaces each
    for at in range(1, operations + 1):
        out = tmp_path / f"killed-{at}"
        patch([0], at)
        with pytest.raises(_Killed):
            train("1", 0.1, out=out, **common)
        monkeypatch.setattr(rundir, "os", os)
        monkeypatch.setattr(rundir, "shutil", shutil)
        try:
            resumed = train("1", 0.1, out=out, resume=True, **common)
        except ValueError as error:  # killed before its first checkpoint was complete
            assert "no checkpoint yet" in str(error), (at, error)
            resumed = train("1", 0.1, out=out, overwrite=True, **common)
        assert resumed.finished, at
        assert read_log(out / "av_log.csv") == read_log(tmp_path / "full" / "av_log.csv"), at
        assert resumed.evaluation["collisions"] == full.evaluation["collisions"], at
        assert not (out / "checkpoints.old").exists() and not (out / "checkpoints.tmp").exists()


def test_overwrite_removes_the_leftovers_of_a_cut_rotation(tmp_path):
    from highway_crosswalk.common.rundir import RunDir

    run = RunDir(tmp_path / "run")
    run.write_status(2, 4, finished=False)
    folders = ("checkpoints", "checkpoints.tmp", "checkpoints.old")
    for name in folders:
        (run.path / name).mkdir()
        (run.path / name / "state.json").write_text("{}")
    assert run.prepare(resume=False, overwrite=True) is False
    assert not [name for name in (*folders, "status.json") if (run.path / name).exists()]


def test_numpy_scalars_are_taken_by_train_and_its_resume(tmp_path):
    arguments = dict(seed=np.int64(1), checkpoint_every=np.int64(1), gamma=np.float32(0.95),
                     n_steps=np.int64(2), **{**FAST, "eval_episodes": np.int64(2)})  # fmt: skip
    out = tmp_path / "run"
    train("1", np.float32(0.1), out=out, episodes=np.int64(1), **arguments)
    config = json.loads((out / "config.json").read_text())
    assert config["ped_noise"] == float(np.float32(0.1)) and config["seed"] == 1
    assert config["hyperparameters"]["n_steps"] == 2
    resumed = train("1", np.float32(0.1), out=out, episodes=np.int64(2), resume=True, **arguments)
    assert resumed.finished and resumed.episodes == 2


#: Run in a `train` process: the CLI, killed by a real SIGKILL (no handler, no ``finally``
#: runs) at the run directory's file operation number argv[1] (os.replace, shutil.rmtree).
_KILLED_TRAIN = """
import os, shutil, signal, sys
from highway_crosswalk.common import rundir
from highway_crosswalk.cli import main
at, count = int(sys.argv[1]), [0]
class Dying:
    def __init__(self, module, name):
        self.module, self.name = module, name
    def __getattr__(self, attr):
        real = getattr(self.module, attr)
        if attr != self.name:
            return real
        def operation(*args, **kwargs):
            count[0] += 1
            if count[0] == at:
                os.kill(os.getpid(), signal.SIGKILL)
            return real(*args, **kwargs)
        return operation
rundir.os, rundir.shutil = Dying(os, "replace"), Dying(shutil, "rmtree")
sys.exit(main(sys.argv[2:]))
"""


def test_train_killed_by_sigkill_at_each_checkpoint_file_operation_resumes_exactly(
    tmp_path, monkeypatch
):
    """Fault injection with real signals: `train` processes killed by SIGKILL at each file
    operation of their checkpoint rotations in turn (nothing of theirs runs after it); each
    rerun with --resume (or, killed before a first checkpoint was complete, --overwrite) ends
    with the logs of an uninterrupted run and no rotation leftovers."""
    import os
    import shutil
    import signal
    import subprocess
    import sys

    from highway_crosswalk.common import rundir

    common = dict(seed=4, episodes=4, checkpoint_every=2, **FAST)
    train("1", 0.1, out=tmp_path / "full", **common)
    counter = [0]
    monkeypatch.setattr(rundir, "os", _Dying(os, "replace", counter, None))
    monkeypatch.setattr(rundir, "shutil", _Dying(shutil, "rmtree", counter, None))
    train("1", 0.1, out=tmp_path / "count", **common)
    monkeypatch.undo()
    assert counter[0] >= 4  # two rotations: one replace, then two replaces and an rmtree
    argv = ["train", "--setting", "1", "--ped-noise", "0.1", "--seed", "4", "--episodes", "4",
            "--checkpoint-every", "2", "--learning-starts", "30", "--eval-episodes", "20",
            "--no-progress", "--no-tensorboard"]  # fmt: skip
    for at in range(1, counter[0] + 1):
        out = tmp_path / f"killed-{at}"
        run = [sys.executable, "-c", _KILLED_TRAIN, str(at), *argv, "--out", str(out)]
        killed = subprocess.run(run, capture_output=True, text=True, timeout=300)
        assert killed.returncode == -signal.SIGKILL, (at, killed.stderr)
        again = "--resume" if rundir.RunDir(out).has_checkpoint() else "--overwrite"
        resumed = subprocess.run([*run[:3], "0", *argv, "--out", str(out), again],
                                 capture_output=True, text=True, timeout=300)  # fmt: skip
        assert resumed.returncode == 0, (at, resumed.stderr)
        assert read_log(out / "av_log.csv") == read_log(tmp_path / "full" / "av_log.csv"), at
        assert not (out / "checkpoints.old").exists() and not (out / "checkpoints.tmp").exists()
