"""Many episodes at once: ``gymnasium.make_vec("crosswalk-v0", num_envs=N)`` is the batched
vector env, here driven by the level-1 best-response AV (one batched ``predict`` per step)
against the TTC-rule pedestrian: setting X as arrays.

Counts how the episodes end, then replays the first collision (if any) in the reference
highway-env env, which draws the same numbers, and writes its last frame as a PNG.

    python examples/vector_rollout.py --num-envs 1024 --episodes 20000 --ped-noise 0.5
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import imageio.v3 as iio
import numpy as np

import highway_crosswalk  # noqa: F401  (registers the ids)
from highway_crosswalk import AVBestResponse


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-envs", type=int, default=1024, help="N (default: %(default)s)")
    parser.add_argument(
        "--episodes", type=int, default=20_000, help="episodes to end (default: %(default)s)"
    )
    parser.add_argument(
        "--ped-noise", type=float, default=0.5, help="alpha_ped (default: %(default)s)"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed (default: %(default)s)")
    parser.add_argument(
        "--frame", default="collision.png", help="where the replay's last frame goes"
    )
    args = parser.parse_args()

    envs = gym.make_vec(
        "crosswalk-v0", num_envs=args.num_envs, config={"pedestrian_noise": args.ped_noise}
    )
    av = AVBestResponse()  # the env's default observation scale
    obs, _ = envs.reset(seed=args.seed)
    actions_so_far: list[list[int]] = [[] for _ in range(args.num_envs)]
    ended = collisions = steps = 0
    replayed = False
    restarting = np.zeros(args.num_envs, dtype=bool)  # NEXT_STEP: this step restarts them
    start = time.perf_counter()
    while ended < args.episodes:
        actions, _ = av.predict(obs)
        for slot, action in enumerate(actions.tolist()):
            if not restarting[slot]:  # (a restarting environment ignores its action)
                actions_so_far[slot].append(action)
        obs, _, terminated, truncated, infos = envs.step(actions)
        steps += args.num_envs
        done = terminated | truncated
        ended += int(done.sum())
        collisions += int((infos["collision"] & done).sum())
        hit = np.flatnonzero(infos["collision"] & done)
        if len(hit) and not replayed:
            # the slot's episode is still the one that ended (it restarts at the next step)
            replay = envs.unwrapped.reference_env(int(hit[0]), render_mode="rgb_array")
            for action in actions_so_far[hit[0]]:
                _, _, _, _, info = replay.step(action)
            iio.imwrite(args.frame, replay.render())
            print(f"replayed a collision in the reference env: collision={info['collision']}, "
                  f"{info['time']:.1f} s; last frame in {args.frame}")  # fmt: skip
            replayed = True
        for slot in np.flatnonzero(done):
            actions_so_far[slot] = []
        restarting = done
    elapsed = time.perf_counter() - start
    print(f"{ended} episodes, {collisions} collisions: collision rate {collisions / ended:.4%}")
    print(f"{steps:,} env steps in {elapsed:.1f} s ({steps / elapsed:,.0f} steps/s)")


if __name__ == "__main__":
    main()
