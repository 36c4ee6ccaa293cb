"""The committed results still reproduce: a shipped pretrained agent, evaluated again as its run
evaluated it (its seed, episodes, engine and environment keys), gives its recorded eval.json."""

from __future__ import annotations

import json
import math

import pytest

from highway_crosswalk.agents.pretrained import pretrained_path
from highway_crosswalk.common.rundir import read_run
from highway_crosswalk.evaluation.evaluator import evaluate

#: The metrics compared, the counts exactly and the rates and means to float rounding.
_COUNTS = ("episodes", "collisions", "timeouts", "av_arrivals", "ped_arrivals")
_MEANS = ("collision_rate", "timeout_rate", "av_duration_mean", "ped_duration_mean")


def _reevaluated(name: str) -> tuple[dict, dict]:
    """(recorded eval.json, the same evaluation run again now) of a pretrained agent."""
    folder = pretrained_path(name)
    recorded = json.loads((folder / "eval.json").read_text(encoding="utf-8"))
    config = json.loads((folder / "config.json").read_text(encoding="utf-8"))
    run = read_run(folder)
    again = evaluate(
        run.setting.name,
        ped_noise=run.ped_noise,
        av_noise=run.av_noise,
        episodes=recorded["episodes"],
        seed=recorded["seed"],
        av_model=str(run.av_model),
        ped_model=None if run.ped_model is None else str(run.ped_model),
        progress=False,
        env_config=run.evaluation_options,
        engine=config.get("eval_engine", "reference"),
    ).to_dict()
    return recorded, again


def _assert_same(recorded: dict, again: dict) -> None:
    for key in _COUNTS:
        assert again[key] == recorded[key], key
    for key in _MEANS:
        if recorded[key] is None:
            assert again[key] is None, key
        else:
            assert math.isclose(again[key], recorded[key], rel_tol=1e-9, abs_tol=1e-12), key


def test_a_pretrained_setting_2_agent_reproduces_its_evaluation() -> None:
    """10,000 episodes on the vector engine (its runs' evaluation engine), a few seconds."""
    _assert_same(*_reevaluated("setting-2_ped-0.5"))


@pytest.mark.slow
@pytest.mark.parametrize("name", ["setting-1_ped-0.5", "setting-2_ped-0.1"])
def test_more_pretrained_agents_reproduce_their_evaluations(name: str) -> None:
    """Setting 1's on the reference engine (about 40 s) and another setting-2 level."""
    _assert_same(*_reevaluated(name))
