"""Training of settings 1 and 2: the reference loop's episode, ``train()`` (a fleet of one run)
step for step as the reference loop, the run directory, resume, the CLI."""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import numpy as np
import pytest
from fleet_helpers import QUICK, TINY, assert_logs_match, read_log
from reference_loop import run_episode
from reference_loop import train as reference_train

from highway_crosswalk import train
from highway_crosswalk.agents import load_agent
from highway_crosswalk.agents.dqn import CrosswalkDQN
from highway_crosswalk.cli import main
from highway_crosswalk.common.rundir import LOG_COLUMNS, RunDir
from highway_crosswalk.envs.settings import get_setting
from highway_crosswalk.training.common import make_training_env
from highway_crosswalk.training.fleet import CheckpointMismatch, FleetTrainer

#: Tiny budgets: learning starts after 30 transitions so the updates run too.
FAST = {"learning_starts": 30, "eval_episodes": 20, **QUICK}

# ----------------------------------------------------------------- the reference episode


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


# ----------------------------------------------------------------- train() is the reference


@pytest.mark.parametrize("zeta", [None, 2.0])
def test_train_plays_the_reference_loop_step_for_step(tmp_path, zeta):
    """``train()``, a fleet of one run, plays the very episodes of the reference loop (the
    SB3 pieces driven by hand, tests/reference_loop.py) in settings 1 and 2: same actions,
    returns and counts, the same losses up to float rounding; its models are the loop's."""
    tiny = {**TINY, "exploration_zeta": zeta}
    for setting, noise, seed in (("1", 0.1, 0), ("2", 0.2, 1)):
        common = dict(seed=seed, episodes=5, eval_episodes=0, **tiny)
        train(setting, noise, out=tmp_path / f"train{setting}", **common, **QUICK)
        reference_train(setting, noise, out=tmp_path / f"ref{setting}", **common)
        agents = ("av",) if setting == "1" else ("av", "pedestrian")
        for agent in agents:
            ours = read_log(tmp_path / f"train{setting}" / f"{agent}_log.csv")
            assert_logs_match(ours, read_log(tmp_path / f"ref{setting}" / f"{agent}_log.csv"))
            assert any(row[LOG_COLUMNS.index("mean_loss")] for row in ours[1:])  # it learned
            a, b = (load_agent(tmp_path / f"{d}{setting}" / f"{agent}.zip", agent)
                    for d in ("train", "ref"))  # fmt: skip
            assert a._episode_num == b._episode_num == 5 and a.num_timesteps == b.num_timesteps
            for x, y in zip(a.policy.parameters(), b.policy.parameters(), strict=True):
                assert np.allclose(x.detach().numpy(), y.detach().numpy(), atol=1e-5)
        config = json.loads((tmp_path / f"train{setting}" / "config.json").read_text())
        assert config["trainer"] == "fleet" and config["fleet"]["runs"] == 1
        assert config["hyperparameters"]["exploration_zeta"] == zeta
        assert not RunDir(tmp_path / f"train{setting}").has_checkpoint()  # deleted at the end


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
            "--select",
            "final",
            "--learning-starts",
            "30",
            "--gamma",
            "0.95",
            "--net-arch",
            "32,32",
            "--checkpoint-every",
            "1.5",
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
        assert list((run / "tensorboard" / agent).glob("events.out.tfevents.*"))
    assert not (run / "checkpoint.pt").exists()  # checkpointed as it trained, then deleted
    assert (run / "pedestrian.zip").exists() == (setting == "2")
    config = json.loads((run / "config.json").read_text())
    assert (
        config["setting"] == setting and config["ped_noise"] == 0.1 and config["av_noise"] == 0.05
    )
    assert config["env_config"]["collision_margin"] == 1.5
    assert config["hyperparameters"]["gamma"] == 0.95
    assert config["hyperparameters"]["buffer_size"] == 50_000
    assert config["select"] == "final"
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
        "--no-tensorboard",
        "--select",
        "final",
    ]
    capsys.readouterr()
    assert main(again) == 2
    assert "finished training run" in capsys.readouterr().err
    assert len(read_log(run / "av_log.csv")) == 6
    assert main([*again, "--resume"]) == 2  # nothing to resume
    assert "already finished" in capsys.readouterr().err
    assert main([*again, "--overwrite"]) == 0
    assert len(read_log(run / "av_log.csv")) == 4
    assert not (run / "eval.json").exists() and not (run / "tensorboard").exists()


def test_cli_rejects_bad_input(tmp_path, capsys):
    out = str(tmp_path / "r")
    base = ["train", "--ped-noise", "0", "--seed", "0", "--out", out]
    assert main(["train", "--setting", "X", *base[1:]]) == 2
    assert main(["train", "--setting", "1", "--ped-noise", "-1", *base[3:]]) == 2
    assert main(["train", "--setting", "1", *base[1:], "--net-arch", "a,b"]) == 2
    capsys.readouterr()
    # checked together (epsilon's schedule), before anything is written
    argv = ["train", "--setting", "1", *base[1:], "--random-episodes", "10",
            "--epsilon-decay-end", "5", "--no-tensorboard"]  # fmt: skip
    assert main(argv) == 2
    assert "--random-episodes --epsilon-decay-end:" in capsys.readouterr().err
    assert main(["train", "--setting", "1", *base[1:], "--checkpoint-every", "0"]) == 2
    assert "--checkpoint-every" in capsys.readouterr().err
    assert not (tmp_path / "r" / "config.json").exists()


def test_bad_arguments_of_train_are_refused(tmp_path):
    with pytest.raises(ValueError, match=r"Unknown option\(s\) \['lerning_rate'\]"):
        train("1", 0.0, out=tmp_path / "r", episodes=1, lerning_rate=1e-3, **FAST)
    for removed in ("train_freq", "gradient_steps"):  # the fleet takes one step per env step
        with pytest.raises(ValueError, match=rf"Unknown option\(s\) \['{removed}'\]"):
            train("1", 0.0, out=tmp_path / "r", episodes=1, **{removed: 1}, **FAST)
    with pytest.raises(ValueError, match="Unknown preset"):
        train("1", 0.0, out=tmp_path / "r", preset="fast", **FAST)
    with pytest.raises(ValueError, match="episodes"):
        train("1", 0.0, out=tmp_path / "r", episodes=0, **FAST)
    with pytest.raises(ValueError, match="gamma"):
        train("1", 0.0, out=tmp_path / "r", episodes=1, gamma=1.5, **FAST)
    with pytest.raises(ValueError, match="ped_noise"):
        train("1", -0.1, out=tmp_path / "r", episodes=1, **FAST)
    with pytest.raises(ValueError, match="no learner"):
        train("X", 0.0, out=tmp_path / "r", episodes=1, **FAST)
    with pytest.raises(ValueError, match="checkpoint_every"):
        train("1", 0.0, out=tmp_path / "r", episodes=1, checkpoint_every=0, **FAST)
    with pytest.raises(ValueError, match="device must be one of"):
        train("1", 0.0, out=tmp_path / "r", episodes=1, device="tpu", **FAST)
    with pytest.raises(ValueError, match="resume and overwrite"):
        train("1", 0.0, out=tmp_path / "r", resume=True, overwrite=True, **FAST)
    assert not (tmp_path / "r" / "config.json").exists()


def test_the_paper_preset_and_the_given_options_over_it(tmp_path):
    out = tmp_path / "run"
    train("1", 0.0, out=out, episodes=1, eval_episodes=0, preset="paper",
          exploration_final_eps=0.02, progress=False, tensorboard=False, **TINY)  # fmt: skip
    config = json.loads((out / "config.json").read_text())
    assert config["select"] == "final"
    assert config["hyperparameters"]["exploration_zeta"] is None
    assert config["hyperparameters"]["exploration_final_eps"] == 0.02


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


def test_a_callback_stops_the_run_checkpointed_and_resume_continues_it(tmp_path):
    common = dict(seed=2, episodes=7, **FAST)
    full = train("2", 0.0, out=tmp_path / "full", **common)
    assert full.finished

    # stopped by its callback after episode 5: checkpointed there
    stopped = train("2", 0.0, out=tmp_path / "cut", callback=lambda done, _: done < 5, **common)
    assert not stopped.finished and stopped.episodes == 5
    cut = RunDir(tmp_path / "cut")
    assert cut.has_checkpoint() and len(read_log(cut.episode_log_path("av"))) == 6
    status = cut.read_status()
    assert status["episodes_done"] == 5 and status["finished"] is False
    with pytest.raises(ValueError, match="unfinished training run"):
        train("2", 0.0, out=tmp_path / "cut", **common)
    # other options, another run: refused, and the run left as it was
    for other in ({"ped_noise": 0.3}, {"gamma": 0.9}, {"episodes": 9}, {"seed": 3}):
        arguments = {"ped_noise": 0.0, **common, **other}
        with pytest.raises(CheckpointMismatch, match="different fleet"):
            train("2", out=tmp_path / "cut", resume=True, **arguments)
    assert cut.has_checkpoint() and cut.read_status()["episodes_done"] == 5

    seen = []
    resumed = train(
        "2",
        0.0,
        out=tmp_path / "cut",
        resume=True,
        callback=lambda done, records: seen.append((done, records["av"].episode)),
        **common,
    )
    assert resumed.finished and resumed.episodes == 7
    assert seen == [(6, 5), (7, 6)]  # continued from the checkpoint's episode
    assert not cut.has_checkpoint()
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


def test_ctrl_c_checkpoints_between_joint_steps_and_resume_finishes(tmp_path, monkeypatch, capsys):
    """Ctrl-C in the middle of an episode: the joint step ends, is checkpointed, then
    KeyboardInterrupt (the CLI: exit 130 with a notice), SIGINT's handler restored; the
    resumed run (--resume) ends as the uninterrupted one."""
    argv = ["train", "--setting", "2", "--ped-noise", "0.0", "--seed", "2", "--episodes", "5",
            "--eval-episodes", "0", "--no-progress", "--no-tensorboard", "--select", "final",
            "--learning-starts", "30"]  # fmt: skip
    assert main([*argv, "--out", str(tmp_path / "full")]) == 0
    joint_step = FleetTrainer._joint_step
    calls = []

    def step_then_ctrl_c(self) -> int:
        calls.append(1)
        if len(calls) == 150:  # in the middle of an episode
            os.kill(os.getpid(), signal.SIGINT)
        return joint_step(self)

    monkeypatch.setattr(FleetTrainer, "_joint_step", step_then_ctrl_c)
    before = signal.getsignal(signal.SIGINT)
    capsys.readouterr()
    assert main([*argv, "--out", str(tmp_path / "cut")]) == 130
    assert "interrupted: checkpointed" in capsys.readouterr().err
    assert len(calls) == 150 and signal.getsignal(signal.SIGINT) is before
    cut = RunDir(tmp_path / "cut")
    assert cut.has_checkpoint() and not cut.read_status()["finished"]
    monkeypatch.undo()
    assert main([*argv, "--out", str(tmp_path / "cut"), "--resume"]) == 0
    assert not cut.has_checkpoint() and cut.read_status()["finished"]
    for agent in ("av", "pedestrian"):
        assert read_log(tmp_path / "cut" / f"{agent}_log.csv") == read_log(
            tmp_path / "full" / f"{agent}_log.csv"
        )


def test_checkpoints_every_so_many_seconds(tmp_path, monkeypatch):
    """``checkpoint_every`` is in seconds of training: checkpoints come as often as asked
    (here: after every joint step), each with the episodes done so far in status.json."""
    saved = []
    save = FleetTrainer.save_checkpoint

    def counted(self, path, seconds=0.0):
        saved.append((Path(path), self.runs[0].done))
        save(self, path, seconds)

    monkeypatch.setattr(FleetTrainer, "save_checkpoint", counted)
    out = tmp_path / "often"
    train("1", 0.0, out=out, episodes=2, checkpoint_every=1e-9, **{**FAST, "eval_episodes": 0})
    steps = sum(int(row[LOG_COLUMNS.index("length")]) for row in read_log(out / "av_log.csv")[1:])
    assert len(saved) == steps and {path for path, _ in saved} == {out / "checkpoint.pt"}
    assert [done for _, done in saved][-1] == 2
    saved.clear()
    train("1", 0.0, out=tmp_path / "rarely", episodes=2, **{**FAST, "eval_episodes": 0})
    assert saved == []  # the default, 300 s: none in a short run


def test_resume_needs_a_run_and_its_checkpoint(tmp_path):
    with pytest.raises(ValueError, match="holds no training run"):
        train("1", 0.0, out=tmp_path / "nothing", resume=True, **FAST)
    run = RunDir(tmp_path / "cut")  # killed before its first checkpoint
    run.write_status(0, 3, finished=False)
    with pytest.raises(ValueError, match="no checkpoint yet"):
        train("1", 0.0, out=run.path, resume=True, **FAST)
    assert train("1", 0.0, out=run.path, episodes=1, overwrite=True, **FAST).finished


def test_tensorboard_and_the_progress_bar(tmp_path, capsys):
    """TensorBoard event files per learner with every episode's scalars at the learner's
    step, and a progress bar over the run's episodes."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    out = tmp_path / "run"
    train("2", 0.1, seed=1, out=out, episodes=3, eval_episodes=0, select="final",
          progress=True, tensorboard=True, **TINY)  # fmt: skip
    bar = capsys.readouterr().err
    assert "train setting 2" in bar and "3/3" in bar
    for agent in ("av", "pedestrian"):
        events = EventAccumulator(str(out / "tensorboard" / agent))
        events.Reload()
        tags = events.Tags()["scalars"]
        for tag in ("episode/return", "episode/length", "episode/collision", "episode/epsilon"):
            assert tag in tags, (agent, tag)
        log = read_log(out / f"{agent}_log.csv")[1:]
        returns = events.Scalars("episode/return")
        assert [e.step for e in returns] == [int(row[-1]) for row in log]
        np.testing.assert_allclose([e.value for e in returns], [float(row[1]) for row in log],
                                   rtol=1e-6)  # fmt: skip
    train("1", 0.1, out=tmp_path / "quiet", episodes=1, eval_episodes=0, **QUICK)
    assert "train setting" not in capsys.readouterr().err
    assert not (tmp_path / "quiet" / "tensorboard").exists()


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
        random_episodes=100,
        epsilon_decay_end=400,
        **QUICK,
    )
    log = read_log(tmp_path / "run" / "av_log.csv")
    early = np.mean([int(row[3]) for row in log[1:101]])  # random episodes
    assert early > 0.1
    assert result.evaluation["collision_rate"] < 0.02
    assert result.evaluation["timeout_rate"] < 0.05


def test_train_select_best_keeps_the_best_validation(tmp_path):
    import csv

    out = tmp_path / "run"
    argv = ["train", "--setting", "1", "--ped-noise", "0.1", "--seed", "2", "--episodes", "6",
            "--out", str(out), "--eval-episodes", "3", "--no-progress", "--no-tensorboard",
            "--learning-starts", "40", "--select", "best", "--validate-every", "2",
            "--validation-episodes", "10"]  # fmt: skip
    assert main(argv) == 0
    with open(out / "validation.csv", newline="", encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    assert [int(r["episode"]) for r in rows] == [2, 4, 6]
    chosen = max(int(r["episode"]) for r in rows if r["best"] == "1")
    status = json.loads((out / "status.json").read_text())
    assert status["selected"] == {"select": "best", "episode": chosen}
    assert (out / "av.zip").read_bytes() == (out / "best" / "av.zip").read_bytes()
    assert (out / "final" / "av.zip").is_file()


# ----------------------------------------------------------------- killed while checkpointing


class _Killed(BaseException):
    """A process's death at a file operation (not an Exception: nothing handles it)."""


def _dying_file_operations(monkeypatch, at: int | None) -> list[int]:
    """Count the file operations (``Path.write_bytes`` / ``write_text``, ``os.replace``) from
    now on, dying at number ``at`` (None: never): halfway through a write (half its data on
    disk), before a replace. Returns the counter."""
    count = [0]
    real = {"write_bytes": Path.write_bytes, "write_text": Path.write_text}
    real_replace = os.replace

    def counted(operation, torn):
        def run(*args, **kwargs):
            count[0] += 1
            if count[0] == at:
                if torn:
                    target, data = args[:2]
                    operation(target, data[: len(data) // 2])
                raise _Killed
            return operation(*args, **kwargs)

        return run

    for name, operation in real.items():
        monkeypatch.setattr(Path, name, counted(operation, torn=True))
    monkeypatch.setattr(os, "replace", counted(real_replace, torn=False))
    return count


def test_a_train_killed_at_any_file_operation_of_its_checkpoint_resumes_exactly(
    tmp_path, monkeypatch
):
    """A run stopped (checkpointed) after 2 of 5 episodes and resumed; its next checkpoint,
    after episode 4, dies at each of its file operations in turn (the checkpoint's write and
    replace, status.json's). Resumed from whichever checkpoint is complete, the run ends with
    the uninterrupted run's logs and evaluation."""
    common = dict(seed=4, episodes=5, **{**FAST, "eval_episodes": 5})
    full = train("1", 0.1, out=tmp_path / "full", **common)

    def killed_at(at: int | None, out: Path) -> int:
        """Train into ``out``, the checkpoint after episode 4 dying at its file operation
        ``at`` (None: never); the number of file operations from there on."""
        train("1", 0.1, out=out, callback=lambda done, _: done < 2, **common)
        counters = []

        def stop_at_4(done, _):
            if done == 4:  # count the file operations from here on: the checkpoint's
                counters.append(_dying_file_operations(monkeypatch, at))
            return done < 4

        try:
            train("1", 0.1, out=out, resume=True, callback=stop_at_4, **common)
        except _Killed:
            pass
        finally:
            monkeypatch.undo()
        return counters[0][0]

    operations = killed_at(None, tmp_path / "counting")
    assert operations >= 4  # the checkpoint's write and replace, status.json's
    for at in range(1, operations + 1):
        out = tmp_path / f"killed-{at}"
        killed_at(at, out)
        resumed = train("1", 0.1, out=out, resume=True, **common)
        assert resumed.finished, at
        assert read_log(out / "av_log.csv") == read_log(tmp_path / "full" / "av_log.csv"), at
        assert resumed.evaluation["collisions"] == full.evaluation["collisions"], at
        assert not [p.name for p in out.iterdir() if "checkpoint" in p.name], at


def test_overwrite_removes_the_checkpoint_and_earlier_checkpoint_folders(tmp_path):
    run = RunDir(tmp_path / "run")
    run.write_status(2, 4, finished=False)
    folders = ("checkpoints", "checkpoints.tmp", "checkpoints.old")  # of earlier versions
    for name in folders:
        (run.path / name).mkdir()
        (run.path / name / "state.json").write_text("{}")
    run.checkpoint_path.write_bytes(b"checkpoint")
    # what a write killed before its replace leaves (atomic_path's temporary file)
    (run.path / ".checkpoint.pt.4242.tmp").write_bytes(b"half a checkpoint")
    (run.path / ".notes.txt.4242.tmp").write_text("not the run's")
    assert run.prepare(resume=False, overwrite=True) is False
    names = (*folders, "checkpoint.pt", "status.json", ".checkpoint.pt.4242.tmp")
    assert not [name for name in names if (run.path / name).exists()]
    assert (run.path / ".notes.txt.4242.tmp").exists()  # only the run's own files go


def test_numpy_scalars_are_taken_by_train_and_its_resume(tmp_path):
    arguments = dict(seed=np.int64(1), checkpoint_every=np.int64(1), gamma=np.float32(0.95),
                     n_steps=np.int64(2), episodes=np.int64(3),
                     **{**FAST, "eval_episodes": np.int64(2)})  # fmt: skip
    out = tmp_path / "run"
    stopped = train("1", np.float32(0.1), out=out, callback=lambda done, _: done < 1, **arguments)
    assert not stopped.finished and stopped.episodes == 1
    config = json.loads((out / "config.json").read_text())
    assert config["ped_noise"] == float(np.float32(0.1)) and config["seed"] == 1
    assert config["hyperparameters"]["n_steps"] == 2 and config["episodes"] == 3
    resumed = train("1", np.float32(0.1), out=out, resume=True, **arguments)
    assert resumed.finished and resumed.episodes == 3


#: Run in a `train` process: the CLI, killed by a real SIGKILL (no handler, no ``finally``
#: runs) at file operation number argv[1] (a write or os.replace) of its checkpoint after
#: episode 2 (0: never killed); it checkpoints after episodes 2 and 3 only.
_KILLED_TRAIN = """
import os, signal, sys
from pathlib import Path
from highway_crosswalk.cli import main
from highway_crosswalk.training.fleet import FleetTrainer
at, count = int(sys.argv[1]), [0]
def dying(operation):
    def run(*args, **kwargs):
        count[0] += 1
        if count[0] == at:
            os.kill(os.getpid(), signal.SIGKILL)
        return operation(*args, **kwargs)
    return run
end, save = FleetTrainer._end_episode, FleetTrainer.save_checkpoint
def end_episode(self, state, truncated):
    end(self, state, truncated)
    self.checkpoint_every = 1e-9 if state.done in (2, 3) else 1e9  # due after this step
def save_checkpoint(self, path, seconds=0.0):
    self.checkpoint_every = 1e9
    if self.runs[0].done == 2 and at:
        Path.write_bytes, Path.write_text = dying(Path.write_bytes), dying(Path.write_text)
        os.replace = dying(os.replace)
    save(self, path, seconds)
FleetTrainer._end_episode, FleetTrainer.save_checkpoint = end_episode, save_checkpoint
sys.exit(main(sys.argv[2:]))
"""


@pytest.mark.slow
def test_train_killed_by_sigkill_at_each_checkpoint_file_operation_resumes_exactly(tmp_path):
    """Fault injection with real signals (the in-process test above is the fast one): `train`
    processes killed by SIGKILL at each file operation of their first checkpoint in turn
    (nothing of theirs runs after it); each rerun with --resume (or, killed before its first
    checkpoint was complete, --overwrite) ends with the logs of an uninterrupted run and no
    checkpoint left."""
    import subprocess
    import sys

    argv = ["train", "--setting", "1", "--ped-noise", "0.1", "--seed", "4", "--episodes", "4",
            "--learning-starts", "30", "--eval-episodes", "0", "--no-progress",
            "--no-tensorboard", "--select", "final"]  # fmt: skip
    full = tmp_path / "full"
    assert main([*argv, "--out", str(full)]) == 0
    for at in range(1, 5):  # the checkpoint's write and replace, status.json's
        out = tmp_path / f"killed-{at}"
        run = [sys.executable, "-c", _KILLED_TRAIN, str(at), *argv, "--out", str(out)]
        killed = subprocess.run(run, capture_output=True, text=True, timeout=300)
        assert killed.returncode == -signal.SIGKILL, (at, killed.stderr)
        again = "--resume" if RunDir(out).has_checkpoint() else "--overwrite"
        assert again == ("--resume" if at > 2 else "--overwrite"), at  # in place at op 2
        resumed = subprocess.run([*run[:3], "0", *argv, "--out", str(out), again],
                                 capture_output=True, text=True, timeout=300)  # fmt: skip
        assert resumed.returncode == 0, (at, resumed.stderr)
        assert read_log(out / "av_log.csv") == read_log(full / "av_log.csv"), at
        assert not RunDir(out).has_checkpoint()
