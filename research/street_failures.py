"""How an AV fails on a street: its collisions by kind, and where it stands when it times out.

    python research/street_failures.py --av runs/street-v1/runs/RUN/av.zip --episodes 1500

Runs ``--episodes`` episodes of the named street (reference env, TTC-rule pedestrians,
alpha_ped ``--ped-noise``, eta 0.5 m, seeds 0 ..), the AV greedy. Prints the collisions by
(avoidable or not, the first pedestrian or another, the AV faster than 5 m/s or not), then
for each timeout the AV's x [m] and speed [m/s] and every pedestrian's (dx from the AV [m],
walking, arrived, y [m]).
"""

from __future__ import annotations

import argparse
import collections

import gymnasium as gym
import numpy as np

import highway_crosswalk  # noqa: F401
from highway_crosswalk.agents import load_agent
from highway_crosswalk.envs.street import street_scene
from highway_crosswalk.evaluation.avoidability import avoidable


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--av", required=True, help="the AV's model zip")
    parser.add_argument("--scene", default="urban-v1", help="named street (%(default)s)")
    parser.add_argument("--ped-noise", type=float, default=0.1, help="alpha_ped (%(default)s)")
    parser.add_argument("--episodes", type=int, default=1500, help="(%(default)s)")
    parser.add_argument("--show", type=int, default=12, help="timeouts to print (%(default)s)")
    args = parser.parse_args()
    model = load_agent(args.av, "av")
    config = {**street_scene(args.scene), "pedestrian_noise": args.ped_noise}
    env = gym.make("crosswalk-v0", config={**config, "collision_margin": 0.5})
    kinds: collections.Counter = collections.Counter()
    timeouts = []
    for seed in range(args.episodes):
        obs, info = env.reset(seed=seed)
        terminated = truncated = False
        while not (terminated or truncated):
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(int(action))
        u = env.unwrapped
        scene = u.scene
        if info["collision"]:
            start = scene.walk_states[max(scene.hit, 0)]
            could = not np.isnan(start).any() and bool(avoidable(start[None], 0.5)[0])
            kinds[
                (
                    "avoidable" if could else "unavoidable",
                    "first pedestrian" if scene.hit == 0 else "another",
                    "AV > 5 m/s" if u.av.speed > 5 else "AV <= 5 m/s",
                )
            ] += 1
        elif truncated:
            peds = [
                (
                    round(p.position[0] - u.av.position[0], 1),
                    p.walking,
                    p.arrived,
                    round(p.position[1], 1),
                )  # fmt: skip
                for p in scene.pedestrians
            ]
            timeouts.append((seed, round(u.av.position[0], 1), round(u.av.speed, 2), peds))
    for kind, count in sorted(kinds.items()):
        print(*kind, count, sep="  ")
    standing = sum(speed == 0.0 for _, _, speed, _ in timeouts)
    crossed = sum(all(p[2] for p in peds) for *_, peds in timeouts)
    print(f"timeouts {len(timeouts)}: AV standing {standing}, every pedestrian across {crossed}")
    for row in timeouts[: args.show]:
        print(*row)


if __name__ == "__main__":
    main()
