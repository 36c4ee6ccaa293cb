"""The pedestrians a setting-1 AV trains against with the ``opponents`` option: one member of
a training population per episode, instead of the TTC rule.

Which member an episode gets, and each draw of a stochastic member, are counter-based numbers
of the episode's key (:mod:`~highway_crosswalk.envs.random_streams`) on a stream of their own
(the key mixed with :data:`OPPONENT_STREAM`), so that the environment's own draws are those of
a run without opponents, a run trains the same in any fleet, and a resumed run needs no state
beyond its batch: the member is recomputed from the key at every step.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from highway_crosswalk.envs.random_streams import uniforms
from highway_crosswalk.envs.rules import StochasticPedestrian

#: Mixed into an episode's key for the opponent's draws (an arbitrary odd constant).
OPPONENT_STREAM = np.uint64(0xD1B54A32D192ED03)
#: Mixed into an episode's key for its alpha_ped under ``ped_noise_mix``.
NOISE_STREAM = np.uint64(0x8CB92BA72F3D8DD7)


def drawn_index(keys: np.ndarray, stream: np.uint64, count: int) -> np.ndarray:
    """One index in 0 .. count-1 per episode key, uniform, from draw 0 of ``stream``."""
    keys = np.asarray(keys, dtype=np.uint64)
    draws = uniforms(keys ^ stream, np.zeros(len(keys), dtype=np.uint64), 1)[:, 0]
    return np.minimum((draws * count).astype(np.int64), count - 1)


class OpponentPool:
    """The members of the training population ``name``, built for ``config``.

    :param name: a training population
        (:data:`~highway_crosswalk.evaluation.population.TRAINING_POPULATIONS`).
    :param config: the runs' training env configuration (observation scale, decision rate).
    """

    def __init__(self, name: str, config: Mapping[str, Any]) -> None:
        from highway_crosswalk.evaluation.population import population

        members = population(name)
        self.name = name
        self.names = [member.name for member in members]
        self.policies = [member.build(config, 0) for member in members]

    def members(self, keys: np.ndarray) -> np.ndarray:
        """The member index of each episode key (uniform over the members)."""
        return drawn_index(keys, OPPONENT_STREAM, len(self.policies))

    def actions(self, obs: np.ndarray, keys: np.ndarray, steps: np.ndarray) -> np.ndarray:
        """The pedestrians' actions for their (noisy, scaled) observations ``obs`` (n, 10), at
        step ``steps`` of the episodes ``keys``."""
        actions = np.zeros(len(obs), dtype=np.int64)
        chosen = self.members(keys)
        for index in np.unique(chosen).tolist():
            rows = chosen == index
            policy = self.policies[index]
            if isinstance(policy, StochasticPedestrian):
                # draw 0 picked the member; step t uses draw t + 1
                draws = uniforms(
                    np.asarray(keys[rows], dtype=np.uint64) ^ OPPONENT_STREAM,
                    np.asarray(steps[rows], dtype=np.uint64) + np.uint64(1),
                    1,
                )[:, 0]
                actions[rows] = policy.act_with(obs[rows] * policy.scale, draws)
            else:
                actions[rows] = np.asarray(policy.predict(obs[rows], deterministic=True)[0])
        return actions


__all__ = ["NOISE_STREAM", "OPPONENT_STREAM", "OpponentPool", "drawn_index"]
