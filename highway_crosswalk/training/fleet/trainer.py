"""Fleet training: K independent level-2 learners in lock-step in one process.

A *fleet* trains many runs of :func:`highway_crosswalk.training.sb3.train` at once. Each run
(a :class:`FleetRun`: setting, noise levels, seed, run directory) keeps its own environment;
every joint step all unfinished runs step together, and all learners of one agent kind are
evaluated and updated as one batched computation:

* :class:`StackedDQN` holds the K Q-networks of one agent kind (the AV fleet: 6 actions; the
  pedestrian fleet: 2 actions) as stacked weights ``[K, in, out]`` (online and target copies).
  One update step computes each member's double-DQN (or plain max) n-step target and its
  Huber(delta) loss averaged over its batch, back-propagates it by hand through the MLP (the
  products autograd would run, as batched matrix products), clips the member's own global
  gradient norm as ``torch.nn.utils.clip_grad_norm_`` (coefficient ``max_norm / (norm +
  1e-6)`` clamped to 1) and applies Adam (SB3's default: betas (0.9, 0.999), eps 1e-8, no
  weight decay) with the member's own step count: torch's fused Adam kernel (what
  ``Adam(fused=True)`` runs) on ranges of members, or, where that kernel is missing, the same
  formula vectorised over members. Only the members that learn this step are touched; the
  others stay bit-identical (they get a zero loss weight, or where at most half the members
  learn they are not computed at all, and are left out of the Adam step).
* :class:`~highway_crosswalk.training.fleet.buffer.FleetReplayBuffer` holds the K replay buffers
  as preallocated arrays with SB3's n-step returns and combined replay.
* Exploration is per member: the episode-counted epsilon
  (:class:`~highway_crosswalk.agents.exploration.EpisodeEpsilonSchedule`) and the agent's
  random-action distribution, drawn from each member's own generator with the same calls as
  :meth:`CrosswalkDQN.predict`.

Nothing is shared between members. A member's arithmetic is that of the hand-driven
:func:`~highway_crosswalk.training.sb3.run_episode` loop with a
:class:`~highway_crosswalk.agents.dqn.CrosswalkDQN`: same initial weights (each member's network
is initialised by a ``CrosswalkDQN`` built with the member's seed), same generators and draws,
same order of operations per step (store, count, target update, gradient step); only the
float rounding of batched matrix products differs (about 1e-7).

In setting 2 the AV of a run is a member of the AV fleet and its pedestrian a member of the
pedestrian fleet; both step the run's one multi-agent environment.

Each run is saved into the run layout of :func:`~highway_crosswalk.training.sb3.train`
(``config.json`` with ``"trainer": "fleet"``, ``<agent>_log.csv``, ``av.zip`` /
``pedestrian.zip`` as ordinary ``CrosswalkDQN`` zips, ``status.json``, ``eval.json``), so
evaluate, analyse, plot and video read it unchanged. A fleet writes no TensorBoard logs. It
keeps one checkpoint file for the whole fleet where asked (``checkpoint=``, rewritten every
``checkpoint_every`` seconds), and ``resume=True`` continues from it exactly where it was.
"""

from __future__ import annotations

import argparse
import bisect
import contextlib
import csv
import math
import os
import sys
import time
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from torch import nn
from torch.nn import functional as F
from tqdm.auto import tqdm

from highway_crosswalk.agents.dqn import CrosswalkDQN
from highway_crosswalk.agents.exploration import (
    RANDOM_ACTION_PROBABILITIES,
    EpisodeEpsilonSchedule,
    check_probabilities,
)
from highway_crosswalk.training.fleet.buffer import FleetReplayBuffer, FleetSamples
from highway_crosswalk.training.sb3 import (
    AGENT_INDEX,
    EVAL_SEED_OFFSET,
    LOG_COLUMNS,
    PEDESTRIAN_SEED_OFFSET,
    EpisodeRecord,
    TrainingResult,
    _json_safe,
    _prepare_run_dir,
    _versions,
    _write_json,
    make_training_env,
    resolve_hyperparams,
)
from highway_crosswalk.envs.crosswalk_env import CrosswalkEnv
from highway_crosswalk.common.interrupts import deferred_interrupt
from highway_crosswalk.envs.settings import Setting, get_setting

#: Adam's constants as SB3 builds DQN's optimizer (torch defaults; SB3 passes only lr).
ADAM_BETAS = (0.9, 0.999)
ADAM_EPS = 1e-8
#: torch.nn.utils.clip_grad_norm_'s guard in clip_coef = max_norm / (norm + 1e-6).
CLIP_EPS = 1e-6
#: Devices the fleet runs on.
DEVICES = ("cpu", "cuda")
#: Hyperparameters the fleet needs to be the same for all members (they shape the batched
#: computation); all hyperparameters are fleet-wide in this version.
_FIXED_ONE = {"train_freq": 1, "gradient_steps": 1}
#: Version of the fleet checkpoint's layout (what :meth:`FleetTrainer.load_checkpoint` reads).
CHECKPOINT_FORMAT = 1


class CheckpointMismatch(ValueError):
    """A fleet checkpoint written for other runs, episodes or hyperparameters (or another
    format) than the trainer asked to resume it."""


#: Elements per member that let torch's fused Adam take several members' slices of a tensor
#: in one piece and still round each member as it rounds one alone (a multiple of the CPU
#: kernel's vector width, 16 floats with AVX-512, with room to spare).
_ADAM_BLOCK = 64
#: An update where at most this share of the members learn computes only them (their weights
#: gathered, their gradients put back); above it the idle members run along with a zero
#: loss weight, since the gathers would cost what they save (benchmarks/fleet_arithmetic.py).
_GATHER_SHARE = 0.5


def _flushes_denormals() -> bool:
    """Whether this thread's CPU float unit now flushes subnormal numbers to zero (torch can
    set it, :func:`torch.set_flush_denormal`, but not report it)."""
    return float((th.tensor([1e-39]) * 2.0).item()) == 0.0


@contextmanager
def flushed_denormals(enabled: bool = True) -> Iterator[None]:
    """Flush subnormal floats to zero on this thread's CPU while inside (where the CPU can),
    and leave the setting as it was after.

    Why the fleet wants it: Adam's first moment of a parameter whose gradient is exactly zero
    (a dead ReLU unit) decays by 0.9 per step into subnormal floats within about 800 steps,
    and x86 CPUs compute on subnormals some 20 times slower; in a fleet they made the Adam
    step about 2.5 times slower. Flushing changes only values below 1.2e-38 (to zero), far
    below the float rounding of the weights they would move.
    """
    if not enabled or _flushes_denormals():
        yield
        return
    th.set_flush_denormal(True)
    try:
        yield
    finally:
        th.set_flush_denormal(False)


def _equal_runs(learns: np.ndarray, steps: np.ndarray) -> list[tuple[int, int]]:
    """Maximal ranges ``[first, stop)`` of consecutive members that all learn and share one
    step count: the pieces of one fused Adam call."""
    runs: list[tuple[int, int]] = []
    first = None
    for k in range(len(learns) + 1):
        if first is not None and (k == len(learns) or not learns[k] or steps[k] != steps[first]):
            runs.append((first, k))
            first = None
        if k < len(learns) and learns[k] and first is None:
            first = k
    return runs


def _parameters(q_net: nn.Module, dueling: bool) -> list[th.Tensor]:
    """The parameters of ``q_net`` (a :class:`DuelingQNetwork`) in the fleet's order: weight,
    bias of each Linear of the trunk (or the plain MLP), then for a dueling head the value head's
    and the advantage head's."""
    if dueling:
        trunk = [m for m in q_net.trunk if isinstance(m, nn.Linear)]  # type: ignore[union-attr]
        linears = [*trunk, q_net.value_head, q_net.advantage_head]
    else:
        linears = [m for m in q_net.q_net if isinstance(m, nn.Linear)]  # type: ignore[union-attr]
    return [t for lin in linears for t in (lin.weight, lin.bias)]  # type: ignore[union-attr,misc]


def _layers(q_net: nn.Module, dueling: bool) -> list[tuple[th.Tensor, th.Tensor]]:
    """The fleet's layers of ``q_net`` as (weight [out, in], bias [out]) pairs: those of
    :func:`_parameters`, with a dueling head's value and advantage heads stacked into one layer
    (row 0 the value head, rows 1.. the advantage head)."""
    params = _parameters(q_net, dueling)
    pairs = list(zip(params[::2], params[1::2], strict=True))
    if dueling:
        (w_value, b_value), (w_adv, b_adv) = pairs[-2:]
        pairs[-2:] = [(th.cat([w_value, w_adv]), th.cat([b_value, b_adv]))]
    return pairs


class StackedDQN:
    """The Q-networks, target networks and Adam states of K members of one agent kind.

    Each parameter set (``online``, ``target``, the Adam moments ``exp_avg`` / ``exp_avg_sq``,
    the last update's clipped ``grads``) is a list of contiguous tensors with the member axis
    first: per layer a weight ``[K, in, out]`` (the transpose of ``nn.Linear.weight``) and a
    bias ``[K, 1, out]``. A dueling head is one layer of ``1 + n_actions`` outputs (column 0
    the value head, columns 1.. the advantage head), so that it costs one batched product.

    The update is written out by hand (forward, the loss gradient, backward through the MLP)
    rather than through autograd: the same products autograd would run, but the online network
    sees the batch and the next observations in one product, every product writes a contiguous
    array (so that torch's batched GEMM runs, on all its threads), and no graph is built.

    :param members: K.
    :param obs_dim: observation length (10).
    :param n_actions: actions of the agent (AV 6, pedestrian 2).
    :param hyper: resolved hyperparameters (:func:`training.resolve_hyperparams`), fleet-wide.
    :param device: torch device ('cpu' or 'cuda').
    """

    #: Use torch's fused Adam kernel where it exists (else the vectorised single-tensor formula).
    fused_adam: bool = True

    def __init__(
        self, members: int, obs_dim: int, n_actions: int, hyper: Mapping[str, Any], device: str | th.device = "cpu"
    ) -> None:
        self.members = int(members)
        self.obs_dim = int(obs_dim)
        self.n_actions = int(n_actions)
        self.device = th.device(device)
        self.net_arch = [int(h) for h in hyper["net_arch"]]
        self.dueling = bool(hyper["dueling"])
        self.double_q = bool(hyper["double_q"])
        self.huber_delta = None if hyper["huber_delta"] is None else float(hyper["huber_delta"])
        self.learning_rate = float(hyper["learning_rate"])
        self.max_grad_norm = float(hyper["max_grad_norm"])
        self.tau = float(hyper["tau"])
        sizes = [self.obs_dim, *self.net_arch]
        self.head_outputs = self.n_actions + 1 if self.dueling else self.n_actions
        self.layer_shapes = [*((sizes[i], sizes[i + 1]) for i in range(len(self.net_arch))),
                             (sizes[-1], self.head_outputs)]
        self.online = self._zeros()
        self.target = self._zeros()
        self.exp_avg = self._zeros()
        self.exp_avg_sq = self._zeros()
        self.grads = self._zeros()
        self.adam_steps = np.zeros(self.members, dtype=np.int64)  # per member, as torch's Adam "step"
        self._scratches: dict[str, th.Tensor] = {}
        self.fused_adam = self.fused_adam and hasattr(th, "_fused_adam_")
        # torch's fused Adam kernel (what Adam(fused=True) runs) takes ranges of members with
        # equal step counts; per tensor, whether a range may be one slice (see _adam)
        self._whole_adam = [tensor[0].numel() % _ADAM_BLOCK == 0 for tensor in self.online]
        self._adam_calls: dict[tuple[tuple[int, int], ...], Any] = {}

    def __getstate__(self) -> dict[str, Any]:
        """Pickled (fleet checkpoints) without the work arrays and cached Adam calls."""
        state = self.__dict__.copy()
        state["_scratches"], state["_adam_calls"] = {}, {}
        return state

    def _zeros(self) -> list[th.Tensor]:
        k = self.members
        return [th.zeros(shape, device=self.device) for fan_in, fan_out in self.layer_shapes
                for shape in ((k, fan_in, fan_out), (k, 1, fan_out))]

    # ------------------------------------------------------------ weights in and out

    def load_member(self, k: int, model: CrosswalkDQN) -> None:
        """Copy ``model`` 's online and target weights into member ``k``."""
        shapes = [tuple(weight.shape[::-1]) for weight, _ in _layers(model.policy.q_net, self.dueling)]
        if shapes != self.layer_shapes:
            raise ValueError(f"Model layers {shapes} do not match the fleet's {self.layer_shapes} "
                             "(net_arch, dueling and the action count must be the same).")
        with th.no_grad():
            for params, net in ((self.online, model.policy.q_net), (self.target, model.policy.q_net_target)):
                for i, (weight, bias) in enumerate(_layers(net, self.dueling)):
                    params[2 * i][k] = weight.detach().T.to(self.device)
                    params[2 * i + 1][k, 0] = bias.detach().to(self.device)

    def _member_tensors(self, tensors: Sequence[th.Tensor], k: int) -> list[th.Tensor]:
        """Member ``k`` of ``tensors`` (a parameter set) in the shapes and order of
        :func:`_parameters` (the dueling head split back into value and advantage)."""
        out = [t[k].T if i % 2 == 0 else t[k, 0] for i, t in enumerate(tensors)]  # [out, in] / [out]
        if self.dueling:
            weight, bias = out[-2:]
            out[-2:] = [weight[:1], bias[:1], weight[1:], bias[1:]]
        return out

    def export_member(self, k: int, model: CrosswalkDQN) -> None:
        """Write member ``k`` 's weights and Adam state into ``model`` (built with the same
        spaces and hyperparameters)."""
        with th.no_grad():
            for tensors, net in ((self.online, model.policy.q_net), (self.target, model.policy.q_net_target)):
                for param, value in zip(_parameters(net, self.dueling), self._member_tensors(tensors, k), strict=True):
                    param.copy_(value.cpu())
        if self.adam_steps[k] > 0:
            optimizer = model.policy.optimizer
            moments = self._member_tensors(self.exp_avg, k), self._member_tensors(self.exp_avg_sq, k)
            for param, m, v in zip(_parameters(model.policy.q_net, self.dueling), *moments, strict=True):
                optimizer.state[param] = {
                    "step": th.tensor(float(self.adam_steps[k])),
                    "exp_avg": m.cpu().clone(),
                    "exp_avg_sq": v.cpu().clone(),
                }

    # ------------------------------------------------------------ forward

    def _scratch(self, tag: str, shape: tuple[int, ...]) -> th.Tensor:
        """A kept work array of ``shape`` named ``tag`` (reused from update to update, rather
        than allocating the large activations afresh each time)."""
        buffer = self._scratches.get(tag)
        if buffer is None or buffer.shape[1:] != shape[1:] or buffer.shape[0] < shape[0]:
            # room for every member: the leading rows serve any subset of them
            rows = max(shape[0], self.members)
            buffer = self._scratches[tag] = th.empty((rows, *shape[1:]), device=self.device)
        return buffer[: shape[0]]

    def _forward(self, params: Sequence[th.Tensor], obs: th.Tensor, tag: str | None = None
                 ) -> tuple[th.Tensor, list[th.Tensor]]:
        """The head's outputs [M, N, head_outputs] of the M members whose parameters are
        ``params`` (tensors [M, ...]) for observations ``obs`` [M, N, obs_dim], and every
        layer's input (obs first). With a ``tag``, the hidden activations are kept work arrays
        of that name (valid until the next forward with the same tag)."""
        inputs = [obs]
        h = obs
        m, rows = obs.shape[:2]
        for i, width in enumerate(self.net_arch):
            out = None if tag is None else self._scratch(f"{tag}{i}", (m, rows, width))
            h = th.baddbmm(params[2 * i + 1], h, params[2 * i], out=out).relu_()
            inputs.append(h)
        return th.baddbmm(params[-1], h, params[-2]), inputs

    def _combine(self, head: th.Tensor) -> th.Tensor:
        """Q-values from the head's outputs: for a dueling head V + A - mean(A), as
        :meth:`DuelingQNetwork.combine`."""
        if not self.dueling:
            return head
        advantage = head[..., 1:]
        return head[..., :1] + advantage - advantage.mean(dim=-1, keepdim=True)

    def q_values(self, params: Sequence[th.Tensor], obs: th.Tensor) -> th.Tensor:
        """Q-values [M, N, n_actions] of the M members whose parameters are ``params``
        (tensors [M, ...], e.g. ``online``) for observations ``obs`` [M, N, obs_dim]."""
        with th.no_grad():
            return self._combine(self._forward(params, obs)[0])

    def greedy(self, obs: np.ndarray) -> np.ndarray:
        """Greedy actions [K] of all members for one observation each, ``obs`` [K, obs_dim]."""
        x = th.as_tensor(obs, dtype=th.float32, device=self.device)[:, None, :]
        return self.q_values(self.online, x)[:, 0, :].argmax(dim=1).cpu().numpy()

    # ------------------------------------------------------------ learning

    def update(self, members: np.ndarray, batch: FleetSamples) -> np.ndarray:
        """One gradient step of each member in ``members`` on its own batch; returns the
        losses [M] (before the step), as :meth:`CrosswalkDQN.train` logs them.

        :param members: distinct member indices [M] (sorted or not).
        :param batch: their batches, member axis first (from :class:`FleetReplayBuffer`).
        """
        members = np.asarray(members, dtype=np.int64)
        k = self.members
        everyone = len(members) == k and bool(np.all(members == np.arange(k)))
        gathered = len(members) <= _GATHER_SHARE * k
        online, target, grads = self.online, self.target, self.grads
        if gathered:
            # Only the learning members are computed: their weights gathered, their gradients
            # put back after; the others' parameters and moments stay exactly as they are.
            index = th.as_tensor(members, device=self.device)
            online = self._gather(self.online, index, "online_params")
            target = self._gather(self.target, index, "target_params")
            grads = [self._scratch(f"grads{i}", (len(members), *g.shape[1:])) for i, g in enumerate(self.grads)]
        elif not everyone:
            # Every member runs through the batched computation; those not learning get an
            # all-zero batch, a zero loss weight (hence a zero gradient) and are left out of
            # the Adam step, so their parameters and moments stay exactly as they are.
            batch = FleetSamples(*(self._scatter(members, getattr(batch, name)) for name in (
                "observations", "actions", "next_observations", "dones", "rewards", "discounts")))
        learns = np.zeros(k, dtype=bool)
        learns[members] = True
        dev = self.device
        obs = th.as_tensor(batch.observations, device=dev)
        next_obs = th.as_tensor(batch.next_observations, device=dev)
        actions = th.as_tensor(batch.actions, device=dev)[:, :, None]
        rewards = th.as_tensor(batch.rewards, device=dev)[:, :, None]
        dones = th.as_tensor(batch.dones, device=dev)[:, :, None]
        discounts = th.as_tensor(batch.discounts, device=dev)[:, :, None]
        n = obs.shape[1]
        with th.no_grad():
            # the online network on the batch and (double DQN) its next observations at once
            online_in = th.cat([obs, next_obs], dim=1) if self.double_q else obs
            head, inputs = self._forward(online, online_in, "online")
            online_q = self._combine(head)  # each row on its own: both halves in one pass
            next_q_target = self._combine(self._forward(target, next_obs, "target")[0])
            if self.double_q:
                best = online_q[:, n:].argmax(dim=2, keepdim=True)
                next_q = th.gather(next_q_target, dim=2, index=best)
            else:
                next_q = next_q_target.max(dim=2, keepdim=True).values
            target_q = rewards + (1 - dones) * discounts * next_q
            current_q = th.gather(online_q[:, :n], dim=2, index=actions)
            if self.huber_delta is None:
                elementwise = F.mse_loss(current_q, target_q, reduction="none")
            else:
                elementwise = F.huber_loss(current_q, target_q, reduction="none", delta=self.huber_delta)
            losses = elementwise.mean(dim=(1, 2))  # the batch mean of each member computed
            weights = None if everyone or gathered else th.as_tensor(learns, dtype=obs.dtype, device=dev)
            self._backward(online, grads, inputs, n, actions, current_q - target_q, weights)
            self._clip(grads)
            if gathered:
                for full, part in zip(self.grads, grads, strict=True):
                    full.index_copy_(0, index, part)
            self._adam(learns)
        return losses.cpu().numpy() if gathered else losses.cpu().numpy()[members]

    def _gather(self, tensors: Sequence[th.Tensor], index: th.Tensor, tag: str) -> list[th.Tensor]:
        """Members ``index`` of ``tensors`` (a parameter set), copied into kept work arrays."""
        return [th.index_select(t, 0, index, out=self._scratch(f"{tag}{i}", (len(index), *t.shape[1:])))
                for i, t in enumerate(tensors)]

    def _backward(self, params: Sequence[th.Tensor], grads: Sequence[th.Tensor], inputs: list[th.Tensor],
                  n: int, actions: th.Tensor, error: th.Tensor, weights: th.Tensor | None) -> None:
        """Gradients of each member's batch-mean loss (times ``weights`` [M]; None: 1) into
        ``grads``: the loss derivative at the taken action, through the head, then back through
        the MLP (the ReLU passes where its output is > 0, as torch's ReLU backward).

        :param params: the members' online parameters (tensors [M, ...]).
        :param grads: their gradients (tensors [M, ...]), written.
        :param inputs: each layer's input in the online forward, rows ``:n`` being the batch.
        :param n: the batch size.
        :param actions: taken actions [M, n, 1].
        :param error: Q(s, a) - target [M, n, 1].
        """
        if self.huber_delta is None:
            d_q = error * (2.0 / n)  # d/dq of mean((q - y)^2)
        else:
            d_q = error.clamp(-self.huber_delta, self.huber_delta) / n  # torch's Huber backward
        if weights is not None:
            d_q = d_q * weights[:, None, None]
        d_head = th.zeros(d_q.shape[0], n, self.head_outputs, dtype=d_q.dtype, device=d_q.device)
        if self.dueling:
            # Q_a = V + A_a - mean(A): dV = dQ, dA_j = [j = a] dQ - dQ / n_actions
            d_head[:, :, :1] = d_q
            d_head[:, :, 1:] = -d_q / self.n_actions
            d_head[:, :, 1:].scatter_add_(2, actions, d_q)
        else:
            d_head.scatter_(2, actions, d_q)
        delta = d_head
        for i in range(len(self.net_arch), -1, -1):
            x = inputs[i][:, :n]
            th.bmm(x.transpose(1, 2), delta, out=grads[2 * i])
            th.sum(delta, dim=1, keepdim=True, out=grads[2 * i + 1])
            if i > 0:  # back through layer i and the ReLU that made its input (in place)
                out = self._scratch(f"delta{i}", x.shape)
                th.bmm(delta, params[2 * i].transpose(1, 2), out=out)
                delta = th.ops.aten.threshold_backward.grad_input(out, x, 0.0, grad_input=out)

    def _scatter(self, members: np.ndarray, values: np.ndarray) -> np.ndarray:
        """``values`` [M, ...] of ``members`` placed into zeros [K, ...]."""
        out = np.zeros((self.members, *values.shape[1:]), dtype=values.dtype)
        out[members] = values
        return out

    def _clip(self, grads: Sequence[th.Tensor]) -> None:
        """Scale each member's ``grads`` (tensors [M, ...]) as clip_grad_norm_ does with its own
        global norm (the 2-norm of the per-tensor 2-norms)."""
        norms = th.stack([th.linalg.vector_norm(g, 2, dim=(1, 2)) for g in grads], dim=1)
        total = th.linalg.vector_norm(norms, 2, dim=1)  # [M]
        coef = th.clamp(self.max_grad_norm / (total + CLIP_EPS), max=1.0)[:, None, None]
        for g in grads:
            g.mul_(coef)

    def _adam_call(self, runs: tuple[tuple[int, int], ...]
                   ) -> tuple[tuple[list[th.Tensor], ...], list[th.Tensor]]:
        """The tensor lists of one fused Adam call over the member ranges ``runs`` (params,
        grads, moments, max moments (none), steps) and each range's step tensor."""
        params, grads, exp_avgs, exp_avg_sqs, steps = [], [], [], [], []
        run_steps = []
        for first, stop in runs:
            step = th.zeros((), device=self.device)  # the range's step count (the kernel reads it)
            run_steps.append(step)
            for i in range(len(self.online)):
                # Slices [first:stop] of whole tensors where the kernel rounds every member
                # alike; member by member where it would not (a member's size not a multiple
                # of the vector block, e.g. a 7-wide bias: members in the kernel's scalar tail
                # would round differently from the others, and two same-seed members would no
                # longer learn identically).
                ranges = [(first, stop)] if self._whole_adam[i] else [(r, r + 1) for r in range(first, stop)]
                for a, b in ranges:
                    params.append(self.online[i][a:b])
                    grads.append(self.grads[i][a:b])
                    exp_avgs.append(self.exp_avg[i][a:b])
                    exp_avg_sqs.append(self.exp_avg_sq[i][a:b])
                    steps.append(step)
        return (params, grads, exp_avgs, exp_avg_sqs, [], steps), run_steps

    def _adam(self, learns: np.ndarray) -> None:
        """torch.optim.Adam's step on ``grads`` for each member that ``learns`` (bool [K]),
        with its own step count; the others are left exactly as they are."""
        beta1, beta2 = ADAM_BETAS
        self.adam_steps[learns] += 1
        if self.fused_adam:
            runs = tuple(_equal_runs(learns, self.adam_steps))
            if runs not in self._adam_calls:  # mostly the same ranges step after step: kept
                if len(self._adam_calls) >= 16:  # (not where they change every step)
                    self._adam_calls.clear()
                self._adam_calls[runs] = self._adam_call(runs)
            tensor_lists, run_steps = self._adam_calls[runs]
            for (first, _), step in zip(runs, run_steps, strict=True):
                step.fill_(float(self.adam_steps[first]))
            th._fused_adam_(
                *tensor_lists, lr=self.learning_rate, beta1=beta1, beta2=beta2, weight_decay=0.0,
                eps=ADAM_EPS, amsgrad=False, maximize=False,
            )
            return
        steps_done = self.adam_steps.astype(np.float64)
        bias_correction1 = 1 - beta1**steps_done
        bias_correction2 = 1 - beta2**steps_done
        # idle members: lerp weight 0, decay 1, step size 0 (x + 0 and x * 1 are exact)
        lerp_weight = np.where(learns, 1 - beta1, 0.0)
        decay = np.where(learns, beta2, 1.0)
        step_size = np.where(learns, self.learning_rate / np.where(learns, bias_correction1, 1.0), 0.0)
        bc2_sqrt = np.where(learns, np.sqrt(np.where(learns, bias_correction2, 1.0)), 1.0)

        def column(values: np.ndarray) -> th.Tensor:
            return th.as_tensor(values, dtype=th.float32, device=self.device)[:, None, None]

        for param, grad, m, v in zip(self.online, self.grads, self.exp_avg, self.exp_avg_sq, strict=True):
            m.lerp_(grad, column(lerp_weight))
            v.mul_(column(decay)).addcmul_(grad, grad, value=1 - beta2)
            denom = v.sqrt().div_(column(bc2_sqrt)).add_(ADAM_EPS)
            param.sub_(th.div(m, denom).mul_(column(step_size)))

    def update_target(self, members: np.ndarray) -> None:
        """SB3's polyak update of the target nets of ``members``: target = (1 - tau) target
        + tau online (tau = 1: a hard copy)."""
        if len(members) == 0:
            return
        idx = th.as_tensor(np.asarray(members, dtype=np.int64), device=self.device)
        with th.no_grad():
            for online, target in zip(self.online, self.target, strict=True):
                if self.tau == 1.0:
                    target[idx] = online[idx]
                else:
                    target[idx] = target[idx] * (1 - self.tau) + self.tau * online[idx]


@dataclass
class _Learners:
    """One agent kind's fleet: networks, buffers and per-member counters and generators."""

    agent: str
    net: StackedDQN
    buffer: FleetReplayBuffer
    seeds: list[int]
    schedule: EpisodeEpsilonSchedule
    random_p: np.ndarray
    learning_starts: int
    target_update_interval: int
    batch_size: int
    rngs: list[np.random.Generator] = field(default_factory=list)
    num_timesteps: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    episode_num: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    n_updates: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    losses: list[list[float]] = field(default_factory=list)

    def act(self, members: list[int], obs: np.ndarray) -> np.ndarray:
        """Epsilon-greedy actions of ``members`` for their observations ``obs`` [M, obs_dim],
        each drawn as :meth:`CrosswalkDQN.predict` draws them (coin flip, then a random
        action from ``random_p`` or the greedy one)."""
        out = np.zeros(len(members), dtype=np.int64)
        greedy_rows = []
        # Generator.choice(n, size=1, p=p) is cumsum, normalise, one random(), searchsorted
        # 'right': the same draw and the same action, without its per-call checks
        cdf = np.cumsum(self.random_p)
        cdf = (cdf / cdf[-1]).tolist()
        for row, k in enumerate(members):
            rng = self.rngs[k]
            if rng.random() < self.schedule(int(self.episode_num[k])):
                out[row] = bisect.bisect_right(cdf, rng.random())
            else:
                greedy_rows.append(row)
        if greedy_rows:
            full = np.zeros((self.net.members, obs.shape[1]), dtype=np.float32)
            chosen = [members[r] for r in greedy_rows]
            full[chosen] = obs[greedy_rows]
            out[greedy_rows] = self.net.greedy(full)[chosen]
        return out

    def step(self, members: list[int], obs: np.ndarray, next_obs: np.ndarray, actions: np.ndarray,
             rewards: np.ndarray, dones: np.ndarray, timeouts: np.ndarray) -> None:
        """Store one transition per member, count it, update targets that are due and take
        one gradient step for each member past ``learning_starts`` (run_episode's order)."""
        if not members:
            return
        index = np.asarray(members, dtype=np.int64)
        self.buffer.add(index, obs, next_obs, actions, rewards, dones, timeouts)
        self.num_timesteps[index] += 1
        due = index[self.num_timesteps[index] % max(self.target_update_interval, 1) == 0]
        self.net.update_target(due)
        learning = np.sort(index[self.num_timesteps[index] > self.learning_starts])
        if len(learning):
            _, batch = self.buffer.sample(learning, self.batch_size)
            losses = self.net.update(learning, batch)
            self.n_updates[learning] += 1
            for k, loss in zip(learning, losses, strict=True):
                self.losses[k].append(float(loss))


@dataclass(frozen=True)
class FleetRun:
    """One run of a fleet: what :func:`training.train` would get as arguments.

    :param setting: '1' (the AV learns against the rule pedestrian) or '2' (both learn).
    :param ped_noise: alpha_ped (training and evaluation).
    :param av_noise: alpha_AV (default 0.05, the paper's).
    :param seed: the run's seed, used as :func:`training.train` uses it (env, AV model seed,
        pedestrian seed + 10,000, evaluation seed + 1,000,000).
    :param out: the run directory.
    :param episodes: training episodes of this run (None: the fleet's ``episodes``).
    """

    setting: str
    ped_noise: float
    av_noise: float = 0.05
    seed: int = 0
    out: str | os.PathLike[str] = "run"
    episodes: int | None = None


@dataclass
class _RunState:
    run: FleetRun
    setting: Setting
    env: CrosswalkEnv
    agents: tuple[str, ...]
    members: dict[str, int]
    episodes: int
    run_dir: Path
    done: int = 0
    obs: dict[str, np.ndarray] = field(default_factory=dict)
    active: dict[str, bool] = field(default_factory=dict)
    stats: dict[str, dict[str, float]] = field(default_factory=dict)
    writers: dict[str, Any] = field(default_factory=dict)
    handles: dict[str, Any] = field(default_factory=dict)
    start_episode: bool = True

    def __getstate__(self) -> dict[str, Any]:
        """Pickled (fleet checkpoints) without the open log files."""
        return {**self.__dict__, "writers": {}, "handles": {}}

    @property
    def seeds(self) -> dict[str, int]:
        s = int(self.run.seed)
        return {"env": s, "av": s, "pedestrian": s + PEDESTRIAN_SEED_OFFSET, "evaluation": s + EVAL_SEED_OFFSET}


def _check_run(run: FleetRun) -> None:
    for name, value in (("ped_noise", run.ped_noise), ("av_noise", run.av_noise)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
            raise ValueError(f"FleetRun {name} must be a finite number >= 0; got {value!r}.")
    if isinstance(run.seed, bool) or not isinstance(run.seed, int) or run.seed < 0:
        raise ValueError(f"FleetRun seed must be an integer >= 0; got {run.seed!r}.")
    if run.episodes is not None and (isinstance(run.episodes, bool) or not isinstance(run.episodes, int)
                                     or run.episodes < 1):
        raise ValueError(f"FleetRun episodes must be an integer >= 1 or None; got {run.episodes!r}.")


class FleetTrainer:
    """Train the learners of many runs in lock-step (see the module docstring).

    :param runs: the runs (:class:`FleetRun` or mappings of its fields); settings 1 and 2 only.
    :param episodes: episodes per run where a run does not set its own (default 8,000).
    :param eval_episodes: episodes of each run's final evaluation with eta = 0.5 m (default
        10,000, as :func:`training.train`; 0 skips it and writes no eval.json).
    :param device: torch device, 'cpu' (default) or 'cuda'.
    :param progress: show one tqdm bar over the whole fleet (default True).
    :param progress_position: the bar's line (tqdm ``position``; default 0), for fleets trained
        side by side.
    :param overwrite: replace runs already in the run directories (only a run's own files).
    :param torch_threads: ``torch.set_num_threads`` (default 1); None leaves it.
    :param flush_denormals: flush subnormal floats to zero during each joint step (default
        True, the fleet's own choice: see :func:`flushed_denormals`; SB3 and ``train()`` do
        not). It changes no result above 1.2e-38; False leaves the CPU as it is.
    :param checkpoint: a file to keep the whole fleet's state in (default None: none). While
        :meth:`train` runs it is rewritten every ``checkpoint_every`` seconds (networks, Adam
        states, replay buffers, generators, counters and each run's environment mid-episode);
        it is deleted once the fleet has finished.
    :param checkpoint_every: seconds of training between checkpoints (default 600). An
        interrupt (Ctrl-C, SIGINT) also writes one before :meth:`train` stops.
    :param resume: continue from ``checkpoint`` if that file exists (else start afresh). The
        resumed fleet plays on exactly as the interrupted one would have (same logs, same
        weights); the runs, episodes and hyperparameters must be those the checkpoint was
        written with. The checkpoint is a pickle of the fleet's objects: resume it with the
        same version of this package, and load only your own.
    :param hyperparams: :class:`CrosswalkDQN` arguments for every learner (fleet-wide).
    :raises ValueError: for a bad run, setting, device or hyperparameter, or a run directory
        that already holds a run (without ``overwrite``).
    """

    def __init__(
        self,
        runs: Sequence[FleetRun | Mapping[str, Any]],
        episodes: int = 8_000,
        eval_episodes: int = 10_000,
        device: str = "cpu",
        progress: bool = True,
        overwrite: bool = False,
        torch_threads: int | None = 1,
        progress_position: int = 0,
        flush_denormals: bool = True,
        checkpoint: str | os.PathLike[str] | None = None,
        checkpoint_every: float = 600.0,
        resume: bool = False,
        **hyperparams: Any,
    ) -> None:
        if not runs:
            raise ValueError("A fleet needs at least one run.")
        if device not in DEVICES and not str(device).startswith("cuda:"):
            raise ValueError(f"device must be one of {list(DEVICES)}; got {device!r}.")
        if str(device).startswith("cuda") and not th.cuda.is_available():
            raise ValueError(f"device {device!r} asked for but torch sees no CUDA device; use 'cpu'.")
        for name, value, low in (("episodes", episodes, 1), ("eval_episodes", eval_episodes, 0)):
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ValueError(f"{name} must be an integer >= {low}; got {value!r}.")
        hyper = resolve_hyperparams(hyperparams)
        for key, wanted in _FIXED_ONE.items():
            if hyper[key] != wanted:
                raise ValueError(f"The fleet takes one gradient step per env step: {key} must be "
                                 f"{wanted}; got {hyper[key]!r}.")
        if isinstance(hyper["learning_rate"], bool) or not isinstance(hyper["learning_rate"], (int, float)):
            raise ValueError(f"The fleet needs a constant learning_rate (a number); got {hyper['learning_rate']!r}.")
        self.hyper = hyper
        self.episodes = episodes
        self.eval_episodes = eval_episodes
        self.device = str(device)
        self.progress = progress
        self.progress_position = int(progress_position)
        self.flush_denormals = bool(flush_denormals)
        if isinstance(checkpoint_every, bool) or not isinstance(checkpoint_every, (int, float)) or not (
                checkpoint_every > 0):
            raise ValueError(f"checkpoint_every must be a number of seconds > 0; got {checkpoint_every!r}.")
        if resume and checkpoint is None:
            raise ValueError("resume needs a checkpoint path to resume from.")
        if resume and overwrite:
            raise ValueError("resume and overwrite exclude each other: pick one.")
        self.checkpoint = None if checkpoint is None else Path(checkpoint)
        self.checkpoint_every = float(checkpoint_every)
        self.resume = bool(resume)
        self.seconds_before = 0.0  # training time of the sessions before a resumed checkpoint
        self.overwrite = overwrite
        if torch_threads is not None:
            th.set_num_threads(int(torch_threads))
        self.torch_threads = torch_threads
        self.runs: list[_RunState] = []
        members: dict[str, list[tuple[int, int, Any]]] = {"av": [], "pedestrian": []}
        seen_dirs: set[Path] = set()
        for i, spec in enumerate(runs):
            run = spec if isinstance(spec, FleetRun) else FleetRun(**dict(spec))
            _check_run(run)
            setting = get_setting(str(run.setting))
            if not setting.learners:
                raise ValueError(f"FleetRun {i}: setting {setting.name} has no learner; the fleet "
                                 "trains settings 1 and 2.")
            run_dir = Path(run.out).resolve()
            if run_dir in seen_dirs:
                raise ValueError(f"Two fleet runs write to the same directory {str(run.out)!r}.")
            seen_dirs.add(run_dir)
            env = make_training_env(setting, float(run.ped_noise), float(run.av_noise))
            state = _RunState(run=run, setting=setting, env=env, agents=tuple(setting.learners), members={},
                              episodes=run.episodes or episodes, run_dir=Path(run.out))
            for agent in state.agents:
                state.members[agent] = len(members[agent])
                space_obs = env.observation_space[AGENT_INDEX[agent]] if len(state.agents) > 1 else env.observation_space  # type: ignore[index]
                space_act = env.action_space[AGENT_INDEX[agent]] if len(state.agents) > 1 else env.action_space  # type: ignore[index]
                members[agent].append((i, state.seeds[agent], (space_obs, space_act)))
            self.runs.append(state)
        self.fleets: dict[str, _Learners] = {}
        for agent, entries in members.items():
            if entries:
                self.fleets[agent] = self._build(agent, entries)

    def _model(self, agent: str, seed: int, spaces: tuple[Any, Any]) -> CrosswalkDQN:
        return CrosswalkDQN(observation_space=spaces[0], action_space=spaces[1], agent=agent, seed=seed,
                            **self.hyper)

    def _build(self, agent: str, entries: list[tuple[int, int, Any]]) -> _Learners:
        h = self.hyper
        k = len(entries)
        obs_space, act_space = entries[0][2]
        n_actions = int(act_space.n)
        net = StackedDQN(k, int(np.prod(obs_space.shape)), n_actions, h, self.device)
        seeds = [seed for _, seed, _ in entries]
        for member, (_, seed, spaces) in enumerate(entries):
            model = self._model(agent, seed, spaces)  # the initial weights train() would get
            net.load_member(member, model)
            del model
        buffer = FleetReplayBuffer(k, int(h["buffer_size"]), net.obs_dim, int(h["n_steps"]),
                                   [float(h["gamma"])] * k, seeds, bool(h["combined_replay"]))
        probabilities = h["random_action_probabilities"]
        random_p = check_probabilities(
            RANDOM_ACTION_PROBABILITIES[agent] if probabilities is None else tuple(probabilities), n_actions
        )
        return _Learners(
            agent=agent, net=net, buffer=buffer, seeds=seeds,
            schedule=EpisodeEpsilonSchedule(int(h["random_episodes"]), int(h["epsilon_decay_end"]),
                                            float(h["exploration_final_eps"])),
            random_p=random_p, learning_starts=int(h["learning_starts"]),
            target_update_interval=int(h["target_update_interval"]), batch_size=int(h["batch_size"]),
            rngs=[np.random.default_rng([int(s), 0]) for s in seeds],
            num_timesteps=np.zeros(k, dtype=np.int64), episode_num=np.zeros(k, dtype=np.int64),
            n_updates=np.zeros(k, dtype=np.int64), losses=[[] for _ in range(k)],
        )

    # ------------------------------------------------------------ run directories

    def _config(self, state: _RunState) -> dict[str, Any]:
        run, agents = state.run, state.agents
        return {
            "setting": state.setting.name,
            "description": state.setting.description,
            "ped_noise": float(run.ped_noise),
            "av_noise": float(run.av_noise),
            "seed": int(run.seed),
            "seeds": {k: v for k, v in state.seeds.items() if k in ("env", "evaluation", *agents)},
            "episodes": state.episodes,
            "learners": list(agents),
            "hyperparameters": _json_safe(self.hyper),
            "env_config": _json_safe(dict(state.env.config)),
            "checkpoint_every": None,
            "eval_episodes": self.eval_episodes,
            "eval_collision_margin": state.setting.eval_collision_margin,
            "torch_threads": self.torch_threads,
            "trainer": "fleet",
            "fleet": {"runs": len(self.runs), "device": self.device,
                      "members": {a: f.net.members for a, f in self.fleets.items()}},
            "versions": _versions(),
            "command": sys.argv,
        }

    def open_runs(self) -> None:
        """Create (or, with ``overwrite``, clear) every run directory, write its config.json,
        status.json and CSV log headers; :meth:`train` calls it, :meth:`step` needs it."""
        for state in self.runs:
            state.run_dir.mkdir(parents=True, exist_ok=True)
            _prepare_run_dir(state.run_dir, resume=False, overwrite=self.overwrite)
        for state in self.runs:
            _write_json(state.run_dir / "config.json", self._config(state))
            _write_json(state.run_dir / "status.json",
                        {"episodes_done": 0, "episodes": state.episodes, "finished": False})
            for agent in state.agents:
                handle = (state.run_dir / f"{agent}_log.csv").open("w", newline="", encoding="utf-8")
                state.handles[agent] = handle
                state.writers[agent] = csv.writer(handle)
                state.writers[agent].writerow(LOG_COLUMNS)

    # ------------------------------------------------------------ the loop

    def _start_episode(self, state: _RunState) -> None:
        env = state.env
        env.reset(seed=state.seeds["env"] if state.done == 0 else None)
        for agent in state.agents:
            fleet, k = self.fleets[agent], state.members[agent]
            state.obs[agent] = env.observe_agent(agent)
            state.active[agent] = True
            state.stats[agent] = {"ret": 0.0, "length": 0,
                                  "epsilon": fleet.schedule(int(fleet.episode_num[k]))}
            fleet.losses[k] = []
        state.start_episode = False

    def _end_episode(self, state: _RunState, truncated: bool) -> None:
        env = state.env
        for agent in state.agents:
            fleet, k = self.fleets[agent], state.members[agent]
            fleet.episode_num[k] += 1
            losses = fleet.losses[k]
            record = EpisodeRecord(
                episode=state.done, ret=state.stats[agent]["ret"], length=int(state.stats[agent]["length"]),
                collision=bool(env.collision),
                arrived=bool(env.av.arrived if agent == "av" else env.pedestrian.arrived),
                timeout=bool(truncated), epsilon=state.stats[agent]["epsilon"],
                mean_loss=float(np.mean(losses)) if losses else None,
                timesteps=int(fleet.num_timesteps[k]),
            )
            state.writers[agent].writerow(record.row())
        state.done += 1
        state.start_episode = True

    def step(self) -> int:
        """One joint step of every unfinished run; returns how many episodes ended."""
        with flushed_denormals(self.flush_denormals):
            return self._joint_step()

    def _joint_step(self) -> int:
        live = [s for s in self.runs if s.done < s.episodes]
        for state in live:
            if state.start_episode:
                self._start_episode(state)
        actions: dict[tuple[int, str], int] = {}
        for agent, fleet in self.fleets.items():
            acting = [(i, s) for i, s in enumerate(live) if agent in s.agents and s.active[agent]]
            if not acting:
                continue
            members = [s.members[agent] for _, s in acting]
            obs = np.stack([s.obs[agent] for _, s in acting]).astype(np.float32)
            chosen = fleet.act(members, obs)
            for (i, _), a in zip(acting, chosen, strict=True):
                actions[(i, agent)] = int(a)
        transitions: dict[str, list[tuple[Any, ...]]] = {agent: [] for agent in self.fleets}
        ended = []
        for i, state in enumerate(live):
            both = state.env.config["controlled"] == "both"
            if both:
                joint: Any = (actions.get((i, "av"), 0), actions.get((i, "pedestrian"), 0))
            else:
                joint = actions.get((i, state.agents[0]), 0)
            _, _, terminated, truncated, info = state.env.step(joint)
            for agent in state.agents:
                if not state.active[agent]:
                    continue
                index = AGENT_INDEX[agent]
                reward = float(info["agents_rewards"][index])
                agent_terminal = bool(info["agents_terminated"][index])
                agent_truncated = bool(truncated) and not agent_terminal
                next_obs = state.env.observe_agent(agent)
                transitions[agent].append((state.members[agent], state.obs[agent], next_obs, actions[(i, agent)],
                                           reward, agent_terminal or agent_truncated, agent_truncated))
                state.stats[agent]["ret"] += reward
                state.stats[agent]["length"] += 1
                state.obs[agent] = next_obs
                if agent_terminal:
                    state.active[agent] = False
            if terminated or truncated:
                ended.append((state, bool(truncated)))
        for agent, rows in transitions.items():
            if not rows:
                continue
            cols = list(zip(*rows, strict=True))  # member, obs, next_obs, action, reward, done, timeout
            self.fleets[agent].step(
                [int(m) for m in cols[0]], np.stack(cols[1]).astype(np.float32),
                np.stack(cols[2]).astype(np.float32), np.asarray(cols[3], dtype=np.int64),
                np.asarray(cols[4], dtype=np.float32), np.asarray(cols[5], dtype=np.float32),
                np.asarray(cols[6], dtype=np.float32),
            )
        for state, truncated in ended:
            self._end_episode(state, truncated)
        return len(ended)

    def train(self) -> list[TrainingResult]:
        """Train every run to its episodes, save its models and evaluation; one result per run.

        With ``resume`` and an existing ``checkpoint``, continues from it; with a
        ``checkpoint``, saves one every ``checkpoint_every`` seconds."""
        if self.resume and self.checkpoint is not None and self.checkpoint.is_file():
            self.load_checkpoint(self.checkpoint)
        else:
            self.open_runs()
        total = sum(s.episodes for s in self.runs)
        bar = tqdm(total=total, initial=sum(s.done for s in self.runs), disable=not self.progress, unit="ep",
                   dynamic_ncols=True, position=self.progress_position,
                   desc=f"fleet of {sum(f.net.members for f in self.fleets.values())} learners")
        start = time.perf_counter()
        with contextlib.ExitStack() as stack:
            # with a checkpoint, an interrupt waits for the joint step to end (a checkpoint of
            # a half-done step could not be resumed exactly)
            interrupted = stack.enter_context(deferred_interrupt()) if self.checkpoint else [False]
            self._train_loop(bar, start, interrupted)
        session = time.perf_counter() - start
        until = time.time()  # when the training ended (before the evaluations)
        results = [self._finish(state, session, until) for state in self.runs]
        if self.checkpoint is not None:
            self.checkpoint.unlink(missing_ok=True)
        return results

    def _train_loop(self, bar: Any, start: float, interrupted: list[bool]) -> None:
        """Joint steps until every run is done; checkpoints when due and on an interrupt."""
        last_checkpoint = start
        try:
            while any(s.done < s.episodes for s in self.runs):
                ended = self.step()
                if ended:
                    bar.update(ended)
                    bar.set_postfix(slowest=min(s.done for s in self.runs), refresh=False)
                due = time.perf_counter() - last_checkpoint >= self.checkpoint_every
                if self.checkpoint is not None and (due or interrupted[0]):
                    self.save_checkpoint(self.checkpoint, self.seconds_before + time.perf_counter() - start)
                    last_checkpoint = time.perf_counter()
                if interrupted[0]:  # Ctrl-C, now between two joint steps: checkpointed, stop
                    raise KeyboardInterrupt
        finally:
            bar.close()
            self._close_logs()

    def _close_logs(self) -> None:
        for state in self.runs:
            for handle in state.handles.values():
                handle.close()
            state.handles, state.writers = {}, {}

    # ------------------------------------------------------------ checkpoints

    def _fingerprint(self) -> dict[str, Any]:
        """What a checkpoint must have been written with to be resumed by this trainer. A run
        is known by its directory's name, not its path, so that a sweep directory moved or
        copied elsewhere (another machine) resumes its fleets."""
        return _json_safe({
            "runs": [{"setting": str(s.run.setting), "ped_noise": float(s.run.ped_noise),
                      "av_noise": float(s.run.av_noise), "seed": int(s.run.seed), "out": s.run_dir.name,
                      "episodes": s.episodes} for s in self.runs],
            "hyperparams": self.hyper, "eval_episodes": self.eval_episodes,
        })

    @staticmethod
    def _by_name(fingerprint: Mapping[str, Any]) -> dict[str, Any]:
        """``fingerprint`` with each run's directory as its name (checkpoints written before
        this version hold the whole path)."""
        runs = fingerprint.get("runs")
        if not isinstance(runs, list):
            return dict(fingerprint)
        return {**fingerprint, "runs": [{**run, "out": Path(str(run.get("out", ""))).name}
                                        if isinstance(run, dict) else run for run in runs]}

    def save_checkpoint(self, path: str | os.PathLike[str], seconds: float = 0.0) -> None:
        """Write the whole fleet's state to ``path`` (atomically: a temporary file, then a
        rename), and each run's status.json with its episodes so far.

        :param path: the checkpoint file.
        :param seconds: training time so far (all sessions), carried on by a resumed fleet
            into the runs' ``train_seconds``.
        """
        path = Path(path)
        for state in self.runs:
            for handle in state.handles.values():
                handle.flush()  # the logs hold exactly the episodes the checkpoint has seen
        payload = {"format": CHECKPOINT_FORMAT, "fingerprint": self._fingerprint(), "fleets": self.fleets,
                   "runs": self.runs, "seconds": float(seconds)}
        path.parent.mkdir(parents=True, exist_ok=True)
        partial = path.with_name(path.name + ".partial")
        th.save(payload, partial)
        os.replace(partial, path)
        for state in self.runs:
            _write_json(state.run_dir / "status.json", {
                "episodes_done": state.done, "episodes": state.episodes, "finished": False,
                "trainer": "fleet", "checkpoint": str(path.resolve()),
            })

    def load_checkpoint(self, path: str | os.PathLike[str]) -> None:
        """Continue from the checkpoint at ``path``: every member, generator and environment
        as they were when it was written, and each run's logs cut back to its episodes then.

        :raises CheckpointMismatch: (a ValueError) if the checkpoint was written for other
            runs, episodes or hyperparameters, or by another version of its format.
        """
        payload = th.load(Path(path), map_location=self.device, weights_only=False)
        if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
            raise CheckpointMismatch(f"{str(path)!r} is not a fleet checkpoint of format {CHECKPOINT_FORMAT}.")
        ours, theirs = self._fingerprint(), self._by_name(payload["fingerprint"])
        if ours != theirs:
            different = sorted(key for key in ours if ours[key] != theirs.get(key))
            raise CheckpointMismatch(f"The checkpoint {str(path)!r} was written for a different fleet ({', '.join(different)} "
                             "differ); resume it with the same runs and hyperparameters, or start afresh.")
        self.fleets = payload["fleets"]
        for fleet in self.fleets.values():
            fleet.net.device = th.device(self.device)
        for state, saved in zip(self.runs, payload["runs"], strict=True):
            for name in ("env", "done", "obs", "active", "stats", "start_episode"):
                setattr(state, name, getattr(saved, name))
            for agent in state.agents:
                log_path = state.run_dir / f"{agent}_log.csv"
                with log_path.open(newline="", encoding="utf-8") as handle:
                    rows = list(csv.reader(handle))
                if len(rows) < 1 + state.done:
                    raise ValueError(f"{str(log_path)!r} holds {len(rows) - 1} episodes, fewer than the "
                                     f"checkpoint's {state.done}: the run directory was changed.")
                handle = log_path.open("w", newline="", encoding="utf-8")
                state.handles[agent] = handle
                state.writers[agent] = csv.writer(handle)
                state.writers[agent].writerows(rows[: 1 + state.done])
        self.seconds_before = float(payload["seconds"])

    def member_model(self, agent: str, member: int, spaces: tuple[Any, Any] | None = None) -> CrosswalkDQN:
        """Member ``member`` of the ``agent`` fleet as a :class:`CrosswalkDQN` (weights, Adam
        state, counters and generator states copied in; the replay buffer is not)."""
        fleet = self.fleets[agent]
        state = next(s for s in self.runs if s.members.get(agent) == member)
        if spaces is None:
            env = state.env
            both = len(state.agents) > 1
            spaces = (env.observation_space[AGENT_INDEX[agent]] if both else env.observation_space,  # type: ignore[index]
                      env.action_space[AGENT_INDEX[agent]] if both else env.action_space)  # type: ignore[index]
        model = self._model(agent, fleet.seeds[member], spaces)
        fleet.net.export_member(member, model)
        model.num_timesteps = int(fleet.num_timesteps[member])
        model._n_calls = int(fleet.num_timesteps[member])
        model._episode_num = int(fleet.episode_num[member])
        model._n_updates = int(fleet.n_updates[member])
        model.exploration_rate = model.current_epsilon()
        model.exploration_rng.bit_generator.state = fleet.rngs[member].bit_generator.state
        model.replay_buffer.rng.bit_generator.state = fleet.buffer.rngs[member].bit_generator.state  # type: ignore[union-attr]
        return model

    def _finish(self, state: _RunState, session: float, until: float) -> TrainingResult:
        run_dir = state.run_dir
        paths = {}
        for agent in state.agents:
            model = self.member_model(agent, state.members[agent])
            paths[agent] = run_dir / f"{agent}.zip"
            model.save(paths[agent])
        evaluation = None
        if self.eval_episodes > 0:
            from highway_crosswalk.evaluation.evaluator import evaluate

            result = evaluate(
                state.setting.name, ped_noise=float(state.run.ped_noise), av_noise=float(state.run.av_noise),
                episodes=self.eval_episodes, seed=state.seeds["evaluation"], av_model=str(paths["av"]),
                ped_model=str(paths["pedestrian"]) if "pedestrian" in paths else None, progress=False,
            )
            evaluation = result.to_dict()
            _write_json(run_dir / "eval.json", evaluation)
        _write_json(run_dir / "status.json", {
            "episodes_done": state.done, "episodes": state.episodes, "finished": True,
            "timesteps": {a: int(self.fleets[a].num_timesteps[state.members[a]]) for a in state.agents},
            "last_session_seconds": round(session, 1), "trainer": "fleet",
            # the whole fleet's training time, over all its sessions, and when it ended
            "train_seconds": round(self.seconds_before + session, 1), "trained_until": round(until, 1),
        })
        return TrainingResult(run_dir, state.done, paths, evaluation, finished=True)


def train_fleet(
    runs: Sequence[FleetRun | Mapping[str, Any]],
    episodes: int = 8_000,
    eval_episodes: int = 10_000,
    device: str = "cpu",
    progress: bool = True,
    overwrite: bool = False,
    torch_threads: int | None = 1,
    progress_position: int = 0,
    flush_denormals: bool = True,
    checkpoint: str | os.PathLike[str] | None = None,
    checkpoint_every: float = 600.0,
    resume: bool = False,
    **hyperparams: Any,
) -> list[TrainingResult]:
    """Train ``runs`` as one fleet and write each run directory; see :class:`FleetTrainer`
    for the arguments (same names, same defaults). Returns one
    :class:`~highway_crosswalk.training.sb3.TrainingResult` per run, in order."""
    trainer = FleetTrainer(runs, episodes=episodes, eval_episodes=eval_episodes, device=device,
                           progress=progress, overwrite=overwrite, torch_threads=torch_threads,
                           progress_position=progress_position, flush_denormals=flush_denormals,
                           checkpoint=checkpoint, checkpoint_every=checkpoint_every, resume=resume,
                           **hyperparams)
    return trainer.train()


def _parse_floats(text: str) -> list[float]:
    try:
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers; got {text!r}") from None


def _parse_ints(text: str) -> list[int]:
    try:
        return [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers; got {text!r}") from None


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m highway_crosswalk.training.fleet.trainer``: train settings x alpha_ped x seeds as one
    fleet into OUT/s<setting>_ped<alpha>_seed<seed> (hyperparameters: the defaults).

    :param argv: command-line arguments (default: ``sys.argv[1:]``).
    """
    parser = argparse.ArgumentParser(prog="python -m highway_crosswalk.training.fleet.trainer", description=main.__doc__)
    parser.add_argument("--settings", default="1", help="comma-separated settings among 1,2 (default 1)")
    parser.add_argument("--ped-noise", type=_parse_floats, default=[0.0], help="alpha_ped values (default 0.0)")
    parser.add_argument("--av-noise", type=float, default=0.05, help="alpha_AV (default 0.05)")
    parser.add_argument("--seeds", type=_parse_ints, default=[0], help="seeds (default 0)")
    parser.add_argument("--episodes", type=int, default=8_000, help="episodes per run (default 8000)")
    parser.add_argument("--eval-episodes", type=int, default=10_000, help="evaluation episodes (default 10000)")
    parser.add_argument("--device", choices=DEVICES, default="cpu", help="torch device (default cpu)")
    parser.add_argument("--out", default="fleet", help="parent directory of the runs (default fleet)")
    parser.add_argument("--overwrite", action="store_true", help="replace existing runs")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    runs = [
        FleetRun(setting=s.strip(), ped_noise=p, av_noise=args.av_noise, seed=seed,
                 out=Path(args.out) / f"s{s.strip()}_ped{p:g}_seed{seed}")
        for s in args.settings.split(",") for p in args.ped_noise for seed in args.seeds
    ]
    try:
        results = train_fleet(runs, episodes=args.episodes, eval_episodes=args.eval_episodes, device=args.device,
                              progress=not args.no_progress, overwrite=args.overwrite)
    except ValueError as error:
        parser.error(str(error))
    for result in results:
        print(result.run_dir)
    return 0


__all__ = ["ADAM_BETAS", "ADAM_EPS", "CHECKPOINT_FORMAT", "DEVICES", "CheckpointMismatch", "FleetRun", "FleetTrainer", "StackedDQN", "train_fleet"]

if __name__ == "__main__":
    raise SystemExit(main())
