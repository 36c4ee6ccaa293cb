"""How close the avoidable collisions of an AV were: for each pedestrian, the true state at
the pedestrian's last start before each avoidable collision, as quantiles.

    python research/step_out_margins.py --av robust_ped-0.1 --ped-noise 0.1 \
        --pedestrians walk-at-once random-start hesitant --episodes 10000

Prints, per pedestrian: the avoidable collisions, and the 10/50/90 % quantiles of the true
TTC, the AV's speed [m/s], the stop margin [m] (dx - (L/2 + eta) - stopping distance: how much
room the AV had beyond the least it needed to stop) and |dy| [m] at that start. A margin of a
fraction of a metre is within the AV's observation noise (alpha_AV 0.05 of dx, about 0.7 m at
15 m).
"""

from __future__ import annotations

import argparse

import numpy as np

from highway_crosswalk.envs.observations import Obs
from highway_crosswalk.envs.road_users import AutonomousVehicle
from highway_crosswalk.evaluation.avoidability import stopping_distance
from highway_crosswalk.evaluation.evaluator import evaluate
from highway_crosswalk.evaluation.population import resolve_avs, resolve_pedestrians


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--av", required=True, help="an AV as crossplay --avs takes it")
    parser.add_argument("--pedestrians", nargs="+", default=["walk-at-once", "random-start",
                        "hesitant"])  # fmt: skip
    parser.add_argument("--ped-noise", type=float, default=0.1)
    parser.add_argument("--episodes", type=int, default=10_000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    ((_, av),) = resolve_avs([args.av])
    for name, ped in resolve_pedestrians(args.pedestrians, seed=args.seed):
        result = evaluate(
            "2", args.ped_noise, episodes=args.episodes, seed=args.seed, av_model=av,
            ped_model=ped, engine="vector", progress=False,
        )  # fmt: skip
        states = result.walk_state[result.collision_avoidable]
        front = AutonomousVehicle.LENGTH / 2 + result.collision_margin
        margin = states[:, Obs.DX] - front - stopping_distance(states[:, Obs.AV_SPEED])
        quantiles = {
            "TTC [s]": states[:, Obs.TTC],
            "speed [m/s]": states[:, Obs.AV_SPEED],
            "stop margin [m]": margin,
            "|dy| [m]": np.abs(states[:, Obs.DY]),
        }
        text = ", ".join(
            f"{k} {' / '.join(f'{q:.2f}' for q in np.percentile(v, [10, 50, 90]))}"
            for k, v in quantiles.items()
        ) if len(states) else "none"  # fmt: skip
        print(f"{name}: {len(states)} avoidable of {result.episodes}; 10/50/90 %: {text}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
