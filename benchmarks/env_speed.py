"""Speed of the crosswalk environment: env steps/s (random AV actions, no rendering) and
offscreen frames/s at 600x200.

    python benchmarks/env_speed.py [--steps 200000] [--frames 1000] [--json]

Pinned to one core (``os.sched_setaffinity``) where the platform allows, since the targets are
per core: >= 20,000 steps/s and >= 200 frames/s.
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


def steps_per_second(steps: int, seed: int = 0) -> float:
    """Steps/s of ``gymnasium.make("crosswalk-v0")`` (with gymnasium's default wrappers) under
    uniformly random AV actions, drawn up front; resets are included in the time."""
    env = gym.make("crosswalk-v0")
    actions = np.random.default_rng(seed).integers(0, 6, size=steps).tolist()
    env.reset(seed=seed)
    start = time.perf_counter()
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    elapsed = time.perf_counter() - start
    env.close()
    return steps / elapsed


def frames_per_second(frames: int, seed: int = 0) -> float:
    """Offscreen ``render()`` calls per second at 600x200, one env step between frames
    (the step time is excluded)."""
    env = gym.make(
        "crosswalk-v0", render_mode="rgb_array", config={"screen_width": 600, "screen_height": 200}
    )
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    env.render()  # opens the viewer outside the timed loop
    elapsed = 0.0
    for _ in range(frames):
        _, _, terminated, truncated, _ = env.step(int(rng.integers(0, 6)))
        if terminated or truncated:
            env.reset()
        start = time.perf_counter()
        frame = env.render()
        elapsed += time.perf_counter() - start
    assert frame is not None and frame.shape == (200, 600, 3)
    env.close()
    return frames / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--steps", type=int, default=200_000, help="env steps to time (default 200,000)"
    )
    parser.add_argument("--frames", type=int, default=1_000, help="frames to time (default 1,000)")
    parser.add_argument("--json", action="store_true", help="print one JSON line")
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    result = {
        "env_steps_per_s": round(steps_per_second(args.steps)),
        "frames_per_s": round(frames_per_second(args.frames)),
        "machine": (
            f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
            f"Python {platform.python_version()}"
        ),
        "steps": args.steps,
        "frames": args.frames,
    }
    if args.json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            print(f"{key:>16}: {value}")


if __name__ == "__main__":
    main()
