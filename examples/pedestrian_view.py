"""The pedestrian's view: ``crosswalk-pedestrian-v0``, where the pedestrian acts and the AV
follows a rule (the best response, the default ``av_policy``).

Prints the pedestrian's observation (un-scaled to physical units) for the first steps of an
episode, then plays episodes with a simple "wait for a gap of at least --gap seconds" policy
and reports each episode's outcome and return.

    python examples/pedestrian_view.py --episodes 5 --ped-noise 0.3
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import highway_crosswalk  # noqa: F401  (registers the ids)
from highway_crosswalk import Obs, PedestrianAction

UNITS = {
    Obs.TTC: "s",
    Obs.PEDESTRIAN_SPEED: "m/s",
    Obs.WALKING_SPEED: "m/s",
    Obs.AV_SPEED: "m/s",
    Obs.AV_ACCELERATION: "m/s^2",
    Obs.DX: "m",
    Obs.DY: "m",
    Obs.PDTC: "m",
    Obs.STREET_WIDTH: "m",
    Obs.SIDE: "-",
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=5, help="episodes (default: %(default)s)")
    parser.add_argument(
        "--ped-noise", type=float, default=0.0, help="alpha_ped (default: %(default)s)"
    )
    parser.add_argument(
        "--gap",
        type=float,
        default=3.0,
        help="walk once the observed TTC is at least this [s] (default: %(default)s)",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed (default: %(default)s)")
    args = parser.parse_args()

    env = gym.make(
        "crosswalk-pedestrian-v0",
        config={"pedestrian_noise": args.ped_noise, "av_policy": "best_response"},
    )
    print(f"action space {env.action_space}, observation space {env.observation_space}")
    scale = np.asarray(env.unwrapped.config["observation_scale"])

    for episode in range(args.episodes):
        obs, info = env.reset(seed=args.seed + episode)
        ped = env.unwrapped.pedestrian
        if episode == 0:
            print(
                f"episode 0: street {env.unwrapped.street.width} m, side {env.unwrapped.side}, "
                f"v_walk {ped.walking_speed} m/s"
            )
        total, done, step, walking = 0.0, False, 0, False
        while not done:
            physical = obs * scale  # the observation is divided by these constants
            ttc, passed = physical[Obs.TTC], -physical[Obs.DX]
            walking = walking or ttc >= args.gap or passed >= 4.0
            action = PedestrianAction.WALK if walking else PedestrianAction.WAIT
            if episode == 0 and step < 3:
                shown = "  ".join(f"{o.name}={physical[o]:.2f}{UNITS[o]}" for o in Obs)
                print(f"  step {step}: {shown} -> {action.name}")
            obs, reward, terminated, truncated, info = env.step(action)
            total += float(reward)
            step += 1
            done = terminated or truncated
        outcome = "collision" if info["collision"] else "timeout" if truncated else "arrived"
        print(
            f"episode {episode}: {outcome} after {info['time']:.1f} s, "
            f"pedestrian return {total:.2f}"
        )
    env.close()


if __name__ == "__main__":
    main()
