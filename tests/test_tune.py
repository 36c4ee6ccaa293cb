"""``tune``: the search space, the score, and studies that survive kills and share processes."""

from __future__ import annotations

import contextlib
import json
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import optuna
import pytest
from optuna.trial import TrialState

from highway_crosswalk.cli import main
from highway_crosswalk.experiments import study as study_module
from highway_crosswalk.experiments.search_space import (
    DEFAULT_SPACE,
    hyperparams_of,
    parse_space,
    relative_cost,
    score,
    space_json,
)
from highway_crosswalk.experiments.study import TuneConfig, load_study
from highway_crosswalk.experiments.tune import run_tune

#: A trial small enough for the test suite: one setting-1 run of 20 episodes.
TINY = [
    "--settings", "1", "--ped-noise", "0.1", "--seeds", "1", "--episodes", "20",
    "--eval-episodes", "10", "--validate-every", "10", "--validation-episodes", "5",
]  # fmt: skip


def tiny_config(**overrides: object) -> TuneConfig:
    fields: dict = dict(
        settings=("1",), ped_noises=(0.1,), seeds=(0,), episodes=20, eval_episodes=10,
        validate_every=10, validation_episodes=5,
    )  # fmt: skip
    return TuneConfig(**{**fields, **overrides})


def metrics(collision: float, timeout: float, time_to_goal: float | None) -> dict:
    return {"collision_rate": collision, "timeout_rate": timeout, "av_duration_mean": time_to_goal}


# ----------------------------------------------------------------- space and score


def test_default_space_round_trips_through_its_json_form() -> None:
    space, fixed = parse_space(space_json(DEFAULT_SPACE, {}))
    assert space == DEFAULT_SPACE and fixed == {}


def test_space_entries_are_typed_and_fixed_values_kept() -> None:
    space, fixed = parse_space(
        {
            "n_steps": {"low": 1, "high": 5},
            "gamma": {"low": 0.9, "high": 0.99},
            "learning_rate": {"low": 1e-4, "high": 1e-3, "log": True},
            "net_arch": {"choices": [[64, 64], "32x32x32"]},
            "huber_delta": 2.0,
        }
    )
    assert isinstance(space["n_steps"], optuna.distributions.IntDistribution)
    assert isinstance(space["gamma"], optuna.distributions.FloatDistribution)
    assert space["learning_rate"].log
    assert space["net_arch"].choices == ("64x64", "32x32x32")
    assert fixed == {"huber_delta": 2.0}
    assert hyperparams_of({"net_arch": "32x32x32"}) == {"net_arch": [32, 32, 32]}


@pytest.mark.parametrize(
    "space, words",
    [
        ({"gama": {"low": 0.9, "high": 0.99}}, "gama"),
        ({"gamma": {"low": 0.99}}, "'low' and 'high'"),
        ({"gamma": {"low": 0.99, "high": 0.9}}, "gamma"),
        ({"gamma": {"low": 0.9, "high": 0.99, "lg": True}}, "lg"),
        ({"net_arch": {"choices": ["big"]}}, "net_arch"),
        ({"gamma": 0.99}, "searches nothing"),
        ({"gamma": {"low": 0.9, "high": 1.5}}, r"gamma.*\(0, 1\]"),
        ({"batch_size": {"choices": [0, 64]}}, "batch_size must be an integer >= 1"),
        ({"n_steps": {"low": 1, "high": 3}, "tau": 0}, "tau"),
        ([1, 2], "JSON object"),
    ],
)
def test_bad_space_is_refused_naming_what_is_wrong(space: object, words: str) -> None:
    with pytest.raises(ValueError, match=words):
        parse_space(space)  # type: ignore[arg-type]


def test_score_counts_each_cells_worst_seed_and_failures_first() -> None:
    runs = [
        ("1", 0.1, metrics(0.0, 0.0, 4.5)),
        ("1", 0.1, metrics(0.02, 0.01, 5.0)),  # the cell's worst seed: 3 % failed
        ("2", 0.1, metrics(0.0, 0.01, 4.0)),  # the other cell: 1 %
    ]
    parts = score(runs)
    assert parts["failure"] == pytest.approx((3.0 + 1.0) / 2)
    assert parts["collision"] == pytest.approx((2.0 + 0.0) / 2)
    assert parts["time_to_goal"] == pytest.approx((5.0 + 4.0) / 2)
    # one failed episode in 1,000 (0.1 %) outweighs 10 s more to the goal
    slow = score([("1", 0.1, metrics(0.0, 0.0, 13.9))])["value"]
    failing = score([("1", 0.1, metrics(0.001, 0.0, 4.0))])["value"]
    assert slow < failing
    # an AV that never arrives counts the timeout as its time
    assert score([("1", 0.1, metrics(0.0, 1.0, None))])["time_to_goal"] == 15.0


def test_relative_cost_is_one_for_the_defaults_and_grows_with_the_network() -> None:
    assert relative_cost({}) == pytest.approx(1.0)
    assert relative_cost({"batch_size": 128}) == pytest.approx(2.0)
    assert relative_cost({"net_arch": "256x256"}) > 2.0 > relative_cost({"net_arch": [64, 64]})


def test_tune_config_is_checked() -> None:
    with pytest.raises(ValueError, match="settings 1 and 2"):
        TuneConfig(settings=("X",))
    with pytest.raises(ValueError, match="episodes"):
        TuneConfig(episodes=0)
    with pytest.raises(ValueError, match="select"):
        TuneConfig(select="median")
    with pytest.raises(ValueError, match="eval_engine"):
        TuneConfig(eval_engine="fast")
    with pytest.raises(ValueError, match="env_engine"):
        TuneConfig(env_engine="fast")


def test_a_tune_on_the_vector_engines_trains_and_validates_on_them(tmp_path: Path) -> None:
    out = tmp_path / "tune"
    argv = ["tune", "--out", str(out), "--trials", "1", "--batch", "1", *TINY]
    assert main([*argv, "--eval-engine", "vector", "--env-engine", "vector"]) == 0
    (config_path,) = out.rglob("config.json")
    config = json.loads(config_path.read_text())
    assert config["eval_engine"] == "vector" and config["fleet"]["env_engine"] == "vector"


# ----------------------------------------------------------------- studies


def test_tiny_tune_and_its_report(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "tune"
    code = main(["tune", "--out", str(out), "--trials", "3", "--batch", "2", *TINY])
    assert code == 0
    study = load_study("crosswalk", f"sqlite:///{out / 'tune.db'}")
    trials = study.get_trials()
    assert [t.state for t in trials] == [TrialState.COMPLETE] * 3
    for trial in trials:
        assert set(trial.intermediate_values) == {10, 20}  # a validation every 10 episodes
        summary = json.loads(
            (out / "trials" / f"trial-{trial.number:04d}" / "trial.json").read_text()
        )
        assert summary["score"]["value"] == pytest.approx(trial.value)
        run = Path(summary["runs"][0]["run_dir"])
        assert (run / "eval.json").is_file() and (run / "validation.csv").is_file()
        config = json.loads((run / "config.json").read_text())
        assert config["hyperparameters"]["gamma"] == pytest.approx(trial.params["gamma"])
    assert main(["tune", "report", "--out", str(out)]) == 0
    report = out / "report"
    for name in ("trials.csv", "best.json", "history.png", "intermediate.png", "importance.png"):
        assert (report / name).stat().st_size > 0, name
    best = json.loads((report / "best.json").read_text())
    assert best["value"] == pytest.approx(min(t.value for t in trials))
    assert "best: trial" in capsys.readouterr().out


def test_a_study_refuses_another_config(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "tune"
    run_tune(tiny_config(), trials=1, out=out, progress=False)
    code = main(
        ["tune", "--out", str(out), "--trials", "2", *TINY[:-2], "--validation-episodes", "6"]
    )
    assert code == 2
    assert "validation_episodes" in capsys.readouterr().err


def test_pruned_trials_stop_their_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    class PruneFromTen(optuna.pruners.BasePruner):
        def prune(self, study: optuna.Study, trial: optuna.trial.FrozenTrial) -> bool:
            return trial.number > 0 and max(trial.intermediate_values, default=0) >= 10

    monkeypatch.setattr(study_module, "make_pruner", lambda pruner, config: PruneFromTen())
    out = tmp_path / "tune"
    run_tune(tiny_config(episodes=30), trials=2, batch=2, out=out, progress=False)
    study = load_study("crosswalk", f"sqlite:///{out / 'tune.db'}")
    assert [t.state for t in study.get_trials()] == [TrialState.COMPLETE, TrialState.PRUNED]
    kept, pruned = (next((out / "trials" / f"trial-{n:04d}").glob("setting-*")) for n in (0, 1))
    assert json.loads((kept / "status.json").read_text())["episodes_done"] == 30
    status = json.loads((pruned / "status.json").read_text())
    assert status["episodes_done"] == 10 and not status["finished"] and status["stopped"]
    assert not (pruned / "eval.json").exists()


@pytest.mark.slow
def test_two_worker_processes_share_the_study(tmp_path: Path) -> None:
    outcome = run_tune(tiny_config(), trials=2, batch=1, workers=2, out=tmp_path, progress=False)
    assert sorted(outcome.finished_here) == [0, 1] and outcome.trials == 2
    assert outcome.best is not None and outcome.best["number"] in (0, 1)


def test_a_worker_pool_passes_on_errors_and_interrupts(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from highway_crosswalk.experiments import backends

    def failing_pool(calls, workers, ended) -> bool:
        assert [arguments[1] for _, arguments in calls] == [1, 2]  # fleet bars below the trials'
        ended(0, [], KeyboardInterrupt())
        ended(1, [], RuntimeError("worker 2 broke"))
        return False

    monkeypatch.setattr(backends, "on_pool", failing_pool)
    with pytest.raises(RuntimeError, match="worker 2 broke"):
        run_tune(tiny_config(), trials=1, workers=2, out=tmp_path, progress=False)
    monkeypatch.setattr(backends, "on_pool", lambda calls, workers, ended: True)
    with pytest.raises(KeyboardInterrupt):
        run_tune(tiny_config(), trials=1, workers=2, out=tmp_path, progress=False)


@pytest.fixture(autouse=True)
def _no_process_left(monkeypatch: pytest.MonkeyPatch):
    """Every tune process a test starts is killed when the test ends, failed or not."""
    started: list[subprocess.Popen] = []
    real = subprocess.Popen

    def popen(*args, **kwargs):
        process = real(*args, **kwargs)
        started.append(process)
        return process

    monkeypatch.setattr(subprocess, "Popen", popen)
    yield
    for process in started:
        if process.poll() is None:
            process.kill()
            process.wait()


def _tune_process(out: Path, trials: int, *extra: str) -> subprocess.Popen:
    command = [sys.executable, "-m", "highway_crosswalk.cli", "tune", "--out", str(out),
               "--trials", str(trials), "--batch", "1", *TINY, *extra]  # fmt: skip
    return subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def _completed(out: Path) -> int:
    """Completed trials, read straight from the SQLite file (an Optuna storage opened here
    could race the process creating the schema)."""
    try:
        with contextlib.closing(sqlite3.connect(out / "tune.db", timeout=30)) as db:
            return db.execute("SELECT COUNT(*) FROM trials WHERE state = 'COMPLETE'").fetchone()[0]
    except sqlite3.OperationalError:  # no file or no table yet
        return 0


@pytest.mark.slow
def test_a_killed_tune_continues_the_same_study(tmp_path: Path) -> None:
    out = tmp_path / "tune"
    longer = ["--episodes", "200", "--checkpoint-every", "0.2"]
    process = _tune_process(out, 3, *longer)
    deadline = time.time() + 120
    while time.time() < deadline and _completed(out) < 1:
        time.sleep(0.2)
    time.sleep(1.0)  # into the next trial's training, past a checkpoint
    process.send_signal(signal.SIGKILL)
    process.wait()
    assert list((out / "batches").glob("*.ckpt")), "the killed batch had a checkpoint"
    before = optuna.load_study(study_name="crosswalk", storage=f"sqlite:///{out / 'tune.db'}")
    done_before = {t.number: t.value for t in before.get_trials(states=(TrialState.COMPLETE,))}
    assert done_before and len(done_before) < 3
    again = _tune_process(out, 3, *longer)
    assert again.wait(timeout=300) == 0, again.stderr.read().decode() if again.stderr else ""
    study = optuna.load_study(study_name="crosswalk", storage=f"sqlite:///{out / 'tune.db'}")
    trials = study.get_trials()
    assert [t.state for t in trials] == [TrialState.COMPLETE] * 3  # the killed trial finished
    assert {n: t.value for n, t in enumerate(trials) if n in done_before} == done_before
    assert not list((out / "batches").glob("*.ckpt"))  # resumed, finished, deleted
    for log in (out / "trials").glob("trial-*/*/av_log.csv"):  # each episode logged once
        episodes = [line.split(",")[0] for line in log.read_text().splitlines()[1:]]
        assert episodes == [str(e) for e in range(200)], log


def test_a_resumed_batch_recalls_the_validations_made_before_its_checkpoint(
    tmp_path: Path,
) -> None:
    """A trial of two runs, one of which validated at episode 10 before the fleet was
    interrupted (its validation.csv): when the other validates at 10 after the resume, the
    trial gets its intermediate value at 10 from both."""
    from highway_crosswalk.common.rundir import RunDir
    from highway_crosswalk.experiments.study import open_study
    from highway_crosswalk.experiments.tune import _ask_batch, _Batch

    config = tiny_config(seeds=(0, 1))
    study = open_study("crosswalk", f"sqlite:///{tmp_path / 'tune.db'}", config)
    record, lock = _ask_batch(study, config, tmp_path, 1, seed=0)
    lock.release()
    batch = _Batch(study, config, tmp_path, record)
    number = record["trials"][0]["number"]
    assert batch.runs_of(number) == [0, 1]
    first, second = metrics(0.0, 0.2, 5.0), metrics(0.1, 0.0, 6.0)
    Path(batch.runs[0].out).mkdir(parents=True)
    RunDir(batch.runs[0].out).append_validation(10, first, best=True)
    batch._recall_validations()
    batch.on_validation(1, 10, second)
    trial = study.get_trials()[number]
    expected = score(
        [("1", 0.1, first), ("1", 0.1, second)], relative_cost(batch.hyperparams[number])
    )
    assert trial.intermediate_values == {10: pytest.approx(expected["value"])}


@pytest.mark.slow
def test_two_tune_processes_share_one_study(tmp_path: Path) -> None:
    out = tmp_path / "tune"
    processes = [_tune_process(out, 4) for _ in range(2)]
    for process in processes:
        assert process.wait(timeout=300) == 0, process.stderr.read().decode()
    study = optuna.load_study(study_name="crosswalk", storage=f"sqlite:///{out / 'tune.db'}")
    trials = study.get_trials()
    assert [t.number for t in trials] == [0, 1, 2, 3]
    assert all(t.state == TrialState.COMPLETE for t in trials)
    for trial in trials:  # each trial's runs trained once, in its own directory
        assert (out / "trials" / f"trial-{trial.number:04d}" / "trial.json").is_file()
    assert len({t.user_attrs["batch"] for t in trials}) == 4


def test_cli_tune_needs_out_and_prints_its_space(capsys: pytest.CaptureFixture) -> None:
    assert main(["tune", "--trials", "1"]) == 2
    assert "--out" in capsys.readouterr().err
    assert main(["tune", "--print-space"]) == 0
    assert json.loads(capsys.readouterr().out) == space_json(DEFAULT_SPACE, {})


def test_cli_tune_help_reads_by_topic(capsys: pytest.CaptureFixture) -> None:
    assert main(["tune", "--help"]) == 0
    text = capsys.readouterr().out
    topics = {
        "the study: where it lives and how many trials:": ["--out", "--storage", "--trials"],
        "each trial: what it trains and is scored on:": ["--settings", "--av-noise", "--select"],
        "the search: space, sampler and pruner:": ["--space", "--pruner", "--seed SEED"],
        "execution: how the fleets train:": ["--batch", "--device", "--env-engine"],
    }
    starts = [text.index(f"\n{title}\n") for title in topics]
    assert starts == sorted(starts)
    for start, end, flags in zip(starts, [*starts[1:], len(text)], topics.values(), strict=True):
        section = text[start:end]
        assert all(f"\n  {flag}" in section for flag in flags), (section, flags)


def test_cli_tune_report_names_a_missing_study(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    run_tune(tiny_config(), trials=1, out=tmp_path, progress=False)
    assert main(["tune", "report", "--out", str(tmp_path), "--study", "other"]) == 2
    assert "crosswalk" in capsys.readouterr().err


@pytest.fixture(autouse=True)
def _quiet_optuna() -> None:
    optuna.logging.set_verbosity(optuna.logging.WARNING)
