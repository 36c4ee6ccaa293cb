"""One agent kind's learners in a fleet: their stacked networks, replay buffers, exploration
and the order in which each joint step stores, counts and learns.

Exploration is per member: the episode-counted epsilon
(:class:`~highway_crosswalk.agents.exploration.EpisodeEpsilonSchedule`), the agent's
random-action distribution and, where ``exploration_zeta`` is set, the random action it holds
(:class:`~highway_crosswalk.agents.exploration.HeldRandomAction`), drawn from each member's
own generator with the same calls as :meth:`~highway_crosswalk.agents.dqn.CrosswalkDQN.predict`.
Each step follows the hand-driven :func:`~highway_crosswalk.training.sb3.run_episode` loop:
store the transition, count it, update the target network where due, then one gradient step
once past ``learning_starts``.
Nothing is shared between members: each has its own seeds, generators, counters and buffer.
"""

from __future__ import annotations

import bisect
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from highway_crosswalk.agents.dqn import CrosswalkDQN
from highway_crosswalk.agents.exploration import (
    RANDOM_ACTION_PROBABILITIES,
    EpisodeEpsilonSchedule,
    HeldRandomAction,
    check_probabilities,
)
from highway_crosswalk.agents.hyperparams import dropped_learning_rate
from highway_crosswalk.training.fleet.buffer import FleetReplayBuffer
from highway_crosswalk.training.fleet.networks import NETWORK_KEYS, StackedDQN


@dataclass
class Learners:
    """One agent kind's fleet: networks, buffers and per-member counters and generators.

    :param agent: 'av' or 'pedestrian'.
    :param net: the members' stacked networks.
    :param buffer: the members' replay buffers.
    :param seeds: each member's model seed.
    :param schedules: each member's episode-counted epsilon.
    :param random_p: the agent's random-action distribution.
    :param learning_starts: transitions each member stores before it learns [K].
    :param target_update_interval: each member's transitions between target updates [K].
    :param batch_size: transitions per gradient step.
    :param rngs: each member's exploration generator.
    :param num_timesteps: each member's stored transitions.
    :param episode_num: each member's finished episodes.
    :param n_updates: each member's gradient steps.
    :param losses: each member's losses in its current episode.
    :param held: each member's held random action (None: its random actions are not held).
    :param rate_drops: each member's (learning_rate, learning_rate_drop): the step size it
        starts with and its drop (None: constant).
    """

    agent: str
    net: StackedDQN
    buffer: FleetReplayBuffer
    seeds: list[int]
    schedules: list[EpisodeEpsilonSchedule]
    random_p: np.ndarray
    learning_starts: np.ndarray
    target_update_interval: np.ndarray
    batch_size: int
    rngs: list[np.random.Generator] = field(default_factory=list)
    num_timesteps: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    episode_num: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    n_updates: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    losses: list[list[float]] = field(default_factory=list)
    held: list[HeldRandomAction | None] = field(default_factory=list)
    rate_drops: list[tuple[float, list[Any] | None]] = field(default_factory=list)

    def epsilon(self, k: int) -> float:
        """Member ``k``'s epsilon in its current episode."""
        return self.schedules[k](int(self.episode_num[k]))

    def act(self, members: list[int], obs: np.ndarray) -> np.ndarray:
        """Epsilon-greedy actions of ``members`` for their observations ``obs`` [M, obs_dim],
        each drawn as :meth:`CrosswalkDQN.predict` draws them (coin flip, then a random
        action from ``random_p`` or the greedy one).

        :param members: member indices [M].
        :param obs: their observations [M, obs_dim].
        :returns: their actions [M].
        """
        out = np.zeros(len(members), dtype=np.int64)
        greedy_rows = []
        # Generator.choice(n, size=1, p=p) is cumsum, normalise, one random(), searchsorted
        # 'right': the same draw and the same action, without its per-call checks
        cdf = np.cumsum(self.random_p)
        cdf = (cdf / cdf[-1]).tolist()
        # a fleet from a checkpoint of before held actions holds none
        held = getattr(self, "held", None) or [None] * len(self.rngs)
        for row, k in enumerate(members):
            rng = self.rngs[k]
            if held[k] is not None:
                action = held[k].decide(
                    rng,
                    self.epsilon(k),
                    int(self.episode_num[k]),
                    lambda rng=rng: bisect.bisect_right(cdf, rng.random()),
                )
                if action is None:
                    greedy_rows.append(row)
                else:
                    out[row] = action
            elif rng.random() < self.epsilon(k):
                out[row] = bisect.bisect_right(cdf, rng.random())
            else:
                greedy_rows.append(row)
        if greedy_rows:
            full = np.zeros((self.net.members, obs.shape[1]), dtype=np.float32)
            chosen = [members[r] for r in greedy_rows]
            full[chosen] = obs[greedy_rows]
            out[greedy_rows] = self.net.greedy(full)[chosen]
        return out

    def step(
        self, members: list[int], *transition: np.ndarray, learns: np.ndarray | None = None
    ) -> None:
        """Store one transition per member, count it, update targets that are due and take
        one gradient step for each member past ``learning_starts`` (run_episode's order).

        :param members: member indices [M].
        :param transition: their transitions as :meth:`FleetReplayBuffer.add` takes them
            (observations, next observations, actions, rewards, dones, time-outs; [M] each).
        :param learns: which of them may take a gradient step [M] (default None: all); the
            others only store and count (a learner out of its turn).
        """
        if not members:
            return
        index = np.asarray(members, dtype=np.int64)
        may_learn = index if learns is None else index[np.asarray(learns, dtype=bool)]
        self.buffer.add(index, *transition)
        self.num_timesteps[index] += 1
        intervals = np.maximum(self.target_update_interval[index], 1)
        due = index[self.num_timesteps[index] % intervals == 0]
        self.net.update_target(due)
        past_start = self.num_timesteps[may_learn] > self.learning_starts[may_learn]
        learning = np.sort(may_learn[past_start])
        if len(learning):
            if any(drop is not None for _, drop in self.rate_drops):
                self._drop_learning_rates(learning)
            _, batch = self.buffer.sample(learning, self.batch_size)
            losses = self.net.update(learning, batch)
            self.n_updates[learning] += 1
            for k, loss in zip(learning, losses, strict=True):
                self.losses[k].append(float(loss))

    def _drop_learning_rates(self, learning: np.ndarray) -> None:
        """Each learning member's step size for its finished episodes, by its
        ``learning_rate_drop`` (the rule of CrosswalkDQN's ``_update_learning_rate``)."""
        for k in learning:
            rate, drop = self.rate_drops[k]
            if drop is not None:
                dropped = dropped_learning_rate(rate, drop, int(self.episode_num[k]))
                if dropped != self.net.learning_rates[k]:
                    self.net.learning_rates[k] = dropped
                    self.net._adam_calls.clear()  # the kept calls hold the members' rates

    def export_member(self, k: int, model: CrosswalkDQN) -> None:
        """Write member ``k`` into ``model`` (built by :func:`member_dqn` with its seed):
        weights, Adam state, counters and generator states; the replay buffer is not copied.

        :param k: the member.
        :param model: the model to write into.
        """
        self.net.export_member(k, model)
        model.num_timesteps = int(self.num_timesteps[k])
        model._n_calls = int(self.num_timesteps[k])
        model._episode_num = int(self.episode_num[k])
        model._n_updates = int(self.n_updates[k])
        model.exploration_rate = model.current_epsilon()
        model.exploration_rng.bit_generator.state = self.rngs[k].bit_generator.state
        rb_rng = model.replay_buffer.rng  # type: ignore[union-attr]
        rb_rng.bit_generator.state = self.buffer.rngs[k].bit_generator.state


def member_dqn(
    agent: str, seed: int, spaces: tuple[Any, Any], hyper: Mapping[str, Any]
) -> CrosswalkDQN:
    """A fresh :class:`CrosswalkDQN` of a member, as :func:`~highway_crosswalk.training.sb3.train`
    builds it.

    :param agent: 'av' or 'pedestrian'.
    :param seed: the member's model seed.
    :param spaces: (observation space, action space) of the learner.
    :param hyper: resolved hyperparameters.
    """
    return CrosswalkDQN(
        observation_space=spaces[0], action_space=spaces[1], agent=agent, seed=seed, **hyper
    )


#: Hyperparameters that shape a stack of learners (its tensors, buffers and exploration):
#: members that differ in one of them train in separate stacks. Every other hyperparameter
#: may differ from member to member.
STACK_KEYS = (
    *NETWORK_KEYS,
    "batch_size",
    "buffer_size",
    "n_steps",
    "combined_replay",
    "random_action_probabilities",
    "train_freq",
    "gradient_steps",
)


def stack_key(hyper: Mapping[str, Any]) -> tuple[Any, ...]:
    """What members must share to be one stack (:data:`STACK_KEYS`; a Huber delta only as
    "a number or None")."""
    return tuple(
        repr(hyper[key] is None) if key == "huber_delta" else repr(hyper[key]) for key in STACK_KEYS
    )


def build_learners(
    agent: str,
    seeds: Sequence[int],
    spaces: Sequence[tuple[Any, Any]],
    hypers: Sequence[Mapping[str, Any]],
    device: str,
    precision: str = "fp32",
) -> Learners:
    """The stack of one agent kind's learners, each member starting as the run trained alone
    would.

    :param agent: 'av' or 'pedestrian'.
    :param seeds: each member's model seed.
    :param spaces: each member's (observation space, action space); all of one shape.
    :param hypers: each member's resolved hyperparameters, equal in :data:`STACK_KEYS`.
    :param device: torch device of the networks.
    :param precision: the update products' precision (:class:`StackedDQN`'s).
    :raises ValueError: where the members differ in a key of :data:`STACK_KEYS`.
    """
    k = len(seeds)
    if len(hypers) != k or len({stack_key(h) for h in hypers}) != 1:
        raise ValueError(f"The members of one stack share {list(STACK_KEYS)}.")
    h = hypers[0]
    obs_space, act_space = spaces[0]
    n_actions = int(act_space.n)
    net = StackedDQN(k, int(np.prod(obs_space.shape)), n_actions, hypers, device, precision)
    member_seeds = [int(seed) for seed in seeds]
    for member, (seed, member_spaces, hyper) in enumerate(
        zip(member_seeds, spaces, hypers, strict=True)
    ):
        model = member_dqn(agent, seed, member_spaces, hyper)  # the initial weights of train()
        net.load_member(member, model)
        del model
    buffer = FleetReplayBuffer(
        k,
        int(h["buffer_size"]),
        net.obs_dim,
        int(h["n_steps"]),
        [float(hyper["gamma"]) for hyper in hypers],
        member_seeds,
        bool(h["combined_replay"]),
    )
    probabilities = h["random_action_probabilities"]
    random_p = check_probabilities(
        RANDOM_ACTION_PROBABILITIES[agent] if probabilities is None else tuple(probabilities),
        n_actions,
    )
    return Learners(
        agent=agent,
        net=net,
        buffer=buffer,
        seeds=member_seeds,
        schedules=[
            EpisodeEpsilonSchedule(
                int(hyper["random_episodes"]),
                int(hyper["epsilon_decay_end"]),
                float(hyper["exploration_final_eps"]),
            )
            for hyper in hypers
        ],
        random_p=random_p,
        learning_starts=np.array([int(hyper["learning_starts"]) for hyper in hypers]),
        target_update_interval=np.array([int(hyper["target_update_interval"]) for hyper in hypers]),
        batch_size=int(h["batch_size"]),
        rngs=[np.random.default_rng([s, 0]) for s in member_seeds],
        num_timesteps=np.zeros(k, dtype=np.int64),
        episode_num=np.zeros(k, dtype=np.int64),
        n_updates=np.zeros(k, dtype=np.int64),
        losses=[[] for _ in range(k)],
        held=[
            None
            if hyper["exploration_zeta"] is None
            else HeldRandomAction(hyper["exploration_zeta"])
            for hyper in hypers
        ],
        rate_drops=[
            (float(hyper["learning_rate"]), hyper.get("learning_rate_drop")) for hyper in hypers
        ],
    )


__all__ = ["STACK_KEYS", "Learners", "build_learners", "member_dqn", "stack_key"]
