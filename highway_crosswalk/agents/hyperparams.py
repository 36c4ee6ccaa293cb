"""Default hyperparameters of the level-2 agents, in one module that imports no torch.

Marked *paper* where the paper states the value; the others are the project's own (the paper
leaves them open; see docs/agents.md for how they were chosen). :class:`CrosswalkDQN`
(:mod:`highway_crosswalk.agents.dqn`) takes its argument defaults from here, and the ``train``
command shows them in its ``--help``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

LEARNING_RATE = 5e-4  # Adam step size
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
EXPLORATION_FINAL_EPS = 0.01  # epsilon floor

#: Every default by :class:`~highway_crosswalk.agents.dqn.CrosswalkDQN` argument name.
DEFAULTS: dict[str, object] = {
    "learning_rate": LEARNING_RATE,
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
    # None: the agent's own distribution (agents.exploration.RANDOM_ACTION_PROBABILITIES)
    "random_action_probabilities": None,
}


def resolve_hyperparams(overrides: Mapping[str, Any]) -> dict[str, Any]:
    """:data:`DEFAULTS` updated by ``overrides``, JSON-friendly (tuples as lists).

    :param overrides: by :class:`~highway_crosswalk.agents.dqn.CrosswalkDQN` argument name
        (e.g. ``gamma``).
    :raises ValueError: naming unknown names and the allowed ones.
    """
    unknown = sorted(set(overrides) - set(DEFAULTS))
    if unknown:
        raise ValueError(f"Unknown hyperparameter(s) {unknown}; allowed: {sorted(DEFAULTS)}.")
    resolved = {**DEFAULTS, **overrides}
    return {
        key: list(value) if isinstance(value, tuple) else value for key, value in resolved.items()
    }
