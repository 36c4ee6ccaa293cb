"""The stacked networks of a fleet: the Q-networks of K members of one agent kind as one
batched computation.

:class:`StackedDQN` holds the K Q-networks of one agent kind (the AV fleet: 6 actions; the
pedestrian fleet: 2 actions) as stacked weights ``[K, in, out]`` (online and target copies).
One update step computes each member's double-DQN (or plain max) n-step target and its
Huber(delta) loss averaged over its batch, back-propagates it by hand through the MLP (the
products autograd would run, as batched matrix products), clips the member's own global
gradient norm as ``torch.nn.utils.clip_grad_norm_`` (coefficient ``max_norm / (norm + 1e-6)``
clamped to 1) and applies Adam (SB3's default: betas (0.9, 0.999), eps 1e-8, no weight decay)
with the member's own step count: torch's fused Adam kernel (what ``Adam(fused=True)`` runs)
on ranges of members, or, where that kernel is missing, the same formula vectorised over
members. Only the members that learn this step are touched; the others stay bit-identical
(they get a zero loss weight, or where at most half the members learn they are not computed
at all, and are left out of the Adam step).

A member's arithmetic is that of a :class:`~highway_crosswalk.agents.dqn.CrosswalkDQN`
update (``train(gradient_steps=1)``): same initial weights (copied in from a ``CrosswalkDQN``
built with the member's seed), same order of operations; only the float rounding of batched
matrix products differs (about 1e-7).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch as th
from torch import nn

from highway_crosswalk.agents import targets
from highway_crosswalk.agents.dqn import CrosswalkDQN
from highway_crosswalk.training.fleet.buffer import FleetSamples
from highway_crosswalk.training.fleet.numerics import equal_runs, value_groups
from highway_crosswalk.training.options import PRECISIONS  # noqa: F401 - re-exported

#: Adam's constants as SB3 builds DQN's optimizer (torch defaults; SB3 passes only lr).
ADAM_BETAS = (0.9, 0.999)
ADAM_EPS = 1e-8
#: torch.nn.utils.clip_grad_norm_'s guard in clip_coef = max_norm / (norm + 1e-6).
CLIP_EPS = 1e-6
#: Hyperparameters that shape a stack's networks and update: its members share them.
NETWORK_KEYS = ("net_arch", "dueling", "double_q", "huber_delta")
#: Elements per member that let torch's fused Adam take several members' slices of a tensor
#: in one piece and still round each member as it rounds one alone (a multiple of the CPU
#: kernel's vector width, 16 floats with AVX-512, with room to spare).
_ADAM_BLOCK = 64
#: An update where at most this share of the members learn computes only them (their weights
#: gathered, their gradients put back); above it the idle members run along with a zero
#: loss weight, since the gathers would cost what they save (benchmarks/fleet_arithmetic.py).
_GATHER_SHARE = 0.5


def _same(value: Any) -> Any:
    """A stack key's value as compared across members: a number (a huber_delta) only as
    "a number", None and the other keys as they are."""
    is_number = isinstance(value, (int, float)) and not isinstance(value, bool)
    return "number" if is_number else value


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
    :param hyper: resolved hyperparameters
        (:func:`~highway_crosswalk.agents.hyperparams.resolve_hyperparams`): one set for every
        member, or one per member. Members may differ in ``learning_rate``, ``max_grad_norm``,
        ``tau``, ``advantage_learning`` and ``huber_delta`` (a number for all, or None for
        all); the keys of
        :data:`NETWORK_KEYS` shape the stack and must be the same.
    :param device: torch device ('cpu' or 'cuda').
    :param precision: 'fp32' (default: every product in float32, a member's update that of a
        ``CrosswalkDQN`` up to float rounding) or 'bf16': the update's matrix products (the
        forward passes of the online and target networks and the backward pass) take
        bfloat16 copies of the weights and activations, for the CPU's bfloat16 matrix units
        (AMX, AVX512-BF16) or a GPU's; the products accumulate in float32 inside the kernels,
        and the master weights, gradients, the loss, the norm clip and Adam stay float32.
        Acting (:meth:`greedy`) is float32 in both.
    """

    #: Use torch's fused Adam kernel where it exists (else the vectorised single-tensor formula).
    fused_adam: bool = True
    #: The update's precision (the class value: stacks pickled before precision existed).
    precision: str = "fp32"
    #: Whether the bfloat16 copy of the target weights (bf16) is that of ``target`` now.
    _target_low_fresh: bool = False
    #: Each member's advantage-learning alpha, or None where every member's is 0 (the class
    #: value: stacks pickled before advantage learning existed).
    advantage_alphas: np.ndarray | None = None

    def __init__(
        self,
        members: int,
        obs_dim: int,
        n_actions: int,
        hyper: Mapping[str, Any] | Sequence[Mapping[str, Any]],
        device: str | th.device = "cpu",
        precision: str = "fp32",
    ) -> None:
        if precision not in PRECISIONS:
            raise ValueError(f"Unknown precision {precision!r}; allowed: {list(PRECISIONS)}.")
        self.precision = precision
        self.members = int(members)
        self.obs_dim = int(obs_dim)
        self.n_actions = int(n_actions)
        self.device = th.device(device)
        hypers = [hyper] * self.members if isinstance(hyper, Mapping) else list(hyper)
        if len(hypers) != self.members:
            raise ValueError(f"{len(hypers)} hyperparameter sets for {self.members} members.")
        first = hypers[0]
        for key in NETWORK_KEYS:
            if any(_same(h[key]) != _same(first[key]) for h in hypers):
                raise ValueError(
                    f"The members of one stack share {key}; got {[h[key] for h in hypers]}."
                )
        self.net_arch = [int(h) for h in first["net_arch"]]
        self.dueling = bool(first["dueling"])
        self.double_q = bool(first["double_q"])
        # per member: None (squared error) for all, or each member's delta
        self.huber_deltas = (
            None
            if first["huber_delta"] is None
            else np.array([float(h["huber_delta"]) for h in hypers])
        )
        self.learning_rates = np.array([float(h["learning_rate"]) for h in hypers])
        self.max_grad_norms = np.array([float(h["max_grad_norm"]) for h in hypers])
        self.taus = np.array([float(h["tau"]) for h in hypers])
        alphas = np.array([float(h.get("advantage_learning", 0.0)) for h in hypers])
        self.advantage_alphas = alphas if alphas.any() else None
        sizes = [self.obs_dim, *self.net_arch]
        self.head_outputs = self.n_actions + 1 if self.dueling else self.n_actions
        self.layer_shapes = [
            *((sizes[i], sizes[i + 1]) for i in range(len(self.net_arch))),
            (sizes[-1], self.head_outputs),
        ]
        self.online = self._zeros()
        self.target = self._zeros()
        self.exp_avg = self._zeros()
        self.exp_avg_sq = self._zeros()
        self.grads = self._zeros()
        self.adam_steps = np.zeros(
            self.members, dtype=np.int64
        )  # per member, as torch's Adam "step"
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
        state["_target_low_fresh"] = False
        return state

    def _zeros(self) -> list[th.Tensor]:
        k = self.members
        return [
            th.zeros(shape, device=self.device)
            for fan_in, fan_out in self.layer_shapes
            for shape in ((k, fan_in, fan_out), (k, 1, fan_out))
        ]

    # ------------------------------------------------------------ weights in and out

    def load_member(self, k: int, model: CrosswalkDQN) -> None:
        """Copy ``model`` 's online and target weights into member ``k``."""
        self._target_low_fresh = False
        shapes = [
            tuple(weight.shape[::-1]) for weight, _ in _layers(model.policy.q_net, self.dueling)
        ]
        if shapes != self.layer_shapes:
            raise ValueError(
                f"Model layers {shapes} do not match the fleet's {self.layer_shapes} "
                "(net_arch, dueling and the action count must be the same)."
            )
        with th.no_grad():
            for params, net in (
                (self.online, model.policy.q_net),
                (self.target, model.policy.q_net_target),
            ):
                for i, (weight, bias) in enumerate(_layers(net, self.dueling)):
                    params[2 * i][k] = weight.detach().T.to(self.device)
                    params[2 * i + 1][k, 0] = bias.detach().to(self.device)

    def _member_tensors(self, tensors: Sequence[th.Tensor], k: int) -> list[th.Tensor]:
        """Member ``k`` of ``tensors`` (a parameter set) in the shapes and order of
        :func:`_parameters` (the dueling head split back into value and advantage)."""
        out = [
            t[k].T if i % 2 == 0 else t[k, 0] for i, t in enumerate(tensors)
        ]  # [out, in] / [out]
        if self.dueling:
            weight, bias = out[-2:]
            out[-2:] = [weight[:1], bias[:1], weight[1:], bias[1:]]
        return out

    def export_member(self, k: int, model: CrosswalkDQN) -> None:
        """Write member ``k`` 's weights and Adam state into ``model`` (built with the same
        spaces and hyperparameters)."""
        with th.no_grad():
            for tensors, net in (
                (self.online, model.policy.q_net),
                (self.target, model.policy.q_net_target),
            ):
                for param, value in zip(
                    _parameters(net, self.dueling), self._member_tensors(tensors, k), strict=True
                ):
                    param.copy_(value.cpu())
        if self.adam_steps[k] > 0:
            optimizer = model.policy.optimizer
            moments = (
                self._member_tensors(self.exp_avg, k),
                self._member_tensors(self.exp_avg_sq, k),
            )
            for param, m, v in zip(
                _parameters(model.policy.q_net, self.dueling), *moments, strict=True
            ):
                optimizer.state[param] = {
                    "step": th.tensor(float(self.adam_steps[k])),
                    "exp_avg": m.cpu().clone(),
                    "exp_avg_sq": v.cpu().clone(),
                }

    # ------------------------------------------------------------ forward

    def _scratch(self, tag: str, shape: tuple[int, ...], dtype: th.dtype = th.float32) -> th.Tensor:
        """A kept work array of ``shape`` named ``tag`` (reused from update to update, rather
        than allocating the large activations afresh each time)."""
        buffer = self._scratches.get(tag)
        if (
            buffer is None
            or buffer.dtype != dtype
            or buffer.shape[1:] != shape[1:]
            or buffer.shape[0] < shape[0]
        ):
            # room for every member: the leading rows serve any subset of them
            rows = max(shape[0], self.members)
            buffer = self._scratches[tag] = th.empty(
                (rows, *shape[1:]), dtype=dtype, device=self.device
            )
        return buffer[: shape[0]]

    def _low(self, tensors: Sequence[th.Tensor], tag: str) -> list[th.Tensor]:
        """``tensors`` in the products' precision: themselves in fp32, bfloat16 copies in
        kept work arrays in bf16."""
        if self.precision == "fp32":
            return list(tensors)
        return [
            self._scratch(f"{tag}{i}", tuple(t.shape), th.bfloat16).copy_(t)
            for i, t in enumerate(tensors)
        ]

    def _target_low(self, index: th.Tensor | None) -> list[th.Tensor]:
        """The target weights in bfloat16 (of the members ``index``; None: all), from a copy
        of the whole target kept until the target changes (every ``target_update_interval``
        steps with a hard copy), rather than converted at every update."""
        if not self._target_low_fresh:
            for i, t in enumerate(self.target):
                self._scratch(f"target_low_all{i}", tuple(t.shape), th.bfloat16).copy_(t)
            self._target_low_fresh = True
        whole = [self._scratches[f"target_low_all{i}"] for i in range(len(self.target))]
        return whole if index is None else self._gather(whole, index, "target_low_rows")

    def _forward(
        self, params: Sequence[th.Tensor], obs: th.Tensor, tag: str | None = None
    ) -> tuple[th.Tensor, list[th.Tensor]]:
        """The head's outputs [M, N, head_outputs] of the M members whose parameters are
        ``params`` (tensors [M, ...]) for observations ``obs`` [M, N, obs_dim], and every
        layer's input (obs first). With a ``tag``, the hidden activations are kept work arrays
        of that name (valid until the next forward with the same tag)."""
        inputs = [obs]
        h = obs
        m, rows = obs.shape[:2]
        for i, width in enumerate(self.net_arch):
            out = None if tag is None else self._scratch(f"{tag}{i}", (m, rows, width), h.dtype)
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
            if self.precision == "fp32":  # (bf16: gathered from the kept bf16 copy)
                target = self._gather(self.target, index, "target_params")
            grads = [
                self._scratch(f"grads{i}", (len(members), *g.shape[1:]))
                for i, g in enumerate(self.grads)
            ]
        elif not everyone:
            # Every member runs through the batched computation; those not learning get an
            # all-zero batch, a zero loss weight (hence a zero gradient) and are left out of
            # the Adam step, so their parameters and moments stay exactly as they are.
            batch = FleetSamples(
                *(
                    self._scatter(members, getattr(batch, name))
                    for name in (
                        "observations",
                        "actions",
                        "next_observations",
                        "dones",
                        "rewards",
                        "discounts",
                    )
                )
            )
        learns = np.zeros(k, dtype=bool)
        learns[members] = True
        rows = members if gathered else np.arange(k)  # the members of the computed rows
        dev = self.device
        obs = th.as_tensor(batch.observations, device=dev)
        next_obs = th.as_tensor(batch.next_observations, device=dev)
        low = th.bfloat16 if self.precision == "bf16" else obs.dtype  # the products' dtype
        actions = th.as_tensor(batch.actions, device=dev)[:, :, None]
        rewards = th.as_tensor(batch.rewards, device=dev)[:, :, None]
        dones = th.as_tensor(batch.dones, device=dev)[:, :, None]
        discounts = th.as_tensor(batch.discounts, device=dev)[:, :, None]
        n = obs.shape[1]
        with th.no_grad():
            # the online network on the batch and (double DQN) its next observations at once
            online_in = (th.cat([obs, next_obs], dim=1) if self.double_q else obs).to(low)
            online_low = self._low(online, "online_low")
            head, inputs = self._forward(online_low, online_in, "online")
            online_q = self._combine(head.float())  # each row on its own: both halves at once
            target_low = (
                target
                if self.precision == "fp32"
                else self._target_low(index if gathered else None)
            )
            alphas = None if self.advantage_alphas is None else self.advantage_alphas[rows]
            # advantage learning: the target network on the batch too, beside the next states
            target_in = next_obs if alphas is None else th.cat([next_obs, obs], dim=1)
            target_head = self._forward(target_low, target_in.to(low), "target")
            target_all = self._combine(target_head[0].float())
            next_q_target = target_all if alphas is None else target_all[:, :n]
            target_q = targets.td_target(
                rewards,
                dones,
                discounts,
                next_q_target,
                next_q_online=online_q[:, n:] if self.double_q else None,
                q_target_here=None if alphas is None else target_all[:, n:],
                actions=actions,
                alpha=0.0
                if alphas is None
                else th.as_tensor(alphas, dtype=target_all.dtype, device=dev)[:, None, None],
            )
            current_q = th.gather(online_q[:, :n], dim=2, index=actions)
            deltas = None if self.huber_deltas is None else self.huber_deltas[rows]
            elementwise = self._elementwise_loss(current_q, target_q, deltas)
            losses = elementwise.mean(dim=(1, 2))  # the batch mean of each member computed
            weights = (
                None if everyone or gathered else th.as_tensor(learns, dtype=obs.dtype, device=dev)
            )
            self._backward(
                online_low, grads, inputs, n, actions, current_q - target_q, weights, deltas
            )
            self._clip(grads, self.max_grad_norms[rows])
            if gathered:
                for full, part in zip(self.grads, grads, strict=True):
                    full.index_copy_(0, index, part)
            self._adam(learns)
        return losses.cpu().numpy() if gathered else losses.cpu().numpy()[members]

    def _by_value(self, values: np.ndarray) -> list[tuple[float, th.Tensor | None]]:
        """:func:`value_groups` of ``values`` with the rows as an index tensor (None: all)."""
        groups = value_groups(values)
        if len(groups) == 1:
            return [(groups[0][0], None)]
        return [(value, th.as_tensor(rows, device=self.device)) for value, rows in groups]

    def _elementwise_loss(
        self, current_q: th.Tensor, target_q: th.Tensor, deltas: np.ndarray | None
    ) -> th.Tensor:
        """Each row's loss terms: Huber with its member's delta, or the squared error."""
        if deltas is None:
            return targets.elementwise_loss(current_q, target_q, None)
        out = th.empty_like(current_q)
        for delta, index in self._by_value(deltas):
            if index is None:
                return targets.elementwise_loss(current_q, target_q, delta)
            out[index] = targets.elementwise_loss(current_q[index], target_q[index], delta)
        return out

    def _gather(self, tensors: Sequence[th.Tensor], index: th.Tensor, tag: str) -> list[th.Tensor]:
        """Members ``index`` of ``tensors`` (a parameter set), copied into kept work arrays."""
        return [
            th.index_select(
                t, 0, index, out=self._scratch(f"{tag}{i}", (len(index), *t.shape[1:]), t.dtype)
            )
            for i, t in enumerate(tensors)
        ]

    def _backward(
        self,
        params: Sequence[th.Tensor],
        grads: Sequence[th.Tensor],
        inputs: list[th.Tensor],
        n: int,
        actions: th.Tensor,
        error: th.Tensor,
        weights: th.Tensor | None,
        deltas: np.ndarray | None = None,
    ) -> None:
        """Gradients of each member's batch-mean loss (times ``weights`` [M]; None: 1) into
        ``grads``: the loss derivative at the taken action, through the head, then back through
        the MLP (the ReLU passes where its output is > 0, as torch's ReLU backward).

        :param params: the members' online parameters (tensors [M, ...]).
        :param grads: their gradients (tensors [M, ...]), written.
        :param inputs: each layer's input in the online forward, rows ``:n`` being the batch.
        :param n: the batch size.
        :param actions: taken actions [M, n, 1].
        :param error: Q(s, a) - target [M, n, 1].
        :param deltas: each row's Huber delta [M] (None: the squared error).
        """
        if deltas is None:
            d_q = error * (2.0 / n)  # d/dq of mean((q - y)^2)
        else:
            d_q = th.empty_like(error)
            for limit, index in self._by_value(deltas):  # torch's Huber backward
                if index is None:
                    d_q = error.clamp(-limit, limit) / n
                else:
                    d_q[index] = error[index].clamp(-limit, limit) / n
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
            if x.dtype == th.float32:
                th.bmm(x.transpose(1, 2), delta, out=grads[2 * i])
                th.sum(delta, dim=1, keepdim=True, out=grads[2 * i + 1])
            else:  # bf16: the product in bfloat16, the gradients kept in float32
                grads[2 * i + 1].copy_(delta.sum(dim=1, keepdim=True, dtype=th.float32))
                delta = delta.to(x.dtype)
                product = self._scratch(f"grad_low{i}", tuple(grads[2 * i].shape), x.dtype)
                grads[2 * i].copy_(th.bmm(x.transpose(1, 2), delta, out=product))
            if i > 0:  # back through layer i and the ReLU that made its input (in place)
                out = self._scratch(f"delta{i}", x.shape, x.dtype)
                th.bmm(delta, params[2 * i].transpose(1, 2), out=out)
                delta = th.ops.aten.threshold_backward.grad_input(out, x, 0.0, grad_input=out)

    def _scatter(self, members: np.ndarray, values: np.ndarray) -> np.ndarray:
        """``values`` [M, ...] of ``members`` placed into zeros [K, ...]."""
        out = np.zeros((self.members, *values.shape[1:]), dtype=values.dtype)
        out[members] = values
        return out

    def _clip(self, grads: Sequence[th.Tensor], max_norms: np.ndarray) -> None:
        """Scale each member's ``grads`` (tensors [M, ...]) as clip_grad_norm_ does with its own
        global norm (the 2-norm of the per-tensor 2-norms) and its own ``max_norms`` [M]."""
        norms = th.stack([th.linalg.vector_norm(g, 2, dim=(1, 2)) for g in grads], dim=1)
        total = th.linalg.vector_norm(norms, 2, dim=1)  # [M]
        groups = self._by_value(max_norms)
        if len(groups) == 1:
            scale = groups[0][0] / (total + CLIP_EPS)
        else:  # a float / tensor is reciprocal-then-multiply in torch: the same per member
            limits = th.as_tensor(max_norms, dtype=total.dtype, device=total.device)
            scale = (total + CLIP_EPS).reciprocal() * limits
        coef = th.clamp(scale, max=1.0)[:, None, None]
        for g in grads:
            g.mul_(coef)

    def _adam_call(
        self, runs: tuple[tuple[int, int], ...]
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
                ranges = (
                    [(first, stop)]
                    if self._whole_adam[i]
                    else [(r, r + 1) for r in range(first, stop)]
                )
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
            runs = tuple(equal_runs(learns, self.adam_steps, self.learning_rates))
            if runs not in self._adam_calls:  # mostly the same ranges step after step: kept
                if len(self._adam_calls) >= 16:  # (not where they change every step)
                    self._adam_calls.clear()
                by_rate: dict[float, list[tuple[int, int]]] = {}
                for run in runs:  # one call per learning rate (the kernel takes one)
                    by_rate.setdefault(float(self.learning_rates[run[0]]), []).append(run)
                self._adam_calls[runs] = [
                    (rate, part, *self._adam_call(tuple(part))) for rate, part in by_rate.items()
                ]
            for rate, part, tensor_lists, run_steps in self._adam_calls[runs]:
                for (first, _), step in zip(part, run_steps, strict=True):
                    step.fill_(float(self.adam_steps[first]))
                th._fused_adam_(
                    *tensor_lists,
                    lr=rate,
                    beta1=beta1,
                    beta2=beta2,
                    weight_decay=0.0,
                    eps=ADAM_EPS,
                    amsgrad=False,
                    maximize=False,
                )
            return
        steps_done = self.adam_steps.astype(np.float64)
        bias_correction1 = 1 - beta1**steps_done
        bias_correction2 = 1 - beta2**steps_done
        # idle members: lerp weight 0, decay 1, step size 0 (x + 0 and x * 1 are exact)
        lerp_weight = np.where(learns, 1 - beta1, 0.0)
        decay = np.where(learns, beta2, 1.0)
        step_size = np.where(
            learns, self.learning_rates / np.where(learns, bias_correction1, 1.0), 0.0
        )
        bc2_sqrt = np.where(learns, np.sqrt(np.where(learns, bias_correction2, 1.0)), 1.0)

        def column(values: np.ndarray) -> th.Tensor:
            return th.as_tensor(values, dtype=th.float32, device=self.device)[:, None, None]

        for param, grad, m, v in zip(
            self.online, self.grads, self.exp_avg, self.exp_avg_sq, strict=True
        ):
            m.lerp_(grad, column(lerp_weight))
            v.mul_(column(decay)).addcmul_(grad, grad, value=1 - beta2)
            denom = v.sqrt().div_(column(bc2_sqrt)).add_(ADAM_EPS)
            param.sub_(th.div(m, denom).mul_(column(step_size)))

    def update_target(self, members: np.ndarray) -> None:
        """SB3's polyak update of the target nets of ``members``: target = (1 - tau) target
        + tau online, with each member's tau (tau = 1: a hard copy)."""
        if len(members) == 0:
            return
        members = np.asarray(members, dtype=np.int64)
        self._target_low_fresh = False
        with th.no_grad():
            for tau, rows in value_groups(self.taus[members]):
                idx = th.as_tensor(members[rows], device=self.device)
                for online, target in zip(self.online, self.target, strict=True):
                    if tau == 1.0:
                        target[idx] = online[idx]
                    else:
                        target[idx] = target[idx] * (1 - tau) + tau * online[idx]


__all__ = ["ADAM_BETAS", "ADAM_EPS", "CLIP_EPS", "PRECISIONS", "StackedDQN"]
