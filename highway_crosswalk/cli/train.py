"""``highway-crosswalk train``: the level-2 agents of setting 1 or 2, one SB3 run.

torch and stable-baselines3 are imported only when the command runs.
"""

from __future__ import annotations

import argparse
import json
import sys

from highway_crosswalk.cli.common import (
    add_av_noise,
    add_env_options,
    add_eval_engine,
    add_selection,
    add_turns,
    engine_options,
    env_options_from_args,
    input_errors,
    non_negative_float,
    non_negative_int,
    positive_int,
    selection_options,
)
from highway_crosswalk.cli.hyperparameters import add_hyperparameters, hyperparameters_from_args
from highway_crosswalk.common.checks import argparse_type, check_int
from highway_crosswalk.envs.settings import (
    PAPER_EVAL_EPISODES,
    PAPER_TRAIN_EPISODES,
)
from highway_crosswalk.training.common import DEFAULT_CHECKPOINT_EVERY


def add(subparsers: argparse._SubParsersAction) -> None:
    """Register ``highway-crosswalk train``.

    :param subparsers: the ``add_subparsers()`` object of the ``highway-crosswalk`` parser.
    """
    parser = subparsers.add_parser(
        "train",
        help="train the level-2 (DQN) agents of setting 1 or 2",
        description=(
            "Train the DQN agent(s) of setting 1 (the AV learns against the rule pedestrian) or "
            "2 (the AV and the pedestrian learn together) with the training margin eta = 1.5 m, "
            "then evaluate with eta = 0.5 m. Writes into OUT: av.zip (and pedestrian.zip), "
            "config.json, a CSV log per agent, TensorBoard logs, checkpoints, eval.json."
        ),
    )
    parser.add_argument(
        "--setting",
        required=True,
        choices=["1", "2"],
        help="1: DQN AV vs rule pedestrian; 2: DQN AV and DQN pedestrian",
    )
    parser.add_argument(
        "--ped-noise",
        required=True,
        type=non_negative_float,
        metavar="ALPHA",
        help="alpha_ped: the pedestrian's observation noise, in training and evaluation",
    )
    add_av_noise(parser)
    parser.add_argument("--seed", required=True, type=non_negative_int, help="seed of the run")
    parser.add_argument(
        "--episodes",
        type=positive_int,
        default=PAPER_TRAIN_EPISODES,
        help="training episodes (default: %(default)s, the paper's)",
    )
    parser.add_argument("--out", required=True, metavar="RUN", help="the run directory")
    group = parser.add_mutually_exclusive_group()
    group.add_argument(
        "--resume", action="store_true", help="continue the run in OUT from its last checkpoint"
    )
    group.add_argument("--overwrite", action="store_true", help="replace a run in OUT")
    parser.add_argument(
        "--checkpoint-every",
        type=positive_int,
        default=DEFAULT_CHECKPOINT_EVERY,
        metavar="EPISODES",
        help="episodes between checkpoints (default: %(default)s)",
    )
    parser.add_argument(
        "--eval-episodes",
        type=argparse_type(check_int, int),
        default=PAPER_EVAL_EPISODES,
        help="episodes of the final evaluation, 0 skips it (default: %(default)s)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--no-tensorboard", action="store_true", help="no TensorBoard logs")
    add_selection(parser)
    add_turns(parser)
    add_env_options(parser)
    add_eval_engine(parser)
    add_hyperparameters(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Train for parsed ``args``; prints where the run went and its evaluation."""
    from highway_crosswalk.common.extras import require
    from highway_crosswalk.common.locks import DirectoryInUse
    from highway_crosswalk.training.sb3 import train

    if not args.no_tensorboard:
        require("tensorboard", "tensorboard", "TensorBoard logs", "or pass --no-tensorboard")
    try:
        with input_errors((ValueError, FileNotFoundError, DirectoryInUse)):
            result = train(
                args.setting,
                ped_noise=args.ped_noise,
                av_noise=args.av_noise,
                seed=args.seed,
                episodes=args.episodes,
                out=args.out,
                resume=args.resume,
                overwrite=args.overwrite,
                progress=not args.no_progress,
                checkpoint_every=args.checkpoint_every,
                eval_episodes=args.eval_episodes,
                tensorboard=not args.no_tensorboard,
                **selection_options(args),
                **engine_options(args),
                **({"turns": args.turns} if args.turns else {}),
                env_options=env_options_from_args(args),
                **hyperparameters_from_args(args),
            )
    except KeyboardInterrupt:  # train() checkpointed the episode it was in
        print(
            "highway-crosswalk train: interrupted: checkpointed after the last finished "
            "episode; the same command with --resume continues it",
            file=sys.stderr,
        )
        return 130
    models = ", ".join(str(path) for path in result.models.values())
    print(f"Trained setting {args.setting} for {result.episodes} episodes: {models}")
    if result.evaluation is not None:
        print(json.dumps(result.evaluation, allow_nan=False))
    return 0
