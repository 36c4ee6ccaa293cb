"""The options table (training.options) drives everything: the flags of ``train`` and ``sweep``,
config.json, RunSpec's fields and the run id; ``--preset paper``."""

from __future__ import annotations

import argparse
import dataclasses
import json
from types import SimpleNamespace

import pytest
from fleet_helpers import TINY

from highway_crosswalk.cli import build_parser, main
from highway_crosswalk.experiments.specs import RunSpec, make_spec, make_specs
from highway_crosswalk.training.option_flags import add_flags, options_from_args
from highway_crosswalk.training.options import (
    OPTIONS,
    PRESETS,
    defaults,
    resolve_options,
    run_id,
)


def _command(name: str) -> argparse.ArgumentParser:
    """The parser of ``highway-crosswalk <name>``."""
    parser = build_parser()
    return parser._subparsers._group_actions[0].choices[name]  # type: ignore[union-attr]


def _flags(parser: argparse.ArgumentParser) -> dict[str, str]:
    """Each option string of ``parser`` and the dest it sets."""
    return {flag: action.dest for action in parser._actions for flag in action.option_strings}


@pytest.mark.parametrize("command", ["train", "sweep"])
def test_every_option_is_a_flag_of_train_and_sweep(command) -> None:
    flags = _flags(_command(command))
    for name, row in OPTIONS.items():
        assert flags.get(row.cli_flag) == name, (command, row.cli_flag)
        if row.parse is None:  # a boolean: --name and --no-name
            assert flags.get("--no-" + row.cli_flag[2:]) == name
    assert "--preset" in flags
    help_text = _command(command).format_help()
    assert all(row.cli_flag in help_text for row in OPTIONS.values())


def test_every_option_is_a_config_key_and_a_runspec_field(tmp_path) -> None:
    from highway_crosswalk.training.single import train

    out = tmp_path / "run"
    train("2", 0.1, out=out, episodes=1, eval_episodes=0, progress=False, tensorboard=False,
          select="final", **TINY)  # fmt: skip
    config = json.loads((out / "config.json").read_text())
    fields = {field.name for field in dataclasses.fields(RunSpec)}
    for name, row in OPTIONS.items():
        assert name in (config["hyperparameters"] if row.is_hyperparameter else config), name
        assert name in fields, name
    assert fields == {"setting", "ped_noise", "seed", *OPTIONS}  # no other field
    assert config["select"] == "final" and config["hyperparameters"]["batch_size"] == 16


def _sweep_specs(monkeypatch, *flags: str) -> list[RunSpec]:
    """The specs that ``highway-crosswalk sweep`` with ``flags`` asks run_sweep for."""
    from highway_crosswalk.cli import sweep as sweep_command

    asked: list[RunSpec] = []

    def run_sweep(specs, out, **kwargs):
        asked.extend(specs)
        return SimpleNamespace(executed=[], skipped=[], failed=[])

    monkeypatch.setattr(sweep_command, "run_sweep", run_sweep)
    argv = ["sweep", "--settings", "1", "2", "--ped-noise", "0.1", "--seeds", "2", "--out", "o"]
    assert main([*argv, *flags]) == 0
    return asked


def test_an_option_at_its_default_names_the_run_it_names_left_out(monkeypatch) -> None:
    every = defaults()
    plain = run_id("1", 0.1, 0.05, 3, {})
    assert plain == "setting-1_ped-0.10_av-0.05_seed-3"
    assert run_id("1", 0.1, 0.05, 3, every) == plain
    assert RunSpec("1", 0.1, 3).run_id == plain == RunSpec("1", 0.1, 3, **every).run_id
    assert make_spec("1", 0.1, 3, {"gamma": 0.99, "select": "validated-average"}).run_id == plain
    as_tuple = tuple(OPTIONS["net_arch"].default)  # (a tuple equals its list)
    assert run_id("1", 0.1, 0.05, 3, {"net_arch": as_tuple, "tau": 1}) == plain
    # another value of any option that names runs makes another run
    others = {
        "gamma": 0.9,
        "select": "final",
        "env_options": {"pedestrian_stops": "never"},
        "double_q": False,
        "exploration_zeta": None,
        "turns": 100,
    }
    ids = {run_id("1", 0.1, 0.05, 3, {name: value}) for name, value in others.items()}
    assert len(ids) == len(others) and plain not in ids
    assert all(i.startswith(plain + "_opt-") for i in ids)
    # options that change no trained weight (the run's length) leave the id alone
    assert run_id("1", 0.1, 0.05, 3, {"episodes": 10, "eval_episodes": 5}) == plain

    # through the sweep command: flags at their defaults ask for the runs without them
    left_out = [spec.run_id for spec in _sweep_specs(monkeypatch)]
    at_defaults = _sweep_specs(
        monkeypatch, "--select", "validated-average", "--gamma", "0.99", "--double-q",
        "--exploration-zeta", str(OPTIONS["exploration_zeta"].default),
        "--net-arch", ",".join(str(n) for n in OPTIONS["net_arch"].default),
        "--eval-engine", "reference",
    )  # fmt: skip
    assert [spec.run_id for spec in at_defaults] == left_out
    assert left_out[0] == "setting-1_ped-0.10_av-0.05_seed-0" and len(set(left_out)) == 4
    other = [spec.run_id for spec in _sweep_specs(monkeypatch, "--gamma", "0.9")]
    assert len(set(other)) == 4 and not set(other) & set(left_out)
    # --turns goes to setting 2 only, whose runs it names; setting 1's stay as they were
    turns = [spec.run_id for spec in _sweep_specs(monkeypatch, "--turns", "100")]
    assert turns[:2] == left_out[:2] and not set(turns[2:]) & set(left_out)


@pytest.mark.parametrize("command", ["train", "sweep"])
def test_the_paper_preset_and_a_flag_beside_it(command) -> None:
    parser = _command(command)
    required = {"train": ["--setting", "1", "--ped-noise", "0", "--seed", "0", "--out", "o"],
                "sweep": ["--out", "o"]}[command]  # fmt: skip
    paper = options_from_args(parser.parse_args([*required, "--preset", "paper"]))
    assert paper["select"] == "final"
    assert paper["exploration_zeta"] is None and paper["exploration_final_eps"] == 0.01
    assert paper == resolve_options(preset="paper") == {**defaults(), **PRESETS["paper"]}
    flags = ["--select", "best", "--preset", "paper", "--exploration-final-eps", "0.02"]
    beside = options_from_args(parser.parse_args([*required, *flags]))
    assert beside["select"] == "best" and beside["exploration_final_eps"] == 0.02
    assert beside["exploration_zeta"] is None  # the rest of the preset stays
    default = options_from_args(parser.parse_args(required))
    assert default == defaults() and default["select"] == "validated-average"


def test_the_paper_preset_names_the_runs_its_options_name() -> None:
    parser = argparse.ArgumentParser()
    add_flags(parser)
    paper = options_from_args(parser.parse_args(["--preset", "paper"]))
    (spec,) = make_specs(["1"], [0.1], [0], paper)
    assert spec.run_id == make_spec("1", 0.1, 0, PRESETS["paper"]).run_id
    assert spec.run_id.startswith(RunSpec("1", 0.1).run_id + "_opt-")
    with pytest.raises(SystemExit):
        parser.parse_args(["--preset", "no-such-preset"])
    with pytest.raises(ValueError, match="preset"):
        resolve_options(preset="no-such-preset")
