"""Where a fleet's joint step goes: milliseconds per joint step, part by part, on one core.

Trains a fleet of K setting-1 runs (``--setting 2``: K setting-2 runs, 2K learners; seeds
0..K-1, alpha_ped cycling through the paper's six levels, default hyperparameters but
``learning_starts``, lowered so that the timed steps all learn), and times, over ``--steps``
joint steps after ``--warmup`` untimed ones, the parts of :meth:`FleetTrainer.step` by wrapping
them with timers (which add a little to each):

* ``update``: :meth:`StackedDQN.update` (one gradient step of every member), and inside it
  ``forward`` (both forward passes: online network on batch + next observations, target
  network on next observations), ``backward``, ``clip`` and ``adam``;
* ``sample``: the replay batches (indices and gathers); ``add``: storing the transitions;
* ``act``: epsilon-greedy actions; ``envs``: the K environment steps (``--env-engine``: one
  highway-env env per run, or each setting's runs as one vector batch);
* ``joint step``: the whole of it, the rest being the loop's own bookkeeping.

One torch thread. ``--fill`` first fills every replay buffer with random transitions (as deep
into training, when the gathers reach across 50,000 transitions per member).

Usage::

    .venv/bin/python benchmarks/fleet_breakdown.py [--members 24] [--setting 1] [--steps 600]
        [--warmup 1200] [--fill] [--env-engine reference|vector]

The last line printed is one JSON object: ``members``, ``setting``, the learner steps per second
(``learner_steps_per_second``, timers included) and milliseconds per joint step by part.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable
from typing import Any

import numpy as np
import torch as th

from highway_crosswalk.training.fleet.buffer import FleetReplayBuffer
from highway_crosswalk.training.fleet.engines import ENV_ENGINES, ReferenceEngine, VectorEngine
from highway_crosswalk.training.fleet.learners import Learners
from highway_crosswalk.training.fleet.networks import StackedDQN
from highway_crosswalk.training.fleet.trainer import FleetRun, FleetTrainer

#: The paper's alpha_ped levels, cycled through the fleet's members.
PED_NOISES = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5)
#: (class, method, label) of the timed parts.
PARTS: tuple[tuple[type, str, str], ...] = (
    (FleetTrainer, "_joint_step", "joint step"),
    (StackedDQN, "update", "update"),
    (StackedDQN, "_forward", "forward"),
    (StackedDQN, "_backward", "backward"),
    (StackedDQN, "_clip", "clip"),
    (StackedDQN, "_adam", "adam"),
    (FleetReplayBuffer, "sample", "sample"),
    (FleetReplayBuffer, "add", "add"),
    (Learners, "act", "act"),
    (ReferenceEngine, "step", "envs"),
    (VectorEngine, "step", "envs"),
)


def _timed(method: Callable[..., Any], label: str, totals: dict[str, float]) -> Callable[..., Any]:
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        start = time.perf_counter()
        try:
            return method(*args, **kwargs)
        finally:
            totals[label] += time.perf_counter() - start

    return wrapper


def main() -> None:
    """Run the fleet, print the parts (ms per joint step) and, last, one JSON line."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--members", type=int, default=24, help="runs K (default 24, a sweep's shard here)"
    )
    parser.add_argument(
        "--setting",
        choices=("1", "2"),
        default="1",
        help="setting of the runs (default 1; a setting-2 run has two learners)",
    )
    parser.add_argument("--steps", type=int, default=600, help="timed joint steps (default 600)")
    parser.add_argument(
        "--warmup", type=int, default=1200, help="untimed joint steps first (default 1200)"
    )
    parser.add_argument(
        "--fill", action="store_true", help="fill the replay buffers with random transitions first"
    )
    parser.add_argument(
        "--env-engine",
        choices=ENV_ENGINES,
        default="reference",
        help="the fleet's env_engine (default: %(default)s)",
    )
    args = parser.parse_args()
    th.set_num_threads(1)
    totals: dict[str, float] = defaultdict(float)
    originals = [(cls, name, getattr(cls, name)) for cls, name, _ in PARTS]
    for (cls, name, label), (_, _, method) in zip(PARTS, originals, strict=True):
        setattr(cls, name, _timed(method, label, totals))
    try:
        with tempfile.TemporaryDirectory() as tmp:
            runs = [
                FleetRun(args.setting, PED_NOISES[k % len(PED_NOISES)], seed=k, out=f"{tmp}/run{k}")
                for k in range(args.members)
            ]
            trainer = FleetTrainer(
                runs,
                episodes=10**9,
                eval_episodes=0,
                progress=False,
                env_engine=args.env_engine,
                learning_starts=args.warmup // 2,
            )
            trainer.open_runs()
            for _ in range(args.warmup):
                trainer.step()
            if args.fill:
                rng = np.random.default_rng(0)
                for learners in trainer.fleets.values():
                    buffer = learners.buffer
                    for array in (buffer.observations, buffer.next_observations):
                        array[:] = rng.normal(size=array.shape)
                    buffer.full[:] = True
            totals.clear()
            steps_before = sum(int(f.num_timesteps.sum()) for f in trainer.fleets.values())
            for _ in range(args.steps):
                trainer.step()
            learner_steps = (
                sum(int(f.num_timesteps.sum()) for f in trainer.fleets.values()) - steps_before
            )
            trainer._close_logs()
    finally:
        for cls, name, method in originals:
            setattr(cls, name, method)
    per_step = {label: totals[label] / args.steps * 1e3 for _, _, label in PARTS}  # (one "envs")
    print(
        f"fleet of {args.members} setting-{args.setting} runs ({args.env_engine} engine), "
        "ms per joint step "
        f"(one torch thread, {args.steps} steps after {args.warmup}"
        f"{', buffers filled' if args.fill else ''}):"
    )
    for label, ms in per_step.items():
        print(f"  {label:11s} {ms:7.3f}")
    rate = learner_steps / (totals["joint step"] or float("nan"))
    print(f"  -> {rate:,.0f} learner steps/s on this core (with the timers)")
    print(
        json.dumps(
            {
                "members": args.members,
                "setting": args.setting,
                "fill": args.fill,
                "env_engine": args.env_engine,
                "ms_per_joint_step": per_step,
                "learner_steps_per_second": rate,
            }
        )
    )


if __name__ == "__main__":
    main()
