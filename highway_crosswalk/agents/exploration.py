"""Exploration of the level-2 agents: an episode-counted epsilon schedule and biased random actions.

The paper counts exploration in episodes: the first 250 episodes act fully at random, then
epsilon decays exponentially until episode 800, where it reaches its floor and stays.

Random actions are not uniform for the AV: a uniformly random AV brakes on half its actions
(expected acceleration -2.57 m/s^2) and comes to a standstill within a few seconds, so it never
explores passing the crosswalk. :data:`AV_RANDOM_ACTION_PROBABILITIES` puts 60 % of the mass on
the two acceleration actions and keeps the expected acceleration slightly positive
(+0.14 m/s^2). The pedestrian's random actions are uniform over {wait, walk}: the paper asks for
a bias only for the AV, and a uniform pedestrian still crosses within the 15 s timeout on most
episodes (it walks half the time, about 11 s for the widest street at the slowest pace).

Random actions are also *held* (``exploration_zeta``, 2 by default; None turns it off):
epsilon-z-greedy (Dabney, Ostrovski and Barreto, "Temporally-Extended epsilon-Greedy
Exploration", ICLR 2021) keeps a random action for n ~ Zeta(mu) decisions, with no coin flip
in between, instead of one decision. At 10 decisions per second one random step moves a
standing AV by at most 0.3 m/s and the greedy policy brakes it back; a held acceleration takes
it away from the standstill, so that the learner sees what driving on from there is worth
(:class:`HeldRandomAction`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from highway_crosswalk.agents import hyperparams as hp
from highway_crosswalk.envs.actions import AV_ACCELERATIONS

#: Probability of each AV action in a random (exploration) step, by index of
#: :class:`~highway_crosswalk.envs.actions.AVAction` (-9.8, -5.8, -3.8, 0, 1, 3 m/s^2).
AV_RANDOM_ACTION_PROBABILITIES = (0.05, 0.05, 0.10, 0.20, 0.25, 0.35)
#: Probability of each pedestrian action (wait, walk) in a random step: uniform.
PEDESTRIAN_RANDOM_ACTION_PROBABILITIES = (0.5, 0.5)

#: Random-action distributions by agent name.
RANDOM_ACTION_PROBABILITIES: dict[str, tuple[float, ...]] = {
    "av": AV_RANDOM_ACTION_PROBABILITIES,
    "pedestrian": PEDESTRIAN_RANDOM_ACTION_PROBABILITIES,
}


def expected_random_acceleration(
    probabilities: tuple[float, ...] = AV_RANDOM_ACTION_PROBABILITIES,
) -> float:
    """Expected acceleration [m/s^2] of a random AV action under ``probabilities``
    (default: :data:`AV_RANDOM_ACTION_PROBABILITIES`, which gives +0.14 m/s^2)."""
    p = check_probabilities(probabilities, len(AV_ACCELERATIONS))
    return float(np.dot(p, AV_ACCELERATIONS))


def check_probabilities(probabilities: tuple[float, ...] | np.ndarray | None, n: int) -> np.ndarray:
    """``probabilities`` as a float64 array of length ``n`` summing to 1, or ValueError.

    :param probabilities: one non-negative probability per action, or None for uniform.
    :param n: the number of actions.
    """
    if probabilities is None:
        return np.full(n, 1.0 / n)
    p = np.asarray(probabilities, dtype=np.float64)
    if p.shape != (n,) or np.any(p < 0) or not math.isclose(float(p.sum()), 1.0, abs_tol=1e-9):
        raise ValueError(
            f"random_action_probabilities must be {n} non-negative numbers summing to 1 "
            f"(one per action); got {probabilities!r}."
        )
    return p


#: The longest a random action is held [decisions]: 10 s, two thirds of the 15 s timeout.
MAX_HELD_DECISIONS = 100


@dataclass
class HeldRandomAction:
    """A learner's random action being held (epsilon-z-greedy), and for how long.

    The learner's :meth:`decide` is the whole epsilon-greedy step with holding: while a held
    action has decisions left in the same episode it is repeated without drawing anything;
    otherwise one coin flip, and on exploring one random action and one hold length
    n = min(Zeta(zeta), :data:`MAX_HELD_DECISIONS`) (this decision and n - 1 more), all from
    the learner's own generator, in that order. :class:`~highway_crosswalk.agents.dqn.
    CrosswalkDQN` and the fleet's learners both decide through it, so that their draws agree.

    :param zeta: mu of the Zeta distribution (> 1; 2 in the paper that proposed it).
    """

    zeta: float
    action: int = 0
    left: int = 0
    """Decisions the held action still covers."""
    episode: int = -1
    """The episode it was drawn in: a new episode ends the hold."""

    def decide(
        self,
        rng: np.random.Generator,
        epsilon: float,
        episode: int,
        random_action: Callable[[], int],
    ) -> int | None:
        """The held or a newly drawn random action, or None where the greedy action is due.

        :param rng: the learner's exploration generator.
        :param epsilon: this episode's epsilon.
        :param episode: the learner's finished episodes (the current episode's index).
        :param random_action: draws one random action from ``rng``.
        """
        if self.left > 0 and self.episode == episode:
            self.left -= 1
            return self.action
        if rng.random() >= epsilon:
            self.left = 0
            return None
        self.action = int(random_action())
        self.left = int(min(rng.zipf(self.zeta), MAX_HELD_DECISIONS)) - 1
        self.episode = episode
        return self.action


@dataclass(frozen=True)
class EpisodeEpsilonSchedule:
    """epsilon as a function of the number of finished episodes.

    epsilon = 1 for episodes < ``random_episodes``; then
    epsilon = floor ** ((e - random_episodes) / (decay_end - random_episodes)), an exponential
    decay from 1 that reaches ``floor`` exactly at ``decay_end``; ``floor`` afterwards.

    :param random_episodes: episodes acting fully at random (paper: 250).
    :param decay_end: episode at which epsilon reaches its floor (paper: 800).
    :param floor: the final epsilon (the paper leaves it open; project default 0.01).
    """

    random_episodes: int = hp.RANDOM_EPISODES
    decay_end: int = hp.EPSILON_DECAY_END
    floor: float = hp.EXPLORATION_FINAL_EPS

    def __post_init__(self) -> None:
        if not 0.0 < self.floor <= 1.0:
            raise ValueError(f"epsilon floor must be in (0, 1]; got {self.floor!r}.")
        if not 0 <= self.random_episodes <= self.decay_end:
            raise ValueError(
                "epsilon schedule needs 0 <= random_episodes <= decay_end; got "
                f"random_episodes={self.random_episodes!r}, decay_end={self.decay_end!r}."
            )

    def __call__(self, episode: int) -> float:
        """epsilon for the episode with index ``episode`` (0 = the first episode)."""
        if episode < self.random_episodes:
            return 1.0
        if episode >= self.decay_end:
            return float(self.floor)
        fraction = (episode - self.random_episodes) / (self.decay_end - self.random_episodes)
        return float(self.floor**fraction)
