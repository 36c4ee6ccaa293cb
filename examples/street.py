"""More of the street: three pedestrians and rows of parked cars (the ``urban-v1`` scene), the
cautious rule AV against the paper's setting-1 AV dropped into the same street.

The paper's AV observes one pedestrian (10 numbers); here it sees the nearest of the AV's slot
observation (``rules.on_street``). Writes a frame where a parked car hides a pedestrian (its
sight line red), the first one found.

    python examples/street.py --episodes 500 --frame hidden.png
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import imageio.v3 as iio

import highway_crosswalk  # noqa: F401  (registers the ids)
from highway_crosswalk import evaluate
from highway_crosswalk.agents.pretrained import pretrained_path
from highway_crosswalk.envs.street import street_scene


def hidden_frame(path: str, seeds: int = 50) -> int | None:
    """Write the first frame (over ``seeds`` episodes of the rules) in which a pedestrian on
    the street is hidden from the AV; return its seed."""
    config = {**street_scene("urban-v1"), "av_policy": "cautious", "screen_width": 900}
    env = gym.make("crosswalk-pedestrian-v0", config=config, render_mode="rgb_array")
    for seed in range(seeds):
        env.reset(seed=seed)
        for _ in range(60):
            scene = env.unwrapped.scene
            on_street = [env.unwrapped.time >= p.appears_at for p in scene.pedestrians]
            if any(here and not seen for here, seen in zip(on_street, scene.visible, strict=True)):
                iio.imwrite(path, env.render())
                env.close()
                return seed
            _, _, terminated, truncated, _ = env.step(0)  # the controlled pedestrian waits
            if terminated or truncated:
                break
    env.close()
    return None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=500, help="per AV (default: %(default)s)")
    parser.add_argument("--ped-noise", type=float, default=0.1, help="alpha_ped (%(default)s)")
    parser.add_argument("--frame", default="hidden.png", help="where the frame goes")
    args = parser.parse_args()

    street = street_scene("urban-v1")
    paper_av = pretrained_path("setting-1_ped-0.1") / "av.zip"
    runs = {
        "cautious rule": dict(setting="X"),
        "paper's setting-1 AV (alpha_ped 0.1)": dict(setting="1", av_model=paper_av),
    }
    for name, agents in runs.items():
        result = evaluate(
            agents.pop("setting"),
            ped_noise=args.ped_noise,
            episodes=args.episodes,
            env_config=street,
            progress=False,
            **agents,
        )
        print(
            f"{name}: collisions {result.collision_rate:.2%} "
            f"(avoidable {result.avoidable_collisions}, unavoidable "
            f"{result.unavoidable_collisions}), timeouts {result.timeout_rate:.2%}, "
            f"AV time {result.av_duration_mean:.2f} s"
        )
    seed = hidden_frame(args.frame)
    print(f"a hidden pedestrian (seed {seed}): {args.frame}")


if __name__ == "__main__":
    main()
