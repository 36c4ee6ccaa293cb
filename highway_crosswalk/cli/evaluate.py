"""``highway-crosswalk evaluate``: the paper's metrics of one setting, as a table or JSON."""

from __future__ import annotations

import argparse
import json
from typing import Any

from highway_crosswalk.agents.pretrained import pretrained_path
from highway_crosswalk.cli.common import (
    UsageError,
    input_errors,
    non_negative_float,
    non_negative_int,
    positive_int,
    setting_name,
)
from highway_crosswalk.common.rundir import read_run
from highway_crosswalk.envs.settings import PAPER_AV_NOISE, PAPER_EVAL_EPISODES, SETTINGS
from highway_crosswalk.evaluation.evaluator import EvaluationResult, evaluate

#: The rows of the readable evaluation table: (result key, label, unit).
_TABLE_ROWS = (
    ("episodes", "episodes", ""),
    ("collisions", "collisions", ""),
    ("collision_rate", "collision_rate", ""),
    ("timeout_rate", "timeout_rate", ""),
    ("av_duration_mean", "av_duration_mean", "s"),
    ("ped_duration_mean", "ped_duration_mean", "s"),
)


def _format_value(value: Any, unit: str = "") -> str:
    if value is None:
        return "n/a (no agent arrived)"
    if isinstance(value, float):
        text = f"{value:.4f}"
    else:
        text = str(value)
    return f"{text} {unit}".rstrip()


def format_result_table(result: EvaluationResult) -> str:
    """A readable table of one evaluation: the run's parameters, then the paper's metrics.

    :param result: what :func:`~highway_crosswalk.evaluation.evaluator.evaluate` returned.
    """
    data = result.to_dict()
    header = (
        f"setting {result.setting}  alpha_ped={result.ped_noise:g}  alpha_AV={result.av_noise:g}  "
        f"eta={result.collision_margin:g} m  seed={result.seed}"
    )
    width = max(len(label) for _, label, _ in _TABLE_ROWS)
    lines = [header, "-" * len(header)]
    for key, label, unit in _TABLE_ROWS:
        lines.append(f"{label:<{width}}  {_format_value(data[key], unit)}")
    lines.append(f"{'episodes/s':<{width}}  {result.episodes_per_second:.0f}")
    return "\n".join(lines)


def add(subparsers: argparse._SubParsersAction) -> None:
    """Register ``highway-crosswalk evaluate``."""
    parser = subparsers.add_parser(
        "evaluate",
        help="evaluate a setting (1, 2 or X): collision rate, timeout rate, times to goal",
        description=(
            "Simulate episodes of the crosswalk scenario until both agents are done (or a "
            "collision, or the timeout) with the evaluation margin eta = 0.5 m, and report "
            "episodes, collisions, collision_rate, timeout_rate, av_duration_mean and "
            "ped_duration_mean (seconds, over the episodes where that agent arrived)."
        ),
    )
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument(
        "--setting",
        type=setting_name,
        choices=list(SETTINGS),
        help="1: DQN AV vs rule pedestrian; 2: DQN AV vs DQN pedestrian; X: both rules",
    )
    source.add_argument(
        "--pretrained",
        metavar="NAME",
        help="a pretrained agent shipped with the package (its setting and models), "
        "e.g. setting-1_ped-0.0; see highway_crosswalk.agents.pretrained.list_pretrained()",
    )
    parser.add_argument(
        "--ped-noise",
        type=non_negative_float,
        metavar="ALPHA",
        help="alpha_ped: the pedestrian's observation noise (>= 0; required with "
        "--setting; default with --pretrained: the noise it was trained at)",
    )
    parser.add_argument(
        "--av-noise",
        type=non_negative_float,
        default=PAPER_AV_NOISE,
        metavar="ALPHA",
        help="alpha_AV: the AV's observation noise (default: %(default)s)",
    )
    parser.add_argument(
        "--episodes",
        type=positive_int,
        default=PAPER_EVAL_EPISODES,
        help="number of episodes (default: %(default)s)",
    )
    parser.add_argument(
        "--seed",
        type=non_negative_int,
        default=0,
        help="seed of the run; episode i gets its own seed from (seed, i) (default: 0)",
    )
    parser.add_argument(
        "--av-model", metavar="PATH", help="trained AV model (required for settings 1 and 2)"
    )
    parser.add_argument(
        "--ped-model", metavar="PATH", help="trained pedestrian model (required for setting 2)"
    )
    parser.add_argument(
        "--json",
        action="store_true",
        help="print the metrics as one JSON object on the last line of stdout",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the command for parsed ``args``; returns the exit code."""
    with input_errors():
        setting, av_model, ped_model, ped_noise = (
            args.setting,
            args.av_model,
            args.ped_model,
            args.ped_noise,
        )
        if args.pretrained is not None:
            if av_model is not None or ped_model is not None:
                raise UsageError(
                    "--av-model and --ped-model go with --setting; "
                    "--pretrained brings its own models"
                )
            info = read_run(pretrained_path(args.pretrained))
            setting, av_model, ped_model = info.setting, info.av_model, info.ped_model
            ped_noise = info.ped_noise if ped_noise is None else ped_noise
        elif ped_noise is None:
            raise UsageError("--ped-noise is required with --setting")
        result = evaluate(
            setting,
            ped_noise=ped_noise,
            av_noise=args.av_noise,
            episodes=args.episodes,
            seed=args.seed,
            av_model=av_model,
            ped_model=ped_model,
            progress=True,
        )
    if args.json:
        print(json.dumps(result.to_dict(), allow_nan=False))
    else:
        print(format_result_table(result))
    return 0
