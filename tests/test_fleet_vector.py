"""The fleet's vector engine (``env_engine="vector"``): each setting's runs stepped as one
batch. On the same numbers it trains exactly as the reference engine (a highway-env env per
run), also across a checkpoint, with slots, and whatever fleet a run is in."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch as th
from fleet_helpers import TINY, assert_logs_match, read_log

from highway_crosswalk.agents import load_agent
from highway_crosswalk.envs.crosswalk_env import CrosswalkEnv
from highway_crosswalk.envs.random_streams import EpisodeStream, episode_keys
from highway_crosswalk.training.fleet import FleetRun, FleetTrainer, run_files, train_fleet

RUNS = (("f1", ("av",)), ("f2", ("av", "pedestrian")), ("f3", ("av",)))


class StreamedEnv(CrosswalkEnv):
    """The reference env drawing the vector engine's numbers: episode e after a reset with
    seed s from :class:`EpisodeStream` (key of s and e), laid out as a street's where
    ``draws`` says (the batch's ``StreetDraws``)."""

    draws: Any = None

    def reset(self, *, seed: int | None = None, options: Any = None) -> Any:
        if seed is not None:
            self._stream = (seed, 0)
        elif hasattr(self, "_stream"):
            self._stream = (self._stream[0], self._stream[1] + 1)
        else:  # highway-env's own reset in __init__
            return super().reset(options=options)
        keys = episode_keys(
            np.array([self._stream[0]], dtype=np.uint64), np.array([self._stream[1]])
        )
        self._np_random = EpisodeStream(keys[0], self.draws)
        return super().reset(options=options)


def _runs(root: Path) -> list[FleetRun]:
    return [
        FleetRun("1", 0.1, seed=0, out=root / "f1"),
        FleetRun("2", 0.2, seed=1, out=root / "f2"),
        FleetRun("1", 0.4, seed=2, out=root / "f3"),
    ]


def _assert_same_runs(ours: Path, theirs: Path, exact_weights: bool = True) -> None:
    for run, agents in RUNS:
        if not (ours / run).exists():
            continue
        for agent in agents:
            assert_logs_match(read_log(ours / run / f"{agent}_log.csv"),
                              read_log(theirs / run / f"{agent}_log.csv"))  # fmt: skip
            if exact_weights:
                a, b = (load_agent(d / run / f"{agent}.zip", agent) for d in (ours, theirs))
                for x, y in zip(a.policy.parameters(), b.policy.parameters(), strict=True):
                    assert th.equal(x, y)


def test_vector_engine_trains_as_the_reference_engine_on_the_same_numbers(
    tmp_path, monkeypatch
) -> None:
    options = dict(episodes=8, eval_episodes=0, progress=False, **TINY)
    train_fleet(_runs(tmp_path / "vector"), env_engine="vector", **options)
    real = run_files.make_training_env

    def streamed(*args: Any) -> CrosswalkEnv:
        return StreamedEnv(config=real(*args).config)

    monkeypatch.setattr(run_files, "make_training_env", streamed)
    train_fleet(_runs(tmp_path / "reference"), **options)
    _assert_same_runs(tmp_path / "vector", tmp_path / "reference")
    rows = read_log(tmp_path / "vector" / "f1" / "av_log.csv")
    assert len(rows) == 9  # header and 8 episodes


@pytest.mark.slow
def test_a_run_trains_alike_in_any_vector_fleet_and_with_slots(tmp_path) -> None:
    options = dict(episodes=6, eval_episodes=0, progress=False, env_engine="vector", **TINY)
    train_fleet(_runs(tmp_path / "all"), **options)
    train_fleet(_runs(tmp_path / "one")[2:], **options)  # f3 alone
    train_fleet(_runs(tmp_path / "slots"), slots=1, **options)
    _assert_same_runs(tmp_path / "one", tmp_path / "all")
    _assert_same_runs(tmp_path / "slots", tmp_path / "all")


@pytest.mark.slow
def test_a_vector_fleet_resumes_exactly_and_only_as_a_vector_fleet(tmp_path) -> None:
    options = dict(episodes=6, eval_episodes=0, progress=False, env_engine="vector", **TINY)
    train_fleet(_runs(tmp_path / "whole"), **options)
    checkpoint = tmp_path / "fleet.ckpt"
    cut = FleetTrainer(_runs(tmp_path / "cut"), checkpoint=checkpoint, **options)
    cut.open_runs()
    while sum(s.done for s in cut.runs) < 7:
        cut.step()
    for _ in range(5):  # mid-episode
        cut.step()
    assert any(not s.start_episode for s in cut.runs)
    cut.save_checkpoint(checkpoint)
    cut._close_logs()
    reference = {**options, "env_engine": "reference"}
    with pytest.raises(ValueError, match="different fleet.*env_engine"):
        FleetTrainer(
            _runs(tmp_path / "cut"), checkpoint=checkpoint, resume=True, **reference
        ).train()
    FleetTrainer(_runs(tmp_path / "cut"), checkpoint=checkpoint, resume=True, **options).train()
    _assert_same_runs(tmp_path / "cut", tmp_path / "whole")


def test_an_unknown_env_engine_is_refused(tmp_path) -> None:
    with pytest.raises(ValueError, match="env_engine"):
        FleetTrainer(_runs(tmp_path), env_engine="fast", progress=False)


def test_a_sweep_trains_its_fleets_on_the_vector_engine_when_asked(tmp_path) -> None:
    import json

    from highway_crosswalk.cli.main import build_parser
    from highway_crosswalk.experiments.specs import make_specs
    from highway_crosswalk.experiments.sweep import run_sweep

    options = {**TINY, "env_engine": "vector", "episodes": 3, "eval_episodes": 20}
    specs = make_specs(["1", "2"], [0.1], [0], options={**options, "select": "final"})
    outcome = run_sweep(specs, tmp_path, workers=1, progress=False)
    assert outcome.failed == [] and len(outcome.executed) == 2
    for spec in specs:
        config = json.loads((tmp_path / "runs" / spec.run_id / "config.json").read_text())
        assert config["fleet"]["env_engine"] == "vector"
    with pytest.raises(ValueError, match="env_engine"):
        make_specs(["1"], [0.1], [0], options={"env_engine": "fast"})
    args = build_parser().parse_args(["sweep", "--env-engine", "vector", "--out", "x"])
    assert args.env_engine == "vector"


def test_bf16_falls_back_to_fp32_with_a_notice_without_bfloat16_units(
    tmp_path, monkeypatch, caplog
) -> None:
    import highway_crosswalk.training.fleet.numerics as numerics

    monkeypatch.setattr(numerics, "has_bf16_units", lambda device: False)
    with caplog.at_level("WARNING"):
        trainer = FleetTrainer(_runs(tmp_path), precision="bf16", progress=False, **TINY)
    assert trainer.precision == "fp32"
    assert {fleet.net.precision for fleet in trainer.fleets.values()} == {"fp32"}
    assert "no bfloat16 units" in caplog.text
    monkeypatch.setattr(numerics, "has_bf16_units", lambda device: True)
    assert FleetTrainer(_runs(tmp_path), precision="bf16", progress=False).precision == "bf16"


def test_this_cpu_reports_its_bfloat16_units_as_its_flags_say() -> None:
    from highway_crosswalk.training.fleet.numerics import BF16_CPU_FLAGS, has_bf16_units

    try:
        cpuinfo = Path("/proc/cpuinfo").read_text(encoding="utf-8")
    except OSError:
        pytest.skip("no /proc/cpuinfo")
    assert has_bf16_units("cpu") == any(f" {flag}" in cpuinfo for flag in BF16_CPU_FLAGS)


def test_vector_engine_trains_as_the_reference_engine_on_a_street(tmp_path, monkeypatch) -> None:
    from highway_crosswalk.envs.batch_street import make_batch
    from highway_crosswalk.envs.street import street_scene

    street = street_scene("urban-v1")
    options = dict(episodes=6, eval_episodes=0, progress=False, env_options=street, **TINY)

    def runs(root: Path) -> list[FleetRun]:
        return [FleetRun("1", 0.1, seed=0, out=root / "f1")]

    train_fleet(runs(tmp_path / "vector"), env_engine="vector", **options)
    real = run_files.make_training_env

    class StreetStreamedEnv(StreamedEnv):
        """Its draws laid out as the street's (set below, from the training env's config)."""

    def streamed(*args: Any) -> CrosswalkEnv:
        config = real(*args).config
        StreetStreamedEnv.draws = make_batch(1, config).draws
        return StreetStreamedEnv(config=config)

    monkeypatch.setattr(run_files, "make_training_env", streamed)
    train_fleet(runs(tmp_path / "reference"), **options)
    vector, reference = (d / "f1" for d in (tmp_path / "vector", tmp_path / "reference"))
    assert_logs_match(read_log(vector / "av_log.csv"), read_log(reference / "av_log.csv"))
    a, b = (load_agent(d / "av.zip", "av") for d in (vector, reference))
    assert a.observation_space.shape == (4 + 3 * 8,)
    for x, y in zip(a.policy.parameters(), b.policy.parameters(), strict=True):
        assert th.equal(x, y)
