"""``highway-crosswalk train``: the level-2 agents of setting 1 or 2, one SB3 run.

torch and stable-baselines3 are imported only when the command runs.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from highway_crosswalk.agents import hyperparams as hp
from highway_crosswalk.cli.common import (
    add_av_noise,
    add_selection,
    add_turns,
    input_errors,
    non_negative_float,
    non_negative_int,
    positive_int,
    selection_options,
)
from highway_crosswalk.common.checks import argparse_type, check_int
from highway_crosswalk.envs.settings import (
    PAPER_EVAL_EPISODES,
    PAPER_TRAIN_EPISODES,
)
from highway_crosswalk.training.common import DEFAULT_CHECKPOINT_EVERY

#: Hyperparameter flags: (flag, CrosswalkDQN argument, type, help).
_HYPERPARAMETER_FLAGS: tuple[tuple[str, str, Any, str], ...] = (
    ("--learning-rate", "learning_rate", float, "Adam step size"),
    ("--gamma", "gamma", float, "discount per 0.1 s step"),
    ("--batch-size", "batch_size", int, "minibatch size"),
    ("--buffer-size", "buffer_size", int, "replay capacity in transitions (paper: 50,000)"),
    ("--learning-starts", "learning_starts", int, "transitions before the first update"),
    (
        "--target-update-interval",
        "target_update_interval",
        int,
        "env steps between target-network copies",
    ),
    ("--tau", "tau", float, "target update coefficient (1: hard copy)"),
    ("--n-steps", "n_steps", int, "n of the n-step return (1 disables it)"),
    ("--net-arch", "net_arch", None, "hidden layer sizes, comma-separated"),
    ("--exploration-final-eps", "exploration_final_eps", float, "epsilon floor"),
    (
        "--exploration-zeta",
        "exploration_zeta",
        float,
        "hold each random action n ~ Zeta(mu) decisions (epsilon-z-greedy; mu > 1, e.g. 2)",
    ),
    (
        "--advantage-learning",
        "advantage_learning",
        float,
        "alpha in [0, 1) of advantage learning's TD target, which widens the action gap "
        "(0: the paper's target)",
    ),
    (
        "--random-episodes",
        "random_episodes",
        int,
        "fully random episodes at the start (paper: 250)",
    ),
    (
        "--epsilon-decay-end",
        "epsilon_decay_end",
        int,
        "episode where epsilon reaches its floor (paper: 800)",
    ),
    ("--max-grad-norm", "max_grad_norm", float, "gradient-norm clip (paper: 10)"),
    ("--huber-delta", "huber_delta", float, "Huber loss delta (paper: 1)"),
)
#: Switches that turn one of the paper's extensions off (ablations).
_ABLATION_FLAGS = (
    ("--no-double-q", "double_q", "plain DQN target (max over the target net)"),
    ("--no-dueling", "dueling", "plain Q-network head"),
    (
        "--no-combined-replay",
        "combined_replay",
        "uniform replay (the newest transition is not forced)",
    ),
)


def _layer_sizes(text: str) -> list[int]:
    """argparse type: comma-separated positive layer sizes, e.g. '128,128'."""
    try:
        sizes = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated integers, got {text!r}"
        ) from None
    if not sizes or any(size < 1 for size in sizes):
        raise argparse.ArgumentTypeError(
            f"expected comma-separated positive integers, got {text!r}"
        )
    return sizes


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

    hyper = parser.add_argument_group(
        "hyperparameters", "CrosswalkDQN arguments for every learner (see docs/agents.md)"
    )
    for flag, name, kind, text in _HYPERPARAMETER_FLAGS:
        default = hp.DEFAULTS[name]
        shown = ",".join(str(v) for v in default) if isinstance(default, tuple) else default
        hyper.add_argument(
            flag,
            dest=name,
            type=_layer_sizes if kind is None else kind,
            default=argparse.SUPPRESS,
            help=f"{text} (default: {shown})",
        )
    for flag, name, text in _ABLATION_FLAGS:
        hyper.add_argument(
            flag, dest=name, action="store_false", default=argparse.SUPPRESS, help=text
        )
    parser.set_defaults(func=run)


def hyperparameters_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """The hyperparameter overrides the command line gave (flags left out are absent)."""
    names = [name for _, name, _, _ in _HYPERPARAMETER_FLAGS] + [
        name for _, name, _ in _ABLATION_FLAGS
    ]
    return {name: getattr(args, name) for name in names if hasattr(args, name)}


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
                **({"turns": args.turns} if args.turns else {}),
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
