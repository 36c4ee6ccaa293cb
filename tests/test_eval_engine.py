"""The trainers' and the sweep's ``eval_engine``: their validations and final evaluations run
on the engine asked for, it is recorded, and a fleet checkpoint resumes only with it."""

from __future__ import annotations

import csv
import json
from typing import Any

import pytest
from fleet_helpers import TINY, checkpoint_after, setting2_fleet

import highway_crosswalk.training.common as training_common
from highway_crosswalk.cli.main import main
from highway_crosswalk.training.fleet import FleetRun, FleetTrainer
from highway_crosswalk.training.single import train


@pytest.fixture
def engines(monkeypatch) -> list[str]:
    """The engine of every evaluation the trainers run (validations and final ones)."""
    seen: list[str] = []
    real = training_common.evaluate

    def recording(*args: Any, **kwargs: Any) -> Any:
        seen.append(kwargs.get("engine", "reference"))
        return real(*args, **kwargs)

    monkeypatch.setattr(training_common, "evaluate", recording)
    return seen


@pytest.mark.parametrize("engine", ["reference", "vector"])
def test_a_fleet_validates_and_evaluates_on_its_eval_engine(tmp_path, engines, engine) -> None:
    runs = [
        FleetRun("1", 0.1, seed=0, out=tmp_path / "f1"),
        FleetRun("2", 0.2, out=tmp_path / "f2"),
    ]
    FleetTrainer(
        runs,
        episodes=4,
        eval_episodes=30,
        progress=False,
        select="best",
        validate_every=2,
        validation_episodes=10,
        eval_engine=engine,
        **TINY,
    ).train()
    assert len(engines) == 2 * 2 + 2 and set(engines) == {engine}  # two validations each
    for run in ("f1", "f2"):
        assert json.loads((tmp_path / run / "config.json").read_text())["eval_engine"] == engine
        assert json.loads((tmp_path / run / "eval.json").read_text())["engine"] == engine


def test_train_validates_and_evaluates_on_its_eval_engine(tmp_path, engines) -> None:
    options = dict(episodes=4, out=tmp_path / "run", progress=False, tensorboard=False,
                   eval_episodes=30, select="best", validate_every=2, validation_episodes=10,
                   **TINY)  # fmt: skip
    stopped = train("1", 0.1, eval_engine="vector", callback=lambda done, _: done < 3, **options)
    assert not stopped.finished
    with pytest.raises(ValueError, match="different fleet.*eval_engine"):
        train("1", 0.1, resume=True, **options)  # (the reference engine)
    assert train("1", 0.1, eval_engine="vector", resume=True, **options).finished
    assert engines == ["vector"] * 3  # two validations, the final evaluation
    assert json.loads((tmp_path / "run" / "eval.json").read_text())["engine"] == "vector"
    with pytest.raises(ValueError, match="eval_engine"):
        train("1", 0.1, out=tmp_path / "other", eval_engine="fast", tensorboard=False)


def test_a_fleet_checkpoint_resumes_only_with_its_eval_engine(tmp_path) -> None:
    checkpoint_after(setting2_fleet(tmp_path), 2)
    with pytest.raises(ValueError, match="different fleet.*eval_engine"):
        setting2_fleet(tmp_path, resume=True, eval_engine="vector").train()
    (result,) = setting2_fleet(tmp_path, resume=True, eval_engine="reference").train()
    assert result.finished


def test_sweep_eval_engine_reaches_every_run_and_names_them(tmp_path, capsys) -> None:
    out = tmp_path / "sweep"
    argv = ["sweep", "--settings", "X", "--ped-noise", "0.2", "--seeds", "1"]
    argv += ["--eval-episodes", "40", "--out", str(out), "--eval-engine", "vector"]
    assert main(argv) == 0
    with open(out / "results.csv", newline="", encoding="utf-8") as handle:
        (row,) = list(csv.DictReader(handle))
    assert row["options"] == "eval_engine=vector"
    (run,) = (out / "runs").iterdir()
    assert json.loads((run / "result.json").read_text())["metrics"]["engine"] == "vector"
