"""Default hyperparameters of the level-2 agents, in one module that imports no torch.

Marked *paper* where the paper states the value; the others are the project's own (the paper
leaves them open; see docs/agents.md for how they were chosen). :class:`CrosswalkDQN`
(:mod:`highway_crosswalk.agents.dqn`) takes its argument defaults from here, and the ``train``
command shows them in its ``--help``.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Mapping, Sequence
from typing import Any

LEARNING_RATE = 5e-4  # Adam step size
LEARNING_RATE_DROP = None  # (episode, factor): the step size times factor from then on
BUFFER_SIZE = 50_000  # [transitions] paper
LEARNING_STARTS = 1_000  # [transitions] collected before the first gradient step
BATCH_SIZE = 64  # [transitions] minibatch
TAU = 1.0  # target update coefficient: 1 = hard copy
GAMMA = 0.99  # discount per 0.1 s step
TRAIN_FREQ = 1  # [env steps] between updates, paper: every step
GRADIENT_STEPS = 1  # updates per update round, paper
TARGET_UPDATE_INTERVAL = 1_000  # [env steps] between target-network copies
MAX_GRAD_NORM = 10.0  # gradient-norm clip, paper
N_STEPS = 3  # n of the n-step return
DOUBLE_Q = True  # double-DQN target, paper
DUELING = True  # dueling head, paper
COMBINED_REPLAY = True  # newest transition in every batch, paper
HUBER_DELTA = 1.0  # Huber loss delta, paper
NET_ARCH = (128, 128)  # hidden layer sizes of the MLP
RANDOM_EPISODES = 250  # [episodes] fully random at the start, paper
EPSILON_DECAY_END = 800  # [episodes] epsilon reaches its floor here, paper
EXPLORATION_FINAL_EPS = 0.05  # epsilon floor (docs/agents.md, "Why runs fail")
EXPLORATION_ZETA = 2.0  # hold random actions n ~ Zeta(mu) decisions; None: one each, the paper's
ADVANTAGE_LEARNING = 0.0  # alpha of advantage learning's target; 0: the paper's DQN target

#: Every default by :class:`~highway_crosswalk.agents.dqn.CrosswalkDQN` argument name.
DEFAULTS: dict[str, object] = {
    "learning_rate": LEARNING_RATE,
    "learning_rate_drop": LEARNING_RATE_DROP,
    "buffer_size": BUFFER_SIZE,
    "learning_starts": LEARNING_STARTS,
    "batch_size": BATCH_SIZE,
    "tau": TAU,
    "gamma": GAMMA,
    "train_freq": TRAIN_FREQ,
    "gradient_steps": GRADIENT_STEPS,
    "target_update_interval": TARGET_UPDATE_INTERVAL,
    "max_grad_norm": MAX_GRAD_NORM,
    "n_steps": N_STEPS,
    "double_q": DOUBLE_Q,
    "dueling": DUELING,
    "combined_replay": COMBINED_REPLAY,
    "huber_delta": HUBER_DELTA,
    "net_arch": NET_ARCH,
    "random_episodes": RANDOM_EPISODES,
    "epsilon_decay_end": EPSILON_DECAY_END,
    "exploration_final_eps": EXPLORATION_FINAL_EPS,
    "exploration_zeta": EXPLORATION_ZETA,
    "advantage_learning": ADVANTAGE_LEARNING,
    # None: the agent's own distribution (agents.exploration.RANDOM_ACTION_PROBABILITIES)
    "random_action_probabilities": None,
}


#: Hyperparameters added after runs and checkpoints were written without them, with the value
#: such a record meant (their behaviour before they existed), not today's default.
ADDED_SINCE: dict[str, object] = {
    "exploration_zeta": None,
    "advantage_learning": 0.0,
    "learning_rate_drop": None,
}


def _is_int(value: Any) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _is_real(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)


def _interval(low: float, high: float, low_open: bool) -> Callable[[Any], bool]:
    return lambda v: _is_real(v) and (low < v if low_open else low <= v) and v <= high


def _int_at_least(low: int) -> Callable[[Any], bool]:
    return lambda v: _is_int(v) and v >= low


def _positive_real(value: Any) -> bool:
    return _is_real(value) and value > 0


def _layer_sizes(value: Any) -> bool:
    return (
        isinstance(value, (list, tuple))
        and len(value) > 0
        and all(_is_int(size) and size >= 1 for size in value)
    )


def _train_freq(value: Any) -> bool:  # SB3 also takes (n, "step" | "episode")
    if isinstance(value, (list, tuple)) and len(value) == 2:
        return _is_int(value[0]) and value[0] >= 1 and value[1] in ("step", "episode")
    return _is_int(value) and value >= 1


#: What each hyperparameter may be, by its meaning: (test, the words of the error).
RANGES: dict[str, tuple[Callable[[Any], bool], str]] = {
    # a schedule (a callable of the remaining progress) is SB3's other form of a rate
    "learning_rate": (
        lambda v: callable(v) or (_positive_real(v) and v <= 1),
        "a number in (0, 1] or a schedule",
    ),
    "learning_rate_drop": (
        lambda v: (
            v is None
            or (
                isinstance(v, (list, tuple))
                and len(v) == 2
                and _is_int(v[0])
                and v[0] >= 0
                and _interval(0.0, 1.0, low_open=True)(v[1])
            )
        ),
        "None or (episode, factor): an integer >= 0 and a number in (0, 1]",
    ),
    "buffer_size": (_int_at_least(1), "an integer >= 1"),
    "learning_starts": (_int_at_least(0), "an integer >= 0"),
    "batch_size": (_int_at_least(1), "an integer >= 1"),
    "tau": (_interval(0.0, 1.0, low_open=True), "a number in (0, 1]"),
    "gamma": (_interval(0.0, 1.0, low_open=True), "a number in (0, 1]"),
    "train_freq": (_train_freq, "an integer >= 1 or (n, 'step' | 'episode')"),
    "gradient_steps": (lambda v: _is_int(v) and (v >= 1 or v == -1), "an integer >= 1 or -1"),
    "target_update_interval": (_int_at_least(1), "an integer >= 1"),
    "max_grad_norm": (_positive_real, "a finite number > 0"),
    "n_steps": (_int_at_least(1), "an integer >= 1"),
    "double_q": (lambda v: isinstance(v, bool), "True or False"),
    "dueling": (lambda v: isinstance(v, bool), "True or False"),
    "combined_replay": (lambda v: isinstance(v, bool), "True or False"),
    "huber_delta": (lambda v: v is None or _positive_real(v), "a finite number > 0 or None"),
    "net_arch": (_layer_sizes, "a non-empty list of layer sizes >= 1"),
    "random_episodes": (_int_at_least(0), "an integer >= 0"),
    "epsilon_decay_end": (_int_at_least(0), "an integer >= 0"),
    "exploration_final_eps": (_interval(0.0, 1.0, low_open=False), "a number in [0, 1]"),
    "exploration_zeta": (
        lambda v: v is None or (_is_real(v) and v > 1),
        "None or a finite number > 1",
    ),
    "advantage_learning": (
        lambda v: _is_real(v) and 0.0 <= v < 1.0,
        "a number in [0, 1)",
    ),
    "random_action_probabilities": (
        lambda v: (
            v is None
            or (isinstance(v, (list, tuple)) and len(v) > 0 and all(_is_real(p) for p in v))
        ),
        "None or a list of probabilities",
    ),
}


def check_hyperparams(hyperparams: Mapping[str, Any]) -> None:
    """Check hyperparameters by their meaning (:data:`RANGES`): the one check the API, the
    command line and ``tune`` share.

    :param hyperparams: by :class:`~highway_crosswalk.agents.dqn.CrosswalkDQN` argument name,
        any subset.
    :raises ValueError: naming an unknown name (and the allowed ones), or the first value
        out of its range (and the range).
    """
    unknown = sorted(set(hyperparams) - set(DEFAULTS))
    if unknown:
        raise ValueError(f"Unknown hyperparameter(s) {unknown}; allowed: {sorted(DEFAULTS)}.")
    for name, value in hyperparams.items():
        test, words = RANGES[name]
        if not test(value):
            raise ValueError(f"{name} must be {words}; got {value!r}.")
    random, decay = hyperparams.get("random_episodes"), hyperparams.get("epsilon_decay_end")
    if random is not None and decay is not None and decay < random:
        raise ValueError(
            f"epsilon_decay_end ({decay}) must be >= random_episodes ({random}): epsilon "
            "decays after the random episodes."
        )


def dropped_learning_rate(
    learning_rate: float, drop: Sequence[float] | None, episodes: int
) -> float:
    """Adam's step size after ``episodes`` finished episodes: ``learning_rate``, times the
    factor of ``drop`` = (episode, factor) once ``episodes`` >= its episode (a step decay,
    counted in episodes as epsilon is; the one rule of both trainers).

    :param learning_rate: the constant step size (``learning_rate``).
    :param drop: ``learning_rate_drop``; None keeps the rate constant.
    :param episodes: the learner's finished episodes (the current episode's index).
    """
    if drop is None or episodes < drop[0]:
        return learning_rate
    return learning_rate * float(drop[1])


def resolve_hyperparams(overrides: Mapping[str, Any]) -> dict[str, Any]:
    """:data:`DEFAULTS` updated by ``overrides``, checked (:func:`check_hyperparams`) and
    JSON-friendly (tuples as lists, numpy scalars as Python numbers).

    :param overrides: by :class:`~highway_crosswalk.agents.dqn.CrosswalkDQN` argument name
        (e.g. ``gamma``).
    :raises ValueError: naming unknown names and the allowed ones, or a value out of range.
    """
    resolved = {**DEFAULTS, **overrides}
    check_hyperparams(resolved)
    return {key: plain(value) for key, value in resolved.items()}


def plain(value: Any) -> Any:
    """``value`` with numpy scalars as Python numbers and tuples as lists (SB3 saves a model's
    numpy scalars as pickles, which :func:`~highway_crosswalk.agents.load_agent` refuses)."""
    if isinstance(value, (list, tuple)):
        return [plain(item) for item in value]
    if isinstance(value, (bool, int, float)) or not isinstance(value, numbers.Real):
        return value
    return int(value) if isinstance(value, numbers.Integral) else float(value)
