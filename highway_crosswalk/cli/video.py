"""``highway-crosswalk video``: episodes recorded offscreen as an MP4 or GIF."""

from __future__ import annotations

import argparse

from highway_crosswalk.agents.pretrained import pretrained_path
from highway_crosswalk.cli.common import (
    UsageError,
    input_errors,
    non_negative_float,
    non_negative_int,
    positive_int,
    setting_name,
)
from highway_crosswalk.common.rundir import read_run
from highway_crosswalk.envs.settings import PAPER_AV_NOISE, SETTINGS


def add(subparsers: argparse._SubParsersAction) -> None:
    """Register ``highway-crosswalk video``.

    It runs :func:`highway_crosswalk.evaluation.video.record_video`.
    """
    parser = subparsers.add_parser(
        "video",
        help="record episodes offscreen as an MP4 or GIF, every step, with the heads-up display",
        description=(
            "Run episodes of a setting (eta = 0.5 m, as in evaluation) and write every "
            "simulation step as a frame (an episode of n steps gives n + 1 frames: the reset "
            "state, then one per step), with the HUD: time, AV speed and acceleration action, "
            "TTC, the pedestrian's action, the noise levels and a collision banner. The agents "
            "come from a training run (--run) or from a setting's rules and given models "
            "(--setting). Episode i is reset with the same seed as in `evaluate`."
        ),
    )
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument(
        "--run",
        metavar="RUN",
        help="a training run directory: its config.json gives the setting and the "
        "noises, RUN/av.zip (and RUN/pedestrian.zip in setting 2) the agents",
    )
    source.add_argument(
        "--setting",
        type=setting_name,
        choices=list(SETTINGS),
        help="1: DQN AV vs rule pedestrian; 2: DQN AV vs DQN pedestrian; X: both rules",
    )
    source.add_argument(
        "--pretrained",
        metavar="NAME",
        help="a pretrained agent shipped with the package, e.g. setting-2_ped-0.3",
    )
    parser.add_argument(
        "--av-model", metavar="PATH", help="trained AV model (with --setting 1 or 2)"
    )
    parser.add_argument(
        "--ped-model", metavar="PATH", help="trained pedestrian model (with --setting 2)"
    )
    parser.add_argument(
        "--ped-noise",
        type=non_negative_float,
        default=None,
        metavar="ALPHA",
        help="alpha_ped (default: the run's, or 0 with --setting)",
    )
    parser.add_argument(
        "--av-noise",
        type=non_negative_float,
        default=None,
        metavar="ALPHA",
        help=f"alpha_AV (default: the run's, or {PAPER_AV_NOISE:g} with --setting)",
    )
    parser.add_argument(
        "--episodes",
        type=positive_int,
        default=3,
        help="episodes, one after the other in the file (default: %(default)s)",
    )
    parser.add_argument(
        "--seed",
        type=non_negative_int,
        default=0,
        help="seed; episode i gets its own seed from (seed, i) (default: 0)",
    )
    parser.add_argument(
        "--fps",
        type=positive_int,
        default=10,
        help="frames per second (default: %(default)s, real time)",
    )
    parser.add_argument(
        "--width", type=positive_int, default=600, help="frame width [px] (default: %(default)s)"
    )
    parser.add_argument(
        "--height", type=positive_int, default=200, help="frame height [px] (default: %(default)s)"
    )
    parser.add_argument(
        "--out",
        required=True,
        metavar="FILE",
        help="the video to write: FILE.mp4 (H.264) or FILE.gif",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the command for parsed ``args``; returns the exit code."""
    from highway_crosswalk.evaluation.video import record_video

    with input_errors():
        if args.run is not None or args.pretrained is not None:
            if args.av_model is not None or args.ped_model is not None:
                raise UsageError(
                    "--av-model and --ped-model go with --setting; --run and "
                    "--pretrained take the run's own models"
                )
            if args.pretrained is not None:
                info = read_run(pretrained_path(args.pretrained))
            else:
                info = read_run(args.run)
            setting, av_model, ped_model = info.setting, info.av_model, info.ped_model
            ped_noise = info.ped_noise if args.ped_noise is None else args.ped_noise
            av_noise = info.av_noise if args.av_noise is None else args.av_noise
        else:
            setting, av_model, ped_model = args.setting, args.av_model, args.ped_model
            ped_noise = 0.0 if args.ped_noise is None else args.ped_noise
            av_noise = PAPER_AV_NOISE if args.av_noise is None else args.av_noise
        result = record_video(
            args.out,
            setting=setting,
            av_model=av_model,
            ped_model=ped_model,
            ped_noise=ped_noise,
            av_noise=av_noise,
            episodes=args.episodes,
            seed=args.seed,
            fps=args.fps,
            env_config={"screen_width": args.width, "screen_height": args.height},
            progress=not args.no_progress,
        )
    print(result.summary())
    return 0
