"""Plug in your own pedestrian: any object with SB3's ``predict(obs, deterministic=...)``.

``CautiousPedestrian`` waits for a larger gap than the paper's rule pedestrian (3 s). It is
used in two ways:

1. as the environment's ``pedestrian_policy`` in ``crosswalk-v0``, where an AV (here a random
   one, or your learner) acts and the pedestrian follows it;
2. in :func:`highway_crosswalk.evaluation.evaluator.evaluate`, as the pedestrian of setting 2,
   with the best-response rule (``highway_crosswalk.AVBestResponse``) as the AV, next to
   setting X (both rules) on the same episodes.

    python examples/custom_pedestrian_policy.py --episodes 2000 --gap 4.5
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import highway_crosswalk
from highway_crosswalk import Obs, PedestrianAction
from highway_crosswalk.envs.config import DEFAULT_OBSERVATION_SCALE
from highway_crosswalk.evaluation.evaluator import evaluate


class CautiousPedestrian:
    """Walk once the observed TTC is at least ``gap`` seconds or the AV has passed the crossing
    by ``passed`` metres; once walking, keep walking (read off the observed speed).

    :param gap: the smallest gap it accepts [s] (the paper's rule pedestrian: 3 s).
    :param passed: walk once the AV's centre is this far past the crossing [m].
    :param observation_scale: the env's ``observation_scale`` (observations arrive divided by it;
        default: the env's default).
    """

    def __init__(
        self, gap: float = 4.5, passed: float = 4.0, observation_scale=DEFAULT_OBSERVATION_SCALE
    ) -> None:
        self.gap, self.passed = gap, passed
        self.scale = np.asarray(observation_scale, dtype=float)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """SB3's signature: one observation (10,) or a batch (n, 10) -> (actions, state)."""
        obs = np.asarray(observation, dtype=float)
        physical = np.atleast_2d(obs) * self.scale
        walk = (
            (physical[:, Obs.PEDESTRIAN_SPEED] != 0.0)
            | (physical[:, Obs.TTC] >= self.gap)
            | (-physical[:, Obs.DX] >= self.passed)
        )
        actions = np.where(walk, PedestrianAction.WALK, PedestrianAction.WAIT).astype(np.int64)
        return (actions[0] if obs.ndim == 1 else actions), state


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--episodes", type=int, default=2000, help="evaluation episodes (default: %(default)s)"
    )
    parser.add_argument(
        "--gap", type=float, default=4.5, help="accepted gap [s] (default: %(default)s)"
    )
    parser.add_argument(
        "--ped-noise", type=float, default=0.3, help="alpha_ped (default: %(default)s)"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed (default: %(default)s)")
    args = parser.parse_args()
    pedestrian = CautiousPedestrian(gap=args.gap)

    # 1. In the gymnasium env: the AV acts (randomly here), the pedestrian is ours.
    env = gym.make(
        "crosswalk-v0", config={"pedestrian_policy": pedestrian, "pedestrian_noise": args.ped_noise}
    )
    env.action_space.seed(args.seed)
    env.reset(seed=args.seed)
    done, steps = False, 0
    while not done:
        _, _, terminated, truncated, info = env.step(env.action_space.sample())
        done, steps = terminated or truncated, steps + 1
    print(
        f"crosswalk-v0 with CautiousPedestrian: {steps} steps, collision={info['collision']}, "
        f"pedestrian arrived={info['pedestrian_arrived']}"
    )
    env.close()

    # 2. Evaluated against the best-response AV (setting 2's slots), next to setting X.
    ours = evaluate(
        "2",
        ped_noise=args.ped_noise,
        episodes=args.episodes,
        seed=args.seed,
        av_model=highway_crosswalk.AVBestResponse(),
        ped_model=pedestrian,
        progress=False,
    )
    rule = evaluate(
        "X", ped_noise=args.ped_noise, episodes=args.episodes, seed=args.seed, progress=False
    )
    print(f"alpha_ped={args.ped_noise:g}, {args.episodes} episodes each, eta = 0.5 m")
    for name, r in (
        (f"CautiousPedestrian (gap {args.gap:g} s)", ours),
        ("rule pedestrian (3 s)", rule),
    ):
        print(
            f"{name:<32} collision_rate {r.collision_rate:.4f}  timeout_rate {r.timeout_rate:.4f}  "
            f"ped_duration_mean {r.ped_duration_mean:.2f} s"
        )


if __name__ == "__main__":
    main()
