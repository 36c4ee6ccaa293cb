"""A seed study in one process: several setting-1 runs trained together as a fleet.

The fleet trainer (:func:`highway_crosswalk.training.fleet.trainer.train_fleet`) trains every
run's AV in lock-step, their Q-networks stacked into one batched computation, each member with
exactly the arithmetic of its own ``highway-crosswalk train`` run. Each run still gets its own
directory (``av.zip``, ``config.json``, ``av_log.csv``, ``eval.json``), so everything that reads
a training run reads a fleet run. This script trains ``--seeds`` seeds at one alpha_ped, prints
each run's evaluation, then loads one AV back as an ordinary ``CrosswalkDQN`` and evaluates it
again on fresh episodes with :func:`highway_crosswalk.evaluation.evaluator.evaluate`.

    python examples/fleet_seeds.py                                    # 4 seeds x 3,000 episodes
    python examples/fleet_seeds.py --episodes 30 --eval-episodes 20   # a smoke run

The paper trains 8,000 episodes per run; ``highway-crosswalk sweep`` trains whole grids this
way, one fleet per core (docs/tutorials/sweep.md).
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

from highway_crosswalk.agents import CrosswalkDQN
from highway_crosswalk.evaluation.evaluator import evaluate
from highway_crosswalk.training.fleet import FleetRun, train_fleet


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--seeds", type=int, default=4, help="runs, seeds 0..N-1 (default: %(default)s)"
    )
    parser.add_argument(
        "--ped-noise", type=float, default=0.3, help="alpha_ped (default: %(default)s)"
    )
    parser.add_argument(
        "--episodes",
        type=int,
        default=3000,
        help="training episodes per run (default: %(default)s)",
    )
    parser.add_argument(
        "--eval-episodes",
        type=int,
        default=1000,
        help="evaluation episodes per run (default: %(default)s)",
    )
    parser.add_argument(
        "--out", default="fleet-seeds", help="directory of the runs (default: %(default)s)"
    )
    args = parser.parse_args()
    for name in ("seeds", "episodes", "eval_episodes"):
        if getattr(args, name) < 1:
            parser.error(
                f"--{name.replace('_', '-')} must be at least 1; got {getattr(args, name)}"
            )

    out = Path(args.out)
    runs = [
        FleetRun("1", ped_noise=args.ped_noise, seed=seed, out=out / f"seed-{seed}")
        for seed in range(args.seeds)
    ]
    # overwrite=True: rerunning the script starts its runs over (a sweep would skip finished ones)
    results = train_fleet(
        runs, episodes=args.episodes, eval_episodes=args.eval_episodes, overwrite=True
    )

    print(
        f"setting 1, alpha_ped = {args.ped_noise:g}: "
        f"{args.seeds} runs of {args.episodes} episodes, one fleet"
    )
    for run, result in zip(runs, results, strict=True):
        metrics = result.evaluation
        print(
            f"seed {run.seed}: collision_rate {metrics['collision_rate']:.4f}  "
            f"timeout_rate {metrics['timeout_rate']:.4f}  "
            f"AV arrived {metrics['av_arrival_rate']:.4f}  "
            f"({result.run_dir})"
        )
    rates = [r.evaluation["collision_rate"] for r in results]
    print(f"median collision_rate over seeds: {statistics.median(rates):.4f}")

    # A fleet member is an ordinary CrosswalkDQN zip: load it and evaluate it on other episodes.
    model = CrosswalkDQN.load(results[0].models["av"], device="cpu")
    again = evaluate(
        "1",
        ped_noise=args.ped_noise,
        episodes=args.eval_episodes,
        seed=12345,
        av_model=model,
        progress=False,
    )
    print(
        f"seed 0 reloaded, {again.episodes} fresh episodes: "
        f"collision_rate {again.collision_rate:.4f}  "
        f"timeout_rate {again.timeout_rate:.4f}"
    )


if __name__ == "__main__":
    main()
