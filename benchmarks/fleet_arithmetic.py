"""The arithmetic bound of the fleet: what one core can do for the update of K learners.

Times, for K members of the default MLP (128 x 128, dueling head, batch 64, double DQN):

* the batched matrix products of one update alone (the online network on 2 x 64 rows, the
  target network on 64 rows, the backward products), at the fleet's shapes, and their
  GFLOP/s: the floor of an update on this machine;
* one whole :meth:`StackedDQN.update` (products, loss, clipping, Adam) on a random batch,
  of all K members or (``--learning M``) of the first M only, as when the other members'
  agents wait (setting 2) or their runs have ended (a fleet's last episodes).

and turns both into learner steps per second and core, the bound of a fleet before its
replay sampling and environment steps. One torch thread.

``--precision bf16`` times the products in bfloat16 and the update with
``StackedDQN(precision="bf16")``; ``--precision both`` times fp32 and bf16 in turn, in the same
run, and adds their ratios (``bf16_update_speedup``, ``bf16_products_speedup``).

Usage::

    .venv/bin/python benchmarks/fleet_arithmetic.py [--members 48] [--learning 48] [--repeats 50]
        [--precision fp32|bf16|both]

The last line printed is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable

import numpy as np
import torch as th

from highway_crosswalk.agents import hyperparams as hp
from highway_crosswalk.agents.hyperparams import resolve_hyperparams
from highway_crosswalk.training.fleet.buffer import FleetSamples
from highway_crosswalk.training.fleet.networks import StackedDQN

OBS_DIM, N_ACTIONS = 10, 6


def _seconds(call: Callable[[], object], repeats: int) -> float:
    for _ in range(3):
        call()
    start = time.perf_counter()
    for _ in range(repeats):
        call()
    return (time.perf_counter() - start) / repeats


def measure(k: int, learning: int, repeats: int, precision: str) -> list[float]:
    """(FLOP of one update's products, seconds of those products, seconds of one update) for
    K members, ``learning`` of them learning, in ``precision``."""
    n = hp.BATCH_SIZE
    dtype = th.bfloat16 if precision == "bf16" else th.float32
    widths = [OBS_DIM, *hp.NET_ARCH, N_ACTIONS + 1]  # the dueling head: value + advantages
    gen = th.Generator().manual_seed(0)
    weights = [
        th.randn(k, a, b, generator=gen).to(dtype)
        for a, b in zip(widths[:-1], widths[1:], strict=True)
    ]
    products = []  # (left [K, rows, a], right [K, a, b]) of one update, as StackedDQN runs them
    for rows in (2 * n, n):  # online on batch + next observations, target on next observations
        products += [(th.randn(k, rows, w.shape[1], generator=gen).to(dtype), w) for w in weights]
    for (
        w
    ) in weights:  # weight gradients x^T delta, input gradients delta W^T (not for the input layer)
        products.append(
            (
                th.randn(k, w.shape[1], n, generator=gen).to(dtype),
                th.randn(k, n, w.shape[2], generator=gen).to(dtype),
            )
        )
    for w in weights[1:]:
        products.append(
            (th.randn(k, n, w.shape[2], generator=gen).to(dtype), w.transpose(1, 2).contiguous())
        )
    flop = sum(2 * a.shape[0] * a.shape[1] * a.shape[2] * b.shape[2] for a, b in products)
    outs = [th.empty(a.shape[0], a.shape[1], b.shape[2], dtype=dtype) for a, b in products]

    def all_products() -> None:
        for (a, b), out in zip(products, outs, strict=True):
            th.bmm(a, b, out=out)

    product_seconds = _seconds(all_products, repeats)

    net = StackedDQN(k, OBS_DIM, N_ACTIONS, resolve_hyperparams({}), precision=precision)
    with th.no_grad():
        for online, target in zip(net.online, net.target, strict=True):
            online.normal_(0.0, 0.1, generator=gen)
            target.copy_(online)
    rng = np.random.default_rng(0)
    m = learning
    batch = FleetSamples(
        rng.normal(size=(m, n, OBS_DIM)).astype(np.float32),
        rng.integers(N_ACTIONS, size=(m, n)),
        rng.normal(size=(m, n, OBS_DIM)).astype(np.float32),
        np.zeros((m, n), np.float32),
        rng.normal(size=(m, n)).astype(np.float32),
        np.full((m, n), 0.97, np.float32),
    )
    members = np.arange(m)
    update_seconds = _seconds(lambda: net.update(members, batch), repeats)
    return [flop, product_seconds, update_seconds]


def main() -> None:
    """Time the products and the update; print a table and, last, one JSON line."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--members", type=int, default=48, help="K (default 48)")
    parser.add_argument(
        "--learning",
        type=int,
        default=None,
        help="members learning in the timed update, the first M (default: all K)",
    )
    parser.add_argument("--repeats", type=int, default=50, help="timed repeats (default 50)")
    parser.add_argument(
        "--precision",
        choices=["fp32", "bf16", "both"],
        default="fp32",
        help="the products' and the update's precision; both: each in turn (default fp32)",
    )
    args = parser.parse_args()
    learning = args.members if args.learning is None else args.learning
    if not 1 <= learning <= args.members:
        parser.error(f"--learning must be between 1 and --members ({args.members}); got {learning}")
    th.set_num_threads(1)
    precisions = ["fp32", "bf16"] if args.precision == "both" else [args.precision]
    timed = {p: measure(args.members, learning, args.repeats, p) for p in precisions}
    if len(precisions) == 2:  # once more each, alternating, so that load hits both alike
        again = {p: measure(args.members, learning, args.repeats, p) for p in precisions}
        timed = {p: [min(a, b) for a, b in zip(timed[p], again[p], strict=True)] for p in timed}
    k = args.members
    flop, product_seconds, update_seconds = timed[precisions[0]]
    result = {
        "members": k,
        "learning": learning,
        "mflop_per_learner_step": flop / k / 1e6,
        "products_ms": product_seconds * 1e3,
        "products_gflops": flop / product_seconds / 1e9,
        "update_ms": update_seconds * 1e3,
        "products_bound_learner_steps_per_second": k / product_seconds,
        "update_bound_learner_steps_per_second": learning / update_seconds,
        "precision": precisions[0],
    }
    if len(precisions) == 2:
        _, bf16_products, bf16_update = timed["bf16"]
        result.update(
            bf16_products_ms=bf16_products * 1e3,
            bf16_update_ms=bf16_update * 1e3,
            bf16_products_speedup=product_seconds / bf16_products,
            bf16_update_speedup=update_seconds / bf16_update,
        )
    print(f"K = {k}, MLP {list(hp.NET_ARCH)}, batch {hp.BATCH_SIZE}, one torch thread")
    print(
        f"  products of one update: {result['mflop_per_learner_step']:.1f} MFLOP per learner, "
        f"{result['products_ms']:.2f} ms for all K ({result['products_gflops']:.0f} GFLOP/s)"
        f" -> at most {result['products_bound_learner_steps_per_second']:,.0f}"
        " learner steps/s per core"
    )
    print(
        f"  whole update:           {result['update_ms']:.2f} ms for {learning} of the K learning"
        f" -> at most {result['update_bound_learner_steps_per_second']:,.0f}"
        " learner steps/s per core"
    )
    print(json.dumps(result))


if __name__ == "__main__":
    main()
