"""A fleet's stacks and slots: which run's learners occupy which members, and refilling.

Without slots every run of a fleet trains at once, each learner holding one member of its
stack for the whole training. With ``slots=N``
(:class:`~highway_crosswalk.training.fleet.trainer.FleetTrainer`) at most N *runs* train at a
time (a setting-2 run, two learners, counts once), the first N of ``runs``. When one ends its
models are saved and evaluated (:meth:`FleetTrainer._finish`, as at the end of a fleet), its
members are freed, and the next pending run, in the order of ``runs``, takes them over:
:func:`place` builds that run's learners as a fleet of its own would
(:func:`~highway_crosswalk.training.fleet.learners.build_learners`) and copies them into the
free members (:func:`replace_member`): weights, target, Adam moments and step count, replay
buffer, generators, counters, exploration state. Since members are independent, the run
trains exactly as it would in a fleet of its own. (Its status.json's ``train_seconds``, the
fleet's training time up to the run's end, includes the evaluations of the runs finished
before it.)

Stack sizes: each stack (an agent kind and a
:func:`~highway_crosswalk.training.fleet.learners.stack_key`) gets as many members as runs
need it, at most N. At most N runs train at once, so a run taking a free slot always finds a
free member in each of its stacks: no run waits for one. A fleet mixing setting 1 and 2
with N = 4 has an AV stack of 4 and a pedestrian stack of 4 (fewer where fewer setting-2
runs need it), where the fleet without slots has one member per run in each.

A run's place is recorded in its :class:`~highway_crosswalk.training.fleet.runs.RunState`:
``members`` (its member in each stack; empty while pending and once finished) and
``finished``; the fleet checkpoint keeps both, so that a resumed fleet refills as the
uninterrupted one (:func:`occupants` reads the table from them).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import torch as th

from highway_crosswalk.common.checks import check_positive_int
from highway_crosswalk.training.common import TrainingResult, learner_spaces
from highway_crosswalk.training.fleet.learners import Learners, build_learners, stack_key
from highway_crosswalk.training.fleet.runs import RunState

if TYPE_CHECKING:
    from highway_crosswalk.training.fleet.trainer import FleetTrainer

#: Per-member state of a stack, by the object holding it. Tensor lists: one tensor
#: [members, ...] per layer; arrays: [members, ...]; lists: one entry per member.
_NET_TENSORS = ("online", "target", "exp_avg", "exp_avg_sq", "grads")
_NET_ARRAYS = ("adam_steps", "learning_rates", "max_grad_norms", "taus", "huber_deltas")
#: Per-member arrays of a stack that are None where every member has the default given here
#: (a member of another value turns them into arrays).
_NET_DEFAULTED = {"advantage_alphas": 0.0}
_BUFFER_ARRAYS = (
    "observations",
    "next_observations",
    "actions",
    "rewards",
    "dones",
    "timeouts",
    "pos",
    "full",
    "_step_discounts",
    "_count_discounts",
)
_BUFFER_LISTS = ("rngs", "gammas")
_LEARNER_ARRAYS = (
    "learning_starts",
    "target_update_interval",
    "num_timesteps",
    "episode_num",
    "n_updates",
)
_LEARNER_LISTS = ("seeds", "schedules", "rngs", "losses", "held", "rate_drops")


def checked_slots(slots: Any, runs: int) -> int | None:
    """``slots`` of a fleet of ``runs`` runs: None (all at once) or an integer >= 1; None
    also where it is no fewer than the runs, which then all train at once.

    :raises ValueError: for anything else (0, a negative number, a bool, a string).
    """
    if slots is None:
        return None
    slots = check_positive_int("slots", slots)
    return None if slots >= runs else slots


def build_stacks(
    runs: Sequence[RunState], slots: int | None, device: str, precision: str
) -> dict[str, Learners]:
    """The fleet's stacks, named by agent kind (the first stack of a kind is named after it,
    the others numbered: 'av', 'av#1'); sets each run's ``stacks`` and, for the runs that
    train first (all of them without slots, else the first ``slots``), its ``members``.

    A stack has a member for each run needing it, at most ``slots``; its members start as
    the first runs needing it would, the free ones as stand-ins until a run is placed there.

    :param runs: the fleet's runs, in order.
    :param slots: runs training at once (None: all).
    :param device: torch device of the networks.
    :param precision: the update products' precision.
    """
    needing: dict[tuple[str, tuple[Any, ...]], list[int]] = {}
    for i, state in enumerate(runs):
        for agent in state.agents:
            needing.setdefault((agent, stack_key(state.hyper)), []).append(i)
    first = len(runs) if slots is None else slots
    fleets: dict[str, Learners] = {}
    for (agent, _), indices in needing.items():
        name = (
            agent if agent not in fleets else f"{agent}#{sum(n.startswith(agent) for n in fleets)}"
        )
        size = len(indices) if slots is None else min(slots, len(indices))
        for member, i in enumerate(indices):
            runs[i].stacks[agent] = name
            if i < first:  # (the runs training first are a prefix of indices)
                runs[i].members[agent] = member
        members = [runs[i] for i in indices[:size]]
        fleets[name] = build_learners(
            agent,
            [s.seeds[agent] for s in members],
            [learner_spaces(s.env, agent) for s in members],
            [s.hyper for s in members],
            device,
            precision,
        )
    return fleets


def occupants(trainer: FleetTrainer) -> dict[str, list[int | None]]:
    """Which run (its index in ``runs``) occupies each member of each stack; None: free."""
    table: dict[str, list[int | None]] = {
        name: [None] * fleet.net.members for name, fleet in trainer.fleets.items()
    }
    for i, state in enumerate(trainer.runs):
        for agent, member in state.members.items():
            table[state.stacks[agent]][member] = i
    return table


def _copy_rows(dst: Any, src: Any, k: int, names: Sequence[str]) -> None:
    """Row 0 of each array ``names`` of ``src`` into row ``k`` of ``dst``'s (None: none)."""
    for name in names:
        ours, theirs = getattr(dst, name), getattr(src, name)
        if ours is None and theirs is None:
            continue
        if ours is None or theirs is None:
            raise ValueError(f"A member of another stack shape ({name}) cannot move in.")
        ours[k] = theirs[0]


def replace_member(stack: Learners, k: int, fresh: Learners) -> None:
    """Make member ``k`` of ``stack`` the one member of ``fresh`` (built by
    :func:`build_learners` for a run of this stack): every per-member weight, moment,
    counter, buffer and generator is copied, so that the member trains as ``fresh`` would.

    :param stack: the stack.
    :param k: the member to replace.
    :param fresh: a stack of one member, of ``stack``'s shape (:func:`stack_key`).
    """
    net, new = stack.net, fresh.net
    if new.layer_shapes != net.layer_shapes or new.precision != net.precision:
        raise ValueError("A member of another stack shape cannot move in.")
    with th.no_grad():
        for name in _NET_TENSORS:
            for ours, theirs in zip(getattr(net, name), getattr(new, name), strict=True):
                ours[k].copy_(theirs[0])
    _copy_rows(net, new, k, _NET_ARRAYS)
    for name, default in _NET_DEFAULTED.items():
        theirs = getattr(new, name, None)
        if getattr(net, name, None) is None and theirs is not None:
            setattr(net, name, np.full(net.members, default, dtype=theirs.dtype))
        if getattr(net, name, None) is not None:
            getattr(net, name)[k] = default if theirs is None else theirs[0]
    net._adam_calls.clear()  # kept calls group the members by their learning rates
    net._target_low_fresh = False
    buffer, new_buffer = stack.buffer, fresh.buffer
    _copy_rows(buffer, new_buffer, k, _BUFFER_ARRAYS)
    for name in _BUFFER_LISTS:
        getattr(buffer, name)[k] = getattr(new_buffer, name)[0]
    _copy_rows(stack, fresh, k, _LEARNER_ARRAYS)
    for name in _LEARNER_LISTS:
        getattr(stack, name)[k] = getattr(fresh, name)[0]


def place(trainer: FleetTrainer, state: RunState) -> bool:
    """Start the pending run ``state`` in free members of its stacks (the lowest free one of
    each), its learners as a fleet of its own starts them, and open its run directory;
    False (nothing changed) where a stack has no free member.

    :param trainer: the fleet.
    :param state: a pending run of it.
    """
    table = occupants(trainer)
    free = {}
    for agent in state.agents:
        members = table[state.stacks[agent]]
        if None not in members:
            return False
        free[agent] = members.index(None)
    for agent, k in free.items():
        fresh = build_learners(
            agent,
            [state.seeds[agent]],
            [learner_spaces(state.env, agent)],
            [state.hyper],
            trainer.device,
            trainer.precision,
        )
        replace_member(trainer.fleets[state.stacks[agent]], k, fresh)
        state.members[agent] = k
    # the directory holds only what the fleet wrote when it opened its runs, or what a
    # session lost since the checkpoint resumed left of this run: started afresh
    state.rundir.prepare(resume=False, overwrite=True)
    trainer.open_run(state)
    return True


def finish(trainer: FleetTrainer, state: RunState) -> None:
    """Close the ended (or stopped) run ``state``: its logs closed, its models saved and
    evaluated, its status written (:meth:`FleetTrainer._finish`), its members freed."""
    for log in state.logs.values():
        log.close()
    state.logs = {}
    trainer._finish(state, time.perf_counter() - trainer.session_start, time.time())
    state.members = {}
    state.finished = True


def refill(trainer: FleetTrainer) -> None:
    """Finish the runs of a fleet with slots that ended, and start pending runs in their
    places, in order, while a slot is free (a stopped pending run is started and finished at
    once). Between joint steps.

    :raises RuntimeError: if pending runs are left with no run training (the stacks too small
        for them: never with :func:`build_stacks`'s sizes).
    """
    slots = trainer.slots
    if slots is None:
        return
    while True:
        for state in trainer.runs:
            if state.members and not state.training:
                finish(trainer, state)
        pending = [s for s in trainer.runs if not s.members and not s.finished]
        if not pending or sum(bool(s.members) for s in trainer.runs) >= slots:
            break
        if not place(trainer, pending[0]):
            break
    if pending and not any(s.members for s in trainer.runs):
        raise RuntimeError(f"{len(pending)} pending fleet runs find no free member.")


def finished_result(state: RunState) -> TrainingResult:
    """The result of a run finished by :func:`finish`, from its directory (also one finished
    in an earlier session of a resumed fleet)."""
    rundir = state.rundir
    return TrainingResult(
        rundir.path,
        state.done,
        {agent: rundir.model_path(agent) for agent in state.agents},
        None if state.stopped else rundir.finished_eval(),
        finished=not state.stopped,
    )


__all__ = [
    "build_stacks",
    "checked_slots",
    "finish",
    "finished_result",
    "occupants",
    "place",
    "refill",
    "replace_member",
]
