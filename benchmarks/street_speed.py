"""Speed of the street: env steps/s of the reference env on the paper's street and on a street
with 4 pedestrians and 4 parked cars, and of the vector env (N environments) on that street,
measured in the same run, random AV actions drawn up front, resets (autoresets) included.

    python benchmarks/street_speed.py [--num-envs 1024] [--seconds 5] [--json]

Pinned to one core (``os.sched_setaffinity``) where the platform allows. The last line is a
JSON object (with ``--json``) holding ``street_cost`` (the reference env's steps/s on the
paper's street over those on the street: what the street costs it) and ``vector_ratio``
(the vector env's steps/s over the reference env's, both on the street).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from typing import Any

import gymnasium as gym
import numpy as np

import highway_crosswalk  # noqa: F401  (registers the ids)

#: The street measured: 4 pedestrians crossing within 20 m of the line (none on a car's
#: path: the crossing points are drawn clear of the fixed cars), 4 cars parked at fixed places,
#: two at each curb, so that every episode holds all 4; the AV observes 4 slots.
STREET: dict[str, Any] = {
    "pedestrians": {"count": 4, "crossing_span": 20.0, "start_delay": [0.0, 2.0]},
    "parked_cars": {"right": [-18.0, -8.0], "left": [-12.0, 6.0]},
    "observation": {"type": "CrosswalkObservation", "pedestrians_count": 4},
}
#: Steps between two looks at the clock [steps] (a street's reference step costs ~1 ms).
_CHUNK = 100


def reference_steps_per_second(
    config: dict[str, Any], seconds: float, seed: int = 0
) -> tuple[float, int]:
    """Steps/s of one ``gymnasium.make("crosswalk-v0", config=config)`` env (with gymnasium's
    default wrappers) under uniformly random AV actions; resets included in the time."""
    env = gym.make("crosswalk-v0", config=config)
    actions = np.random.default_rng(seed).integers(0, 6, size=100_000).tolist()
    env.reset(seed=seed)
    steps, start = 0, time.perf_counter()
    while True:
        first = steps % (len(actions) - _CHUNK)
        for action in actions[first : first + _CHUNK]:
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()
        steps += _CHUNK
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            break
    env.close()
    return steps / elapsed, steps


def vector_steps_per_second(
    config: dict[str, Any], num_envs: int, seconds: float, seed: int = 0
) -> tuple[float, int]:
    """Env steps/s (N per ``step``) of ``gymnasium.make_vec("crosswalk-v0", num_envs=N,
    config=config)`` under uniformly random AV actions; its autoresets included."""
    envs = gym.make_vec("crosswalk-v0", num_envs=num_envs, config=config)
    actions = np.random.default_rng(seed).integers(0, 6, size=(64, num_envs))
    envs.reset(seed=seed)
    for row in actions[:5]:  # warm up: the first autoresets, numpy's buffers
        envs.step(row)
    calls, start = 0, time.perf_counter()
    while True:
        envs.step(actions[calls % len(actions)])
        calls += 1
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            break
    envs.close()
    return calls * num_envs / elapsed, calls * num_envs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-envs", type=int, default=1024, help="N (default 1024)")
    parser.add_argument(
        "--seconds", type=float, default=5.0, help="time to measure each env for (default 5)"
    )
    parser.add_argument("--json", action="store_true", help="end with one JSON line")
    args = parser.parse_args()
    if args.num_envs < 1 or args.seconds <= 0:
        parser.error("--num-envs takes a positive integer and --seconds a positive number")
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    paper, paper_steps = reference_steps_per_second({}, args.seconds)
    street, street_steps = reference_steps_per_second(STREET, args.seconds)
    vector, vector_steps = vector_steps_per_second(STREET, args.num_envs, args.seconds)
    result = {
        "num_envs": args.num_envs,
        "paper_reference_steps_per_s": round(paper),
        "street_reference_steps_per_s": round(street),
        "street_vector_steps_per_s": round(vector),
        "street_cost": round(paper / street, 1),
        "vector_ratio": round(vector / street, 1),
        "paper_reference_steps": paper_steps,
        "street_reference_steps": street_steps,
        "street_vector_steps": vector_steps,
        "street": STREET,
        "machine": (
            f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
            f"Python {platform.python_version()}, numpy {np.__version__}"
        ),
    }
    for key, value in result.items():
        print(f"{key:>28}: {value}")
    if args.json:
        print(json.dumps(result))


if __name__ == "__main__":
    main()
