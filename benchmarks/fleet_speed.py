"""Learner steps per second of a fleet of K learners against one CrosswalkDQN run.

The single run is SB3's own loop: ``CrosswalkDQN.learn()`` on ``crosswalk-v0`` (setting 1),
one model, one environment, one gradient step per environment step (what an SB3 user runs;
``benchmarks/train_speed.py`` times it beside plain SB3 DQN and a fleet of one). The fleet is
:class:`~highway_crosswalk.training.fleet.trainer.FleetTrainer` with K setting-1 runs (seeds 0..K-1,
alpha_ped cycling through the paper's six levels), every member one gradient step per env step.
Both use the default hyperparameters (MLP 128x128, batch 64, 50,000-transition buffers) except
``learning_starts``, lowered so that the timed steps all learn. A learner step is one stored
transition plus its gradient step; the fleet's rate counts all members' steps.

Both are timed one after the other (single, fleet, single, fleet, ... with ``--repeats``), so a
busy shared machine slows both alike; the medians are reported. With ``--shards S`` the K
members are split into S fleets of K / S, each in its own process on its own core, timed
side by side (what ``sweep --workers S`` runs); the fleet's rate is then the sum
of the S rates, and ``speedup_per_core`` divides the speed-up by S.
Target: speed-up >= 20 for K = 48.

Usage::

    .venv/bin/python benchmarks/fleet_speed.py [--members 48] [--shards 1] [--steps 3000]
        [--repeats 2]
    .venv/bin/python benchmarks/fleet_speed.py --quick --json   # under a minute

The last line printed is one JSON object with at least ``members`` and ``speedup``.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import statistics
import tempfile
import time
from typing import Any

import torch as th
from train_speed import time_learn  # the single run: CrosswalkDQN.learn(), SB3's loop

from highway_crosswalk.training.fleet import FleetRun, FleetTrainer

#: The paper's alpha_ped levels, cycled through the fleet's members.
PED_NOISES = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5)


def time_fleet(
    members: int,
    steps: int,
    warmup: int,
    device: str,
    first_seed: int = 0,
    ready: Any = None,
    env_engine: str = "reference",
) -> float:
    """Learner steps/s (all members together) of a fleet of ``members`` setting-1 runs.

    :param members: K.
    :param steps: timed joint steps (each is up to K learner steps).
    :param warmup: untimed joint steps first (``learning_starts = warmup // 2``).
    :param device: torch device of the fleet.
    :param first_seed: seed (and alpha_ped index) of the first member.
    :param ready: a barrier to wait at before the timed steps (fleets timed side by side).
    :param env_engine: the fleet's ``env_engine``.
    """
    with tempfile.TemporaryDirectory() as tmp:
        runs = [
            FleetRun("1", PED_NOISES[k % len(PED_NOISES)], seed=k, out=f"{tmp}/run{k}")
            for k in range(first_seed, first_seed + members)
        ]
        trainer = FleetTrainer(
            runs,
            episodes=10**9,
            eval_episodes=0,
            device=device,
            progress=False,
            env_engine=env_engine,
            learning_starts=warmup // 2,
        )
        trainer.open_runs()
        av = trainer.fleets["av"]
        for _ in range(warmup):
            trainer.step()
        if ready is not None:
            ready.wait()
        first = int(av.num_timesteps.sum())
        start = time.perf_counter()
        for _ in range(steps):
            trainer.step()
        if device.startswith("cuda"):
            th.cuda.synchronize()
        elapsed = time.perf_counter() - start
        rate = (int(av.num_timesteps.sum()) - first) / elapsed
        trainer._close_logs()
    return rate


def _shard(
    members: int,
    first_seed: int,
    steps: int,
    warmup: int,
    device: str,
    ready: Any,
    results: Any,
    env_engine: str,
) -> None:
    results.put(time_fleet(members, steps, warmup, device, first_seed, ready, env_engine))


def time_shards(
    members: int, shards: int, steps: int, warmup: int, device: str, env_engine: str = "reference"
) -> float:
    """Learner steps/s of ``members`` setting-1 runs as ``shards`` fleets side by side, one
    process each (spawned, one torch thread): the sum of their rates over the same period."""
    if shards == 1:
        return time_fleet(members, steps, warmup, device, env_engine=env_engine)
    context = multiprocessing.get_context("spawn")
    ready, results = context.Barrier(shards), context.Queue()
    sizes = [members // shards + (i < members % shards) for i in range(shards)]
    firsts = [sum(sizes[:i]) for i in range(shards)]
    processes = [
        context.Process(
            target=_shard,
            args=(size, first, steps, warmup, device, ready, results, env_engine),
        )
        for size, first in zip(sizes, firsts, strict=True)
    ]
    for process in processes:
        process.start()
    rates = [results.get() for _ in processes]
    for process in processes:
        process.join()
    return sum(rates)


def main() -> None:
    """Run the benchmark; print a table and, last, one JSON line."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--members", type=int, default=48, help="fleet size K (default 48)")
    parser.add_argument(
        "--steps",
        type=int,
        default=3000,
        help=(
            "timed steps: learner steps of the single run, joint steps of the fleet (default 3000)"
        ),
    )
    parser.add_argument("--warmup", type=int, default=400, help="untimed steps first (default 400)")
    parser.add_argument("--repeats", type=int, default=2, help="alternating repeats (default 2)")
    parser.add_argument(
        "--shards",
        type=int,
        default=1,
        help="split the fleet into this many processes, one core each (default 1)",
    )
    parser.add_argument(
        "--device",
        choices=("cpu", "cuda"),
        default="cpu",
        help="fleet's torch device (default cpu)",
    )
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    parser.add_argument(
        "--env-engine",
        choices=("reference", "vector"),
        default="reference",
        help="the fleet's env_engine (default reference)",
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help="a short measurement (under a minute): 600 single steps, 150 fleet steps, 1 repeat",
    )
    parser.add_argument("--json", action="store_true", help="print only the JSON line")
    args = parser.parse_args()
    if not 1 <= args.shards <= args.members:
        parser.error(
            f"--shards must be between 1 and --members ({args.members}); got {args.shards}"
        )
    if args.quick:
        args.repeats, args.warmup = 1, 200
        single_steps, fleet_steps = 600, 150
    else:
        single_steps = fleet_steps = args.steps
    th.set_num_threads(args.threads)
    single, fleet = [], []
    for repeat in range(args.repeats):
        single.append(time_learn("crosswalk", single_steps, args.warmup, seed=repeat))
        fleet.append(
            time_shards(
                args.members, args.shards, fleet_steps, args.warmup, args.device, args.env_engine
            )
        )
    single_rate, fleet_rate = statistics.median(single), statistics.median(fleet)
    speedup = fleet_rate / single_rate
    if not args.json:
        print(
            f"learner steps/s, torch threads {args.threads}, fleet device {args.device}, "
            f"median of {args.repeats} (single {single_steps} steps, "
            f"fleet {fleet_steps} joint steps)"
        )
        print(
            f"  one CrosswalkDQN, learn() (setting 1): {single_rate:8.0f}   "
            f"(runs: {', '.join(f'{r:.0f}' for r in single)})"
        )
        where = "one process" if args.shards == 1 else f"{args.shards} processes side by side"
        print(
            f"  fleet of {args.members} (setting 1), {where}: {fleet_rate:8.0f}   "
            f"(runs: {', '.join(f'{r:.0f}' for r in fleet)})"
        )
        print(
            f"  speed-up: {speedup:.1f}, per core {speedup / args.shards:.1f}  "
            "(target >= 20 for 48 members)"
        )
    print(
        json.dumps(
            {
                "members": args.members,
                "shards": args.shards,
                "speedup": speedup,
                "speedup_per_core": speedup / args.shards,
                "single_steps_per_second": single_rate,
                "fleet_steps_per_second": fleet_rate,
                "single_runs": single,
                "fleet_runs": fleet,
                "device": args.device,
                "env_engine": args.env_engine,
                "threads": args.threads,
                "quick": args.quick,
            }
        )
    )


if __name__ == "__main__":
    main()
