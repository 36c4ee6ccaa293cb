"""Speed of the batched vector env against the reference env: env steps/s of
``gymnasium.make_vec("crosswalk-v0", num_envs=N)`` and of one ``gymnasium.make("crosswalk-v0")``,
measured in the same run, random AV actions drawn up front, resets (autoresets) included.

    python benchmarks/vector_env_speed.py [--num-envs 1024] [--seconds 5] [--json]

Pinned to one core (``os.sched_setaffinity``) where the platform allows. The last line is a
JSON object (with ``--json``) holding ``ratio``, vector over reference steps/s; target >= 50.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import gymnasium as gym
import numpy as np

import highway_crosswalk  # noqa: F401  (registers the ids)


def reference_steps_per_second(seconds: float, seed: int = 0) -> tuple[float, int]:
    """Steps/s of one ``gymnasium.make("crosswalk-v0")`` env (with gymnasium's default
    wrappers) under uniformly random AV actions; resets included in the time."""
    env = gym.make("crosswalk-v0")
    actions = np.random.default_rng(seed).integers(0, 6, size=1_000_000).tolist()
    env.reset(seed=seed)
    steps, start = 0, time.perf_counter()
    while True:
        for action in actions[steps % 900_000 : steps % 900_000 + 10_000]:
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()
        steps += 10_000
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            break
    env.close()
    return steps / elapsed, steps


def vector_steps_per_second(num_envs: int, seconds: float, seed: int = 0) -> tuple[float, int]:
    """Env steps/s (N per ``step``) of ``gymnasium.make_vec("crosswalk-v0", num_envs=N)``
    under uniformly random AV actions; its autoresets included in the time."""
    envs = gym.make_vec("crosswalk-v0", num_envs=num_envs)
    actions = np.random.default_rng(seed).integers(0, 6, size=(256, num_envs))
    envs.reset(seed=seed)
    for row in actions[:20]:  # warm up: the first autoresets, numpy's buffers
        envs.step(row)
    calls, start = 0, time.perf_counter()
    while True:
        for row in actions:
            envs.step(row)
        calls += len(actions)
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
    reference, reference_steps = reference_steps_per_second(args.seconds)
    vector, vector_steps = vector_steps_per_second(args.num_envs, args.seconds)
    result = {
        "num_envs": args.num_envs,
        "vector_steps_per_s": round(vector),
        "reference_steps_per_s": round(reference),
        "ratio": round(vector / reference, 1),
        "vector_steps": vector_steps,
        "reference_steps": reference_steps,
        "machine": (
            f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
            f"Python {platform.python_version()}, numpy {np.__version__}"
        ),
    }
    for key, value in result.items():
        print(f"{key:>22}: {value}")
    if args.json:
        print(json.dumps(result))


if __name__ == "__main__":
    main()
