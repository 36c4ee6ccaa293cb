"""How fast the crosswalk scene renders offscreen: frames per second of ``env.render()``.

    python benchmarks/render_speed.py [--frames N] [--width W] [--height H] [--no-hud]

Reports the render call alone (the state changes every frame, the camera and background are
cached per episode) and a full step + render loop. Run it on one core for the project's
target (>= 200 frames/s at 600x200), e.g. ``taskset -c 0 python benchmarks/render_speed.py``.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")

import gymnasium as gym  # noqa: E402

import highway_crosswalk  # noqa: E402,F401  (registers the ids)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=2000)
    parser.add_argument("--width", type=int, default=600)
    parser.add_argument("--height", type=int, default=200)
    parser.add_argument("--no-hud", action="store_true")
    args = parser.parse_args()

    config = {"screen_width": args.width, "screen_height": args.height, "show_hud": not args.no_hud}
    env = gym.make("crosswalk-v0", render_mode="rgb_array", config=config)
    env.reset(seed=0)
    env.render()  # first call: creates the viewer and the episode's background

    # Render alone, on a state that changes every frame (steps are not timed).
    render_time, frames, episodes = 0.0, 0, 1
    while frames < args.frames:
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
            episodes += 1
        start = time.perf_counter()
        env.render()
        render_time += time.perf_counter() - start
        frames += 1

    # Step + render, as a video recorder would run it.
    env.reset(seed=1)
    start = time.perf_counter()
    for _ in range(args.frames):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
        env.render()
    loop_time = time.perf_counter() - start
    env.close()

    print(
        f"{args.width}x{args.height}, hud={'off' if args.no_hud else 'on'}: "
        f"render {frames / render_time:,.0f} frames/s ({1e3 * render_time / frames:.3f} ms/frame, "
        f"{episodes} episodes, each new background included); "
        f"step + render {args.frames / loop_time:,.0f} frames/s"
    )


if __name__ == "__main__":
    main()
