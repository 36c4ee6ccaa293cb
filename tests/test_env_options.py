"""A training's further environment keys (``env_options``, ``--env KEY=VALUE``): checked up
front, the same in training, validation and final evaluation, in the fleet and the reference
loop, recorded in config.json, kept by checkpoints, and read back by the commands that replay a
run."""

from __future__ import annotations

import json
import pickle

import pytest
from fleet_helpers import TINY, assert_logs_match, checkpoint_after, read_log, setting2_fleet
from reference_loop import train as reference_train

from highway_crosswalk.cli.main import main
from highway_crosswalk.common.rundir import read_run
from highway_crosswalk.envs.crosswalk_env import CrosswalkEnv
from highway_crosswalk.envs.settings import get_setting
from highway_crosswalk.experiments import runs as experiment_runs
from highway_crosswalk.experiments.specs import make_specs
from highway_crosswalk.training import common
from highway_crosswalk.training.common import check_env_options, make_training_env
from highway_crosswalk.training.fleet import CheckpointMismatch, FleetRun, FleetTrainer, train_fleet
from highway_crosswalk.training.options import env_option
from highway_crosswalk.training.single import train

NEVER = {"pedestrian_stops": "never"}


def test_env_options_are_checked_up_front(tmp_path) -> None:
    assert check_env_options(None) == {}
    assert check_env_options(NEVER) == NEVER
    with pytest.raises(ValueError, match=r"must not set \['collision_margin', 'controlled'\]"):
        check_env_options({"controlled": "av", "collision_margin": 0.5})
    with pytest.raises(ValueError, match="'pedestrian_stops' got 'curb'; expected one of"):
        check_env_options({"pedestrian_stops": "curb"})
    with pytest.raises(ValueError, match="Unknown configuration key 'pedestrian_stop'"):
        check_env_options({"pedestrian_stop": "never"})
    with pytest.raises(ValueError, match="mapping"):
        check_env_options([("pedestrian_stops", "never")])
    with pytest.raises(ValueError, match="pedestrian_stops"):
        FleetTrainer([FleetRun("2", 0.0, out=tmp_path / "a")], env_options={"pedestrian_stops": 1})
    with pytest.raises(ValueError, match="must not set"):
        train("2", 0.0, out=tmp_path / "b", tensorboard=False, select="final",
              env_options={"av_noise": 0.1})  # fmt: skip
    assert not (tmp_path / "b").exists()  # refused before the run directory is made


def test_the_training_env_has_them_beside_what_the_setting_sets() -> None:
    env = make_training_env(get_setting("2"), 0.1, 0.05, NEVER)
    assert env.config["pedestrian_stops"] == "never"
    assert env.config["controlled"] == "both" and env.config["collision_margin"] == 1.5


def test_cli_env_option_reads_json_or_a_string() -> None:
    assert env_option("pedestrian_stops=sidewalk") == ("pedestrian_stops", "sidewalk")
    assert env_option("street_widths=[6.0]") == ("street_widths", [6.0])
    assert env_option("timeout=20") == ("timeout", 20)
    for bad in ("pedestrian_stops", "=never"):
        with pytest.raises(ValueError, match="KEY=VALUE"):
            env_option(bad)


def _capture_evaluations(monkeypatch) -> list[dict]:
    """Record the env_config of every evaluation a training runs (validation, final)."""
    seen: list[dict] = []
    evaluate = common.evaluate

    def recording(*args, **kwargs):
        seen.append(dict(kwargs.get("env_config") or {}))
        return evaluate(*args, **kwargs)

    monkeypatch.setattr(common, "evaluate", recording)
    return seen


def test_the_fleet_and_the_reference_loop_train_validate_and_evaluate_with_them(
    tmp_path, monkeypatch
) -> None:
    seen = _capture_evaluations(monkeypatch)
    options = {
        "episodes": 8,
        "eval_episodes": 20,
        "progress": False,
        "validate_every": 4,
        "validation_episodes": 10,
        "env_options": NEVER,
    }
    train_fleet([FleetRun("2", 0.1, seed=2, out=tmp_path / "fleet")], **options, **TINY)
    reference_train("2", 0.1, seed=2, out=tmp_path / "reference", **options, **TINY)
    assert seen == [NEVER] * 6  # two validations and the final evaluation, per loop
    for agent in ("av", "pedestrian"):
        assert_logs_match(
            read_log(tmp_path / "fleet" / f"{agent}_log.csv"),
            read_log(tmp_path / "reference" / f"{agent}_log.csv"),
        )
    for run in ("fleet", "reference"):
        config = json.loads((tmp_path / run / "config.json").read_text())
        assert config["env_options"] == NEVER
        assert config["env_config"]["pedestrian_stops"] == "never"
        assert read_run(tmp_path / run).env_options == NEVER
    # the same run without them is another run: its learning pedestrian may stop anywhere
    del options["env_options"]
    train_fleet([FleetRun("2", 0.1, seed=2, out=tmp_path / "plain")], **options, **TINY)
    plain = json.loads((tmp_path / "plain" / "config.json").read_text())
    assert plain["env_options"] == {} and plain["env_config"]["pedestrian_stops"] == "anywhere"
    assert read_log(tmp_path / "plain" / "pedestrian_log.csv") != read_log(
        tmp_path / "fleet" / "pedestrian_log.csv"
    )


def test_a_checkpoint_resumes_only_with_its_env_options(tmp_path) -> None:
    checkpoint_after(setting2_fleet(tmp_path, env_options=NEVER), episodes=2)
    with pytest.raises(CheckpointMismatch, match="env_options"):
        setting2_fleet(tmp_path, resume=True, env_options=None).train()
    assert all(r.finished for r in setting2_fleet(tmp_path, resume=True, env_options=NEVER).train())


def test_a_train_run_resumes_only_with_its_env_options(tmp_path) -> None:
    options = {"episodes": 4, "eval_episodes": 0, "progress": False, "tensorboard": False,
               "select": "final", **TINY}  # fmt: skip
    out = tmp_path / "run"
    stopped = train("1", 0.0, out=out, callback=lambda done, _: done < 2, **options)
    assert not stopped.finished and (out / "checkpoint.pt").is_file()
    with pytest.raises(ValueError, match="env_options"):
        train("1", 0.0, out=out, resume=True, env_options=NEVER, **options)
    assert train("1", 0.0, out=out, resume=True, **options).finished


def test_a_pedestrian_pickled_before_pedestrian_stops_may_stop_anywhere() -> None:
    env = CrosswalkEnv(config={"controlled": "pedestrian"})
    env.reset(seed=0)
    old = env.pedestrian
    del old.stops, old.carriageway  # a pedestrian of a checkpoint written before the key
    restored = pickle.loads(pickle.dumps(old))
    assert restored.stops == "anywhere" and restored.may_stop()


def test_a_sweep_passes_them_to_its_runs_and_its_rules(tmp_path, monkeypatch, capsys) -> None:
    seen: list = []
    evaluate = experiment_runs.evaluate

    def recording(*args, **kwargs):
        seen.append(kwargs.get("env_config"))
        return evaluate(*args, **kwargs)

    monkeypatch.setattr(experiment_runs, "evaluate", recording)
    out = tmp_path / "sweep"
    argv = ["sweep", "--settings", "X", "--ped-noise", "0.1", "--seeds", "1", "--workers", "1"]
    assert main([*argv, "--eval-episodes", "10", "--out", str(out), "--env",
                 "pedestrian_stops=never"]) == 0  # fmt: skip
    assert seen == [NEVER]
    (result,) = out.glob("runs/*/result.json")
    assert json.loads(result.read_text())["train_options"]["env_options"] == NEVER
    assert read_run(result.parent).env_options == NEVER
    assert main([*argv, "--out", str(tmp_path / "bad"), "--env", "controlled=av"]) == 2
    assert "env_options must not set ['controlled']" in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()
    specs = make_specs(["1", "2"], [0.0], 1, options={"env_options": NEVER})
    assert all(dict(s.train_options)["env_options"] == NEVER for s in specs)
    assert len({s.run_id for s in specs}) == 2


# --- exploring_starts: a training-only environment key ---------------------------------------


def _av_starts(config: dict, seeds: range) -> list[tuple[float, float]]:
    env = CrosswalkEnv(config=config)
    starts = []
    for seed in seeds:
        env.reset(seed=seed)
        starts.append((env.av.speed, env.street.crossing_x - env.av.position[0]))
    return starts


def test_exploring_starts_put_slow_avs_near_the_line_and_leave_the_paper_start_alone() -> None:
    paper = _av_starts({}, range(200))
    assert _av_starts({"exploring_starts": 0.0}, range(200)) == paper  # no extra draw
    assert all(30 / 3.6 <= v <= 50 / 3.6 and d >= 1.0 * v for v, d in paper)
    exploring = _av_starts({"exploring_starts": 1.0}, range(200))
    speeds = [v for v, _ in exploring]
    assert min(speeds) >= 0 and max(speeds) <= 50 / 3.6
    assert sum(v < 30 / 3.6 for v in speeds) > 100  # U(0, 50) km/h: 60 % under 30
    # the AV's front never starts past the crossing line, even at a standstill
    assert min(d for _, d in exploring) >= CrosswalkEnv().av.LENGTH / 2
    uniform = _av_starts({"exploring_starts": 1.0, "exploring_positions": "uniform"}, range(400))
    distances = [d for _, d in uniform]
    assert min(distances) >= -10.0 and max(distances) <= 5 * 50 / 3.6  # goal .. farthest start
    assert sum(d < 0 for d in distances) > 20  # some start past the line, before their goal
    mixed = _av_starts({"exploring_starts": 0.25}, range(400))
    slow = sum(v < 30 / 3.6 for v, _ in mixed) / len(mixed)
    assert 0.08 < slow < 0.25  # about a quarter of the episodes explore, 60 % of those slow


def test_a_run_trained_with_exploring_starts_is_validated_and_evaluated_from_the_paper_start(
    tmp_path, monkeypatch
) -> None:
    seen = _capture_evaluations(monkeypatch)
    options = {"exploring_starts": 0.5, "pedestrian_stops": "never"}
    train_fleet(
        [FleetRun("2", 0.1, seed=2, out=tmp_path / "fleet")],
        episodes=8,
        eval_episodes=20,
        progress=False,
        validate_every=4,
        validation_episodes=10,
        env_options=options,
        **TINY,
    )
    assert seen == [NEVER] * 3  # the other keys stay; exploring_starts does not
    config = json.loads((tmp_path / "fleet" / "config.json").read_text())
    assert config["env_options"] == options and config["env_config"]["exploring_starts"] == 0.5
    run = read_run(tmp_path / "fleet")
    assert run.env_options == options and run.evaluation_options == NEVER
