"""The DQN update's TD target and loss, as pure functions of tensors: the one definition that
:meth:`CrosswalkDQN.train <highway_crosswalk.agents.dqn.CrosswalkDQN.train>` (one learner, a
batch) and the fleet's :class:`~highway_crosswalk.training.fleet.networks.StackedDQN` (many
learners, a batch each) both compute.

The action axis is the last one; every other axis is a batch axis, so the same function serves
a (batch, actions) batch of one learner and a (members, batch, actions) stack of many. Scalars
(``alpha``, ``delta``) may be numbers or tensors broadcasting against the batch.
"""

from __future__ import annotations

import torch as th
from torch.nn import functional as F


def td_target(
    rewards: th.Tensor,
    dones: th.Tensor,
    discounts: th.Tensor | float,
    next_q_target: th.Tensor,
    next_q_online: th.Tensor | None = None,
    q_target_here: th.Tensor | None = None,
    actions: th.Tensor | None = None,
    alpha: th.Tensor | float = 0.0,
) -> th.Tensor:
    """The (n-step) TD target, the action axis kept with size 1.

    Double DQN (``next_q_online`` given): y = r + (1 - done) * discount * Q_target(s',
    argmax_a Q_online(s', a)); without it: y = r + (1 - done) * discount * max_a Q_target(s',
    a). Advantage learning (``q_target_here`` and ``actions`` given): y - alpha * (max_b
    Q_target(s, b) - Q_target(s, a)).

    :param rewards: (n-step discounted) rewards, [..., 1].
    :param dones: 1 for a terminal end of the n steps (not a time-out), [..., 1].
    :param discounts: gamma ** (steps bootstrapped over), [..., 1], or a number.
    :param next_q_target: the target network's values of the next observations, [..., A].
    :param next_q_online: the online network's values of them (double DQN), [..., A].
    :param q_target_here: the target network's values of the observations the actions were
        taken in (advantage learning), [..., A].
    :param actions: the actions taken, [..., 1] (advantage learning).
    :param alpha: advantage learning's alpha (0: the DQN target).
    """
    if next_q_online is not None:
        best = next_q_online.argmax(dim=-1, keepdim=True)
        next_q = th.gather(next_q_target, dim=-1, index=best)
    else:
        next_q = next_q_target.max(dim=-1, keepdim=True).values
    target = rewards + (1 - dones) * discounts * next_q
    if q_target_here is not None:
        if actions is None:
            raise ValueError("advantage learning needs the actions taken.")
        taken = th.gather(q_target_here, dim=-1, index=actions.long())
        target = target - alpha * (q_target_here.max(dim=-1, keepdim=True).values - taken)
    return target


def elementwise_loss(current_q: th.Tensor, target_q: th.Tensor, delta: float | None) -> th.Tensor:
    """Each TD error's loss term: the Huber loss with ``delta``, or the squared error where
    ``delta`` is None (the batch mean of these is the loss)."""
    if delta is None:
        return F.mse_loss(current_q, target_q, reduction="none")
    return F.huber_loss(current_q, target_q, reduction="none", delta=delta)


__all__ = ["elementwise_loss", "td_target"]
