"""Learner steps per second of a fleet of K learners against one CrosswalkDQN run.

The single run is the project's hand-driven setting-1 trainer loop (``run_episode`` of
:mod:`highway_crosswalk.agents.training`, what ``highway-crosswalk train --setting 1`` runs):
one CrosswalkDQN, one environment, one gradient step per environment step. The fleet is
:class:`~highway_crosswalk.agents.fleet.FleetTrainer` with K setting-1 runs (seeds 0..K-1,
alpha_ped cycling through the paper's six levels), every member one gradient step per env step.
Both use the default hyperparameters (MLP 128x128, batch 64, 50,000-transition buffers) except
``learning_starts``, lowered so that the timed steps all learn. A learner step is one stored
transition plus its gradient step; the fleet's rate counts all members' steps.

Both are timed in the same process, one after the other (single, fleet, single, fleet, ... with
``--repeats``), so a busy shared machine slows both alike; the medians are reported.
Target: speed-up >= 20 for K = 48.

Usage::

    .venv/bin/python benchmarks/fleet_speed.py [--members 48] [--steps 3000] [--repeats 2]
    .venv/bin/python benchmarks/fleet_speed.py --quick --json   # under a minute

The last line printed is one JSON object with at least ``members`` and ``speedup``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time

import torch as th
from train_speed import time_trainer  # the single run: train_speed.py's setting-1 trainer loop

from highway_crosswalk.agents.fleet import FleetRun, FleetTrainer

#: The paper's alpha_ped levels, cycled through the fleet's members.
PED_NOISES = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5)


def time_fleet(members: int, steps: int, warmup: int, device: str) -> float:
    """Learner steps/s (all members together) of a fleet of ``members`` setting-1 runs.

    :param members: K.
    :param steps: timed joint steps (each is up to K learner steps).
    :param warmup: untimed joint steps first (``learning_starts = warmup // 2``).
    :param device: torch device of the fleet.
    """
    with tempfile.TemporaryDirectory() as tmp:
        runs = [FleetRun("1", PED_NOISES[k % len(PED_NOISES)], seed=k, out=f"{tmp}/run{k}")
                for k in range(members)]
        trainer = FleetTrainer(runs, episodes=10**9, eval_episodes=0, device=device, progress=False,
                               learning_starts=warmup // 2)
        trainer.open_runs()
        av = trainer.fleets["av"]
        for _ in range(warmup):
            trainer.step()
        first = int(av.num_timesteps.sum())
        start = time.perf_counter()
        for _ in range(steps):
            trainer.step()
        if device.startswith("cuda"):
            th.cuda.synchronize()
        elapsed = time.perf_counter() - start
        rate = (int(av.num_timesteps.sum()) - first) / elapsed
        for state in trainer.runs:
            for handle in state.handles.values():
                handle.close()
    return rate


def main() -> None:
    """Run the benchmark; print a table and, last, one JSON line."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--members", type=int, default=48, help="fleet size K (default 48)")
    parser.add_argument("--steps", type=int, default=3000,
                        help="timed steps: learner steps of the single run, joint steps of the fleet (default 3000)")
    parser.add_argument("--warmup", type=int, default=400, help="untimed steps first (default 400)")
    parser.add_argument("--repeats", type=int, default=2, help="alternating repeats (default 2)")
    parser.add_argument("--device", choices=("cpu", "cuda"), default="cpu", help="fleet's torch device (default cpu)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    parser.add_argument("--quick", action="store_true",
                        help="a short measurement (under a minute): 600 single steps, 150 fleet steps, 1 repeat")
    parser.add_argument("--json", action="store_true", help="print only the JSON line")
    args = parser.parse_args()
    if args.quick:
        args.repeats, args.warmup = 1, 200
        single_steps, fleet_steps = 600, 150
    else:
        single_steps = fleet_steps = args.steps
    th.set_num_threads(args.threads)
    single, fleet = [], []
    for repeat in range(args.repeats):
        single.append(time_trainer(single_steps, args.warmup, seed=repeat))
        fleet.append(time_fleet(args.members, fleet_steps, args.warmup, args.device))
    single_rate, fleet_rate = statistics.median(single), statistics.median(fleet)
    speedup = fleet_rate / single_rate
    if not args.json:
        print(f"learner steps/s, torch threads {args.threads}, fleet device {args.device}, "
              f"median of {args.repeats} (single {single_steps} steps, fleet {fleet_steps} joint steps)")
        print(f"  one CrosswalkDQN, train loop (setting 1): {single_rate:8.0f}   "
              f"(runs: {', '.join(f'{r:.0f}' for r in single)})")
        print(f"  fleet of {args.members} (setting 1):             {fleet_rate:8.0f}   "
              f"(runs: {', '.join(f'{r:.0f}' for r in fleet)})")
        print(f"  speed-up: {speedup:.1f}  (target >= 20 for 48 members)")
    print(json.dumps({"members": args.members, "speedup": speedup, "single_steps_per_second": single_rate,
                      "fleet_steps_per_second": fleet_rate, "single_runs": single, "fleet_runs": fleet,
                      "device": args.device, "threads": args.threads, "quick": args.quick}))


if __name__ == "__main__":
    main()
