"""Speed of :func:`highway_crosswalk.evaluation.evaluator.evaluate`: episodes/s and env steps/s.

    python benchmarks/evaluation_speed.py [--setting X] [--ped-noise 0.3] [--episodes 10000]
        [--batch-size N] [--av-model PATH] [--ped-model PATH] [--engine reference|vector]
        [--json]

Pinned to one core (``os.sched_setaffinity``) where the platform allows, like env_speed.py.
The env steps/s figure counts every joint step of every episode; the time includes resets,
observation gathering and the policies' batched predict calls.
"""

from __future__ import annotations

import argparse
import json
import os
import platform

from highway_crosswalk.evaluation.evaluator import (
    DEFAULT_BATCH_SIZE,
    ENGINES,
    VECTOR_BATCH_SIZE,
    evaluate,
)


def main() -> None:
    """Run one evaluation and print its throughput."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--setting", default="X")
    parser.add_argument("--ped-noise", type=float, default=0.3)
    parser.add_argument("--episodes", type=int, default=10_000)
    parser.add_argument(
        "--batch-size",
        type=int,
        help=f"default: {DEFAULT_BATCH_SIZE}, {VECTOR_BATCH_SIZE} for the vector engine",
    )
    parser.add_argument("--av-model")
    parser.add_argument("--ped-model")
    parser.add_argument(
        "--engine", choices=ENGINES, default="reference", help="evaluate()'s engine"
    )
    parser.add_argument("--no-pin", action="store_true", help="do not pin to one core")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    pinned = False
    if not args.no_pin and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
        pinned = True
    result = evaluate(
        args.setting,
        args.ped_noise,
        episodes=args.episodes,
        batch_size=args.batch_size,
        av_model=args.av_model,
        ped_model=args.ped_model,
        progress=False,
        engine=args.engine,
    )
    report = {
        "setting": result.setting,
        "ped_noise": result.ped_noise,
        "episodes": result.episodes,
        "batch_size": args.batch_size
        or (VECTOR_BATCH_SIZE if args.engine == "vector" else DEFAULT_BATCH_SIZE),
        "engine": result.engine,
        "wall_time_s": round(result.wall_time, 3),
        "episodes_per_s": round(result.episodes_per_second, 1),
        "env_steps": result.env_steps,
        "env_steps_per_s": round(result.env_steps / result.wall_time),
        "collision_rate": result.collision_rate,
        "timeout_rate": result.timeout_rate,
        "pinned_to_one_core": pinned,
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
        "python": platform.python_version(),
    }
    if args.json:
        print(json.dumps(report))
    else:
        for key, value in report.items():
            print(f"{key:<30} {value}")


if __name__ == "__main__":
    main()
