"""Record episodes as a GIF or MP4 with :func:`highway_crosswalk.evaluation.video.record_video`.

By default setting X (both rule policies) at alpha_ped = 0.3; pass --av-model / --ped-model
and --setting 1 or 2 for trained agents. The same as ``highway-crosswalk video``.

    python examples/record_video.py --out crosswalk.gif --episodes 3
"""

from __future__ import annotations

import argparse

from highway_crosswalk.evaluation.video import record_video


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out", default="crosswalk.gif", help="FILE.gif or FILE.mp4 (default: %(default)s)"
    )
    parser.add_argument("--setting", default="X", help="1, 2 or X (default: %(default)s)")
    parser.add_argument("--av-model", default=None, help="trained AV model (settings 1 and 2)")
    parser.add_argument("--ped-model", default=None, help="trained pedestrian model (setting 2)")
    parser.add_argument(
        "--ped-noise", type=float, default=0.3, help="alpha_ped (default: %(default)s)"
    )
    parser.add_argument("--episodes", type=int, default=3, help="episodes (default: %(default)s)")
    parser.add_argument("--seed", type=int, default=0, help="seed (default: %(default)s)")
    args = parser.parse_args()

    result = record_video(
        args.out,
        setting=args.setting,
        av_model=args.av_model,
        ped_model=args.ped_model,
        ped_noise=args.ped_noise,
        episodes=args.episodes,
        seed=args.seed,
    )
    print(result.summary())


if __name__ == "__main__":
    main()
