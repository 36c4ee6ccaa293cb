"""The learners' hyperparameter flags, shared by ``train`` and ``sweep``: one flag per
:class:`~highway_crosswalk.agents.dqn.CrosswalkDQN` argument, each defaulting to
:data:`highway_crosswalk.agents.hyperparams.DEFAULTS` (a flag left out is not passed on)."""

from __future__ import annotations

import argparse
from typing import Any

from highway_crosswalk.agents import hyperparams as hp

#: Hyperparameter flags: (flag, CrosswalkDQN argument, type, help).
_HYPERPARAMETER_FLAGS: tuple[tuple[str, str, Any, str], ...] = (
    ("--learning-rate", "learning_rate", float, "Adam step size"),
    (
        "--learning-rate-drop",
        "learning_rate_drop",
        "drop",
        "EPISODE,FACTOR: from that episode on the step size is the learning rate times FACTOR "
        "(a step decay; 'none': constant)",
    ),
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
        "zeta",
        "hold each random action n ~ Zeta(mu) decisions (epsilon-z-greedy; mu > 1; 'none': "
        "one decision each, the paper's epsilon-greedy)",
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


def _zeta(text: str) -> float | None:
    """argparse type of ``--exploration-zeta``: a number, or 'none' for no holding."""
    if text.strip().lower() == "none":
        return None
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number > 1 or 'none', got {text!r}") from None


def _drop(text: str) -> list[float] | None:
    """argparse type of ``--learning-rate-drop``: 'EPISODE,FACTOR', or 'none' for none."""
    if text.strip().lower() == "none":
        return None
    parts = text.split(",")
    try:
        if len(parts) == 2:
            return [int(parts[0]), float(parts[1])]
    except ValueError:
        pass
    raise argparse.ArgumentTypeError(
        f"expected EPISODE,FACTOR (e.g. 6000,0.1) or 'none', got {text!r}"
    )


def add_hyperparameters(parser: argparse.ArgumentParser) -> None:
    """The group of hyperparameter flags (``--gamma``, ``--n-steps``, ``--no-dueling``, ...)."""
    hyper = parser.add_argument_group(
        "hyperparameters", "CrosswalkDQN arguments for every learner (see docs/agents.md)"
    )
    for flag, name, kind, text in _HYPERPARAMETER_FLAGS:
        default = hp.DEFAULTS[name]
        shown = ",".join(str(v) for v in default) if isinstance(default, tuple) else default
        shown = "none" if default is None else shown
        hyper.add_argument(
            flag,
            dest=name,
            type={None: _layer_sizes, "zeta": _zeta, "drop": _drop}.get(kind, kind),
            default=argparse.SUPPRESS,
            help=f"{text} (default: {shown})",
        )
    for flag, name, text in _ABLATION_FLAGS:
        hyper.add_argument(
            flag, dest=name, action="store_false", default=argparse.SUPPRESS, help=text
        )


def hyperparameters_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """The hyperparameter overrides the command line gave (flags left out are absent), each
    checked by its meaning (:func:`~highway_crosswalk.agents.hyperparams.check_hyperparams`).

    :raises ValueError: naming the flag, e.g. ``--batch-size: batch_size must be an integer
        >= 1; got 0.``
    """
    flags = {name: flag for flag, name, _, _ in _HYPERPARAMETER_FLAGS}
    flags.update({name: flag for flag, name, _ in _ABLATION_FLAGS})
    given = {name: getattr(args, name) for name in flags if hasattr(args, name)}
    for name, value in given.items():
        try:
            hp.check_hyperparams({name: value})
        except ValueError as error:
            raise ValueError(f"{flags[name]}: {error}") from None
    try:  # the checks between values (with the defaults of the flags left out)
        hp.check_hyperparams({**hp.DEFAULTS, **given})
    except ValueError as error:
        raise ValueError(f"{' '.join(flags[name] for name in given)}: {error}") from None
    return given


__all__ = ["add_hyperparameters", "hyperparameters_from_args"]
