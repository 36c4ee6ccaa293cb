"""K combined n-step replay buffers in preallocated arrays, for the fleet trainer.

:class:`FleetReplayBuffer` holds the replay buffers of the K members of a fleet as arrays of
shape ``[K, capacity, ...]``. Member k's buffer is, transition for transition and sample for
sample, the :class:`~highway_crosswalk.agents.dqn.CombinedNStepReplayBuffer` of an independent
:class:`~highway_crosswalk.agents.dqn.CrosswalkDQN` with the same seed:

* ``add`` stores (obs, next_obs, action, reward, done, timeout) at the member's own write
  position, with SB3's ring-buffer wrap (``pos``, ``full``);
* ``sample_indices`` draws the batch indices from the member's own generator
  (``default_rng([seed, 1])``, as the single buffer) with the very same calls: uniform over
  ``[0, pos)`` before the buffer is full, over the slots other than ``pos`` once it is, and
  the newest transition appended last when ``combined``;
* ``get_samples`` computes SB3 2.9.2's n-step return of
  ``NStepReplayBuffer._get_samples`` for all members at once (numpy over ``[K, batch, n]``,
  the same float32 operations): the return sums ``gamma^i * r_i`` up to and including the
  first done or time-out of the n steps, the bootstrap discount is ``gamma^(steps summed)``,
  the next observation is that of the last step summed, and ``done`` is 1 only for a terminal
  (not a time-out). The newest slot (``pos - 1``) counts as truncated while sampling, so an
  n-step window never runs into the slot about to be overwritten.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass
class FleetSamples:
    """One batch per member, stacked: member axis first, then the batch axis.

    All arrays are float32 except ``actions`` (int64); shapes use M members, B transitions.
    """

    observations: np.ndarray
    """[M, B, obs_dim]"""
    actions: np.ndarray
    """[M, B]"""
    next_observations: np.ndarray
    """[M, B, obs_dim]: the observation to bootstrap from (end of the n-step window)."""
    dones: np.ndarray
    """[M, B]: 1 where the window ends in a terminal state (not a time-out)."""
    rewards: np.ndarray
    """[M, B]: the n-step discounted rewards."""
    discounts: np.ndarray
    """[M, B]: gamma ** (steps in the window), the bootstrap discount."""


class FleetReplayBuffer:
    """The replay buffers of K fleet members in arrays ``[K, capacity, ...]``.

    :param members: K, the number of member buffers.
    :param capacity: transitions per member (the DQN's ``buffer_size``).
    :param obs_dim: length of an observation vector.
    :param n_steps: n of the n-step return (the DQN's ``n_steps``; 1: one-step returns).
    :param gammas: the discount of each member (the DQN's ``gamma``), length K.
    :param seeds: each member's model seed; the sampling generator is
        ``default_rng([seed, 1])`` as in :class:`CombinedNStepReplayBuffer`.
    :param combined: put the newest transition in every batch (the DQN's ``combined_replay``).
    """

    def __init__(
        self,
        members: int,
        capacity: int,
        obs_dim: int,
        n_steps: int,
        gammas: Sequence[float],
        seeds: Sequence[int],
        combined: bool = True,
    ) -> None:
        if members < 1 or capacity < 1 or obs_dim < 1 or n_steps < 1:
            raise ValueError(
                "FleetReplayBuffer needs members, capacity, obs_dim and n_steps >= 1; got "
                f"{members!r}, {capacity!r}, {obs_dim!r}, {n_steps!r}."
            )
        if len(gammas) != members or len(seeds) != members:
            raise ValueError(
                f"gammas and seeds must have one entry per member ({members}); "
                f"got {len(gammas)} and {len(seeds)}."
            )
        self.members = int(members)
        self.capacity = int(capacity)
        self.n_steps = int(n_steps)
        self.combined = bool(combined)
        self.gammas = [float(g) for g in gammas]
        k, c = self.members, self.capacity
        self.observations = np.zeros((k, c, obs_dim), dtype=np.float32)
        self.next_observations = np.zeros((k, c, obs_dim), dtype=np.float32)
        self.actions = np.zeros((k, c), dtype=np.int64)
        self.rewards = np.zeros((k, c), dtype=np.float32)
        self.dones = np.zeros((k, c), dtype=np.float32)
        self.timeouts = np.zeros((k, c), dtype=np.float32)
        self.pos = np.zeros(k, dtype=np.int64)
        self.full = np.zeros(k, dtype=bool)
        self.rngs = [np.random.default_rng([int(s), 1]) for s in seeds]
        # gamma ** i per member, as SB3 computes it (python float ** float32 array -> float32)
        self._step_discounts = np.stack(
            [g ** np.arange(self.n_steps, dtype=np.float32) for g in self.gammas]
        ).astype(np.float32)  # [K, n]
        # gamma ** count for the n-step counts 0..n, the same float32 power as SB3's
        self._count_discounts = np.stack(
            [g ** np.arange(self.n_steps + 1, dtype=np.float32) for g in self.gammas]
        ).astype(np.float32)  # [K, n + 1]

    def size(self, member: int) -> int:
        """Transitions stored by ``member``."""
        return self.capacity if self.full[member] else int(self.pos[member])

    def add(
        self,
        members: np.ndarray,
        obs: np.ndarray,
        next_obs: np.ndarray,
        actions: np.ndarray,
        rewards: np.ndarray,
        dones: np.ndarray,
        timeouts: np.ndarray,
    ) -> None:
        """Store one transition for each member in ``members`` (distinct indices).

        :param members: member indices, shape [M].
        :param obs: observations, [M, obs_dim].
        :param next_obs: next observations, [M, obs_dim].
        :param actions: actions, [M].
        :param rewards: rewards, [M].
        :param dones: done flags (terminal or time-out, as SB3's ``done``), [M].
        :param timeouts: time-out flags (``info["TimeLimit.truncated"]``), [M].
        """
        members = np.asarray(members, dtype=np.int64)
        pos = self.pos[members]
        self.observations[members, pos] = obs
        self.next_observations[members, pos] = next_obs
        self.actions[members, pos] = actions
        self.rewards[members, pos] = rewards
        self.dones[members, pos] = dones
        self.timeouts[members, pos] = timeouts
        pos = pos + 1
        wrapped = pos == self.capacity
        self.full[members[wrapped]] = True
        pos[wrapped] = 0
        self.pos[members] = pos

    def sample_indices(self, members: np.ndarray, batch_size: int) -> np.ndarray:
        """Batch indices [M, batch_size] for ``members``, each from its own generator, drawn
        exactly as :meth:`CombinedNStepReplayBuffer.sample` draws them."""
        members = np.asarray(members, dtype=np.int64)
        out = np.empty((len(members), batch_size), dtype=np.int64)
        n_random = batch_size - 1 if self.combined else batch_size
        for row, k in enumerate(members):
            pos = int(self.pos[k])
            rng = self.rngs[k]
            if self.full[k]:
                inds = (rng.integers(1, self.capacity, size=n_random) + pos) % self.capacity
            else:
                if pos == 0:
                    raise ValueError(f"Cannot sample from the empty replay buffer of member {k}.")
                inds = rng.integers(0, pos, size=n_random)
            out[row, :n_random] = inds
            if self.combined:
                out[row, -1] = (pos - 1) % self.capacity
        return out

    def get_samples(self, members: np.ndarray, batch_inds: np.ndarray) -> FleetSamples:
        """The n-step batches of ``members`` at ``batch_inds`` [M, B] (SB3's arithmetic)."""
        members = np.asarray(members, dtype=np.int64)
        batch_inds = np.asarray(batch_inds, dtype=np.int64)
        n, c = self.n_steps, self.capacity
        # gathers through flat indices into the [K * capacity] arrays (member * capacity + slot)
        base = (members * c)[:, None]  # [M, 1]
        rewards, dones, timeouts = (
            self.rewards.reshape(-1),
            self.dones.reshape(-1),
            self.timeouts.reshape(-1),
        )
        last_valid = (self.pos[members] - 1) % c  # [M]
        # The newest slot counts as truncated while sampling (SB3's temporary change).
        last_flat = base[:, 0] + last_valid
        timeouts_last = np.logical_or(timeouts[last_flat], np.logical_not(dones[last_flat]))  # [M]
        indices = (batch_inds[:, :, None] + np.arange(n)) % c  # [M, B, n]
        flat = indices + base[:, :, None]
        done_or_truncated = np.logical_or(dones.take(flat), timeouts.take(flat))
        is_last = indices == last_valid[:, None, None]
        if is_last.any():
            done_or_truncated |= is_last & timeouts_last[:, None, None]
        done_idx = done_or_truncated.argmax(axis=2)  # [M, B]: 0 where no step ends
        done_idx = np.where(done_or_truncated.any(axis=2), done_idx, n - 1)
        mask = np.arange(n) <= done_idx[:, :, None]  # [M, B, n]
        # SB3: python float gamma ** float32 count -> float32, per member (counts 1..n)
        target_discounts = self._count_discounts[members[:, None], done_idx + 1]
        discounted = rewards.take(flat) * self._step_discounts[members][:, None, :] * mask
        n_step_returns = discounted.sum(axis=2)  # [M, B]
        last_indices = (batch_inds + done_idx) % c
        last = base + last_indices
        next_timeouts = np.where(
            last_indices == last_valid[:, None], timeouts_last[:, None], timeouts.take(last)
        )
        final_dones = dones.take(last) * (1.0 - next_timeouts)
        obs_dim = self.observations.shape[2]
        return FleetSamples(
            observations=self.observations.reshape(-1, obs_dim).take(base + batch_inds, axis=0),
            actions=self.actions.reshape(-1).take(base + batch_inds),
            next_observations=self.next_observations.reshape(-1, obs_dim).take(last, axis=0),
            dones=final_dones.astype(np.float32),
            rewards=n_step_returns.astype(np.float32),
            discounts=target_discounts,
        )

    def sample(self, members: np.ndarray, batch_size: int) -> tuple[np.ndarray, FleetSamples]:
        """Draw indices (:meth:`sample_indices`) and gather their batches (:meth:`get_samples`)."""
        inds = self.sample_indices(members, batch_size)
        return inds, self.get_samples(members, inds)


__all__ = ["FleetReplayBuffer", "FleetSamples"]
