"""The ``highway-crosswalk`` command line.

Each subcommand is registered by one small function ``_add_<name>(subparsers)`` listed in
:data:`SUBCOMMANDS`; it builds its parser and sets ``func``, the function that runs it and
returns the exit code. A new subcommand is a new ``_add_...`` function and one entry in the list.

Bad input (a negative noise, an unknown setting, a missing model) ends with a one-line error on
stderr and exit code 2, argparse's convention, never with a traceback.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Callable, Sequence
from typing import Any

from highway_crosswalk import __version__
from highway_crosswalk.evaluation.evaluator import (
    DEFAULT_AV_NOISE,
    DEFAULT_EPISODES,
    EvaluationResult,
    evaluate,
)
from highway_crosswalk.envs.settings import SETTINGS

#: alpha_ped values of the paper's evaluation (and of the demo's table).
PAPER_PED_NOISES = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5)

#: The rows of the readable evaluation table: (result key, label, unit).
_TABLE_ROWS = (
    ("episodes", "episodes", ""),
    ("collisions", "collisions", ""),
    ("collision_rate", "collision_rate", ""),
    ("timeout_rate", "timeout_rate", ""),
    ("av_duration_mean", "av_duration_mean", "s"),
    ("ped_duration_mean", "ped_duration_mean", "s"),
)


class UsageError(Exception):
    """Bad command-line input found after parsing; reported as ``<prog>: error: ...``, exit 2."""


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line on stderr (with a pointer to ``--help``)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        """Print ``<prog>: error: <message>`` and exit with code 2 (argparse's convention)."""
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


# ----------------------------------------------------------------- argument types


def _non_negative_float(text: str) -> float:
    """argparse type: a finite number >= 0 (noise levels)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text!r}") from None
    if not math.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(f"expected a finite number >= 0, got {text!r}")
    return value


def _int_at_least(low: int) -> Callable[[str], int]:
    """argparse type: an integer >= ``low`` (1 for counts, 0 for seeds)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer >= {low}, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"expected an integer >= {low}, got {text!r}")
        return value

    return parse


_positive_int = _int_at_least(1)
_non_negative_int = _int_at_least(0)


def _setting_name(text: str) -> str:
    """argparse type: a setting name, case-insensitive ('x' is 'X')."""
    return text.upper()


# ----------------------------------------------------------------- output


def _format_value(value: Any, unit: str = "") -> str:
    if value is None:
        return "n/a (no agent arrived)"
    if isinstance(value, float):
        text = f"{value:.4f}"
    else:
        text = str(value)
    return f"{text} {unit}".rstrip()


def format_result_table(result: EvaluationResult) -> str:
    """A readable table of one evaluation: the run's parameters, then the paper's metrics.

    :param result: what :func:`~highway_crosswalk.evaluation.evaluator.evaluate` returned.
    """
    data = result.to_dict()
    header = (
        f"setting {result.setting}  alpha_ped={result.ped_noise:g}  alpha_AV={result.av_noise:g}  "
        f"eta={result.collision_margin:g} m  seed={result.seed}"
    )
    width = max(len(label) for _, label, _ in _TABLE_ROWS)
    lines = [header, "-" * len(header)]
    for key, label, unit in _TABLE_ROWS:
        lines.append(f"{label:<{width}}  {_format_value(data[key], unit)}")
    lines.append(f"{'episodes/s':<{width}}  {result.episodes_per_second:.0f}")
    return "\n".join(lines)


# ----------------------------------------------------------------- evaluate


def _add_evaluate(subparsers: argparse._SubParsersAction) -> None:
    """Register ``highway-crosswalk evaluate``."""
    parser = subparsers.add_parser(
        "evaluate",
        help="evaluate a setting (1, 2 or X): collision rate, timeout rate, times to goal",
        description=(
            "Simulate episodes of the crosswalk scenario until both agents are done (or a "
            "collision, or the timeout) with the evaluation margin eta = 0.5 m, and report "
            "episodes, collisions, collision_rate, timeout_rate, av_duration_mean and "
            "ped_duration_mean (seconds, over the episodes where that agent arrived)."
        ),
    )
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--setting", type=_setting_name, choices=list(SETTINGS),
                        help="1: DQN AV vs rule pedestrian; 2: DQN AV vs DQN pedestrian; X: both rules")
    source.add_argument("--pretrained", metavar="NAME",
                        help="a pretrained agent shipped with the package (its setting and models), "
                        "e.g. setting-1_ped-0.0; see highway_crosswalk.agents.pretrained.list_pretrained()")
    parser.add_argument("--ped-noise", type=_non_negative_float, metavar="ALPHA",
                        help="alpha_ped: the pedestrian's observation noise (>= 0; required with "
                        "--setting; default with --pretrained: the noise it was trained at)")
    parser.add_argument("--av-noise", type=_non_negative_float, default=DEFAULT_AV_NOISE,
                        metavar="ALPHA", help="alpha_AV: the AV's observation noise (default: %(default)s)")
    parser.add_argument("--episodes", type=_positive_int, default=DEFAULT_EPISODES,
                        help="number of episodes (default: %(default)s)")
    parser.add_argument("--seed", type=_non_negative_int, default=0,
                        help="seed of the run; episode i gets its own seed from (seed, i) (default: 0)")
    parser.add_argument("--av-model", metavar="PATH",
                        help="trained AV model (required for settings 1 and 2)")
    parser.add_argument("--ped-model", metavar="PATH",
                        help="trained pedestrian model (required for setting 2)")
    parser.add_argument("--json", action="store_true",
                        help="print the metrics as one JSON object on the last line of stdout")
    parser.set_defaults(func=_run_evaluate)


def _run_evaluate(args: argparse.Namespace) -> int:
    try:
        setting, av_model, ped_model, ped_noise = args.setting, args.av_model, args.ped_model, args.ped_noise
        if args.pretrained is not None:
            if av_model is not None or ped_model is not None:
                raise UsageError("--av-model and --ped-model go with --setting; --pretrained brings its own models")
            from highway_crosswalk.agents.pretrained import pretrained_path
            from highway_crosswalk.common.rundir import read_run

            run = read_run(pretrained_path(args.pretrained))
            setting, av_model, ped_model = run.setting, run.av_model, run.ped_model
            ped_noise = run.ped_noise if ped_noise is None else ped_noise
        elif ped_noise is None:
            raise UsageError("--ped-noise is required with --setting")
        result = evaluate(
            setting,
            ped_noise=ped_noise,
            av_noise=args.av_noise,
            episodes=args.episodes,
            seed=args.seed,
            av_model=av_model,
            ped_model=ped_model,
            progress=True,
        )
    except (ValueError, FileNotFoundError, RuntimeError) as err:
        raise UsageError(str(err)) from err
    if args.json:
        print(json.dumps(result.to_dict(), allow_nan=False))
    else:
        print(format_result_table(result))
    return 0


# ----------------------------------------------------------------- demo


def _add_demo(subparsers: argparse._SubParsersAction) -> None:
    """Register ``highway-crosswalk demo``."""
    parser = subparsers.add_parser(
        "demo",
        help="pretrained agents against the rule policies at alpha_ped 0 and 0.3: table, figure, video",
        description=(
            "Evaluate the rules (setting X), the pretrained setting-1 AV and the pretrained "
            "setting-2 AV and pedestrian at alpha_ped 0.0 and 0.3, print a comparison table and "
            "write comparison.json, comparison.png and episode.mp4 into the output folder."
        ),
    )
    parser.add_argument("--episodes", type=_positive_int, default=2000,
                        help="evaluation episodes per policy pair and noise level (default: %(default)s)")
    parser.add_argument("--seed", type=_non_negative_int, default=0,
                        help="seed of the evaluations and of the video (default: 0)")
    parser.add_argument("--video-episodes", type=_positive_int, default=2,
                        help="episodes in the video (default: %(default)s)")
    parser.add_argument("--out", default="demo-output",
                        help="output folder, created if needed (default: %(default)s)")
    parser.set_defaults(func=_run_demo)


def _run_demo(args: argparse.Namespace) -> int:
    from highway_crosswalk.experiments.demo import run_demo

    outcome = run_demo(args.out, episodes=args.episodes, seed=args.seed, video_episodes=args.video_episodes)
    print(f"alpha_AV = {DEFAULT_AV_NOISE:g}, eta = 0.5 m, {args.episodes} episodes per row, seed {args.seed}:")
    print(outcome["table"])
    for name in outcome["skipped"]:
        print(f"(pretrained agent {name} is not installed: its rows are left out)")
    print(f"table:  {outcome['json']}")
    print(f"figure: {outcome['figure']}")
    if outcome["video"] is not None:
        print(f"video:  {outcome['video']}")
    return 0


# ----------------------------------------------------------------- train


def _add_train(subparsers: argparse._SubParsersAction) -> None:
    """Register ``highway-crosswalk train`` (its parser: :mod:`highway_crosswalk.cli.train`)."""
    from highway_crosswalk.cli.train import add_train_parser

    add_train_parser(subparsers).set_defaults(func=_run_train)


def _run_train(args: argparse.Namespace) -> int:
    from highway_crosswalk.cli.train import run_train

    try:
        return run_train(args)
    except (ValueError, FileNotFoundError) as err:
        raise UsageError(str(err)) from err


# ----------------------------------------------------------------- video


def _add_video(subparsers: argparse._SubParsersAction) -> None:
    """Register ``highway-crosswalk video`` (it runs :func:`highway_crosswalk.evaluation.video.record_video`)."""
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
    source.add_argument("--run", metavar="RUN",
                        help="a training run directory: its config.json gives the setting and the "
                        "noises, RUN/av.zip (and RUN/pedestrian.zip in setting 2) the agents")
    source.add_argument("--setting", type=_setting_name, choices=list(SETTINGS),
                        help="1: DQN AV vs rule pedestrian; 2: DQN AV vs DQN pedestrian; X: both rules")
    source.add_argument("--pretrained", metavar="NAME",
                        help="a pretrained agent shipped with the package, e.g. setting-2_ped-0.3")
    parser.add_argument("--av-model", metavar="PATH",
                        help="trained AV model (with --setting 1 or 2)")
    parser.add_argument("--ped-model", metavar="PATH",
                        help="trained pedestrian model (with --setting 2)")
    parser.add_argument("--ped-noise", type=_non_negative_float, default=None, metavar="ALPHA",
                        help="alpha_ped (default: the run's, or 0 with --setting)")
    parser.add_argument("--av-noise", type=_non_negative_float, default=None, metavar="ALPHA",
                        help=f"alpha_AV (default: the run's, or {DEFAULT_AV_NOISE:g} with --setting)")
    parser.add_argument("--episodes", type=_positive_int, default=3,
                        help="episodes, one after the other in the file (default: %(default)s)")
    parser.add_argument("--seed", type=_non_negative_int, default=0,
                        help="seed; episode i gets its own seed from (seed, i) (default: 0)")
    parser.add_argument("--fps", type=_positive_int, default=10,
                        help="frames per second (default: %(default)s, real time)")
    parser.add_argument("--width", type=_positive_int, default=600, help="frame width [px] (default: %(default)s)")
    parser.add_argument("--height", type=_positive_int, default=200, help="frame height [px] (default: %(default)s)")
    parser.add_argument("--out", required=True, metavar="FILE",
                        help="the video to write: FILE.mp4 (H.264) or FILE.gif")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.set_defaults(func=_run_video)


def _run_video(args: argparse.Namespace) -> int:
    from highway_crosswalk.common.rundir import read_run
    from highway_crosswalk.evaluation.video import record_video

    try:
        if args.run is not None or args.pretrained is not None:
            if args.av_model is not None or args.ped_model is not None:
                raise UsageError("--av-model and --ped-model go with --setting; --run and "
                                 "--pretrained take the run's own models")
            if args.pretrained is not None:
                from highway_crosswalk.agents.pretrained import pretrained_path

                run = read_run(pretrained_path(args.pretrained))
            else:
                run = read_run(args.run)
            setting, av_model, ped_model = run.setting, run.av_model, run.ped_model
            ped_noise = run.ped_noise if args.ped_noise is None else args.ped_noise
            av_noise = run.av_noise if args.av_noise is None else args.av_noise
        else:
            setting, av_model, ped_model = args.setting, args.av_model, args.ped_model
            ped_noise = 0.0 if args.ped_noise is None else args.ped_noise
            av_noise = DEFAULT_AV_NOISE if args.av_noise is None else args.av_noise
        result = record_video(
            args.out, setting=setting, av_model=av_model, ped_model=ped_model,
            ped_noise=ped_noise, av_noise=av_noise, episodes=args.episodes, seed=args.seed,
            fps=args.fps, env_config={"screen_width": args.width, "screen_height": args.height},
            progress=not args.no_progress,
        )
    except (ValueError, FileNotFoundError, RuntimeError) as err:
        raise UsageError(str(err)) from err
    print(result.summary())
    return 0


# ----------------------------------------------------------------- sweep, plot, analyse, report


def _add_sweep(subparsers: argparse._SubParsersAction) -> None:
    """Register ``highway-crosswalk sweep``."""
    from highway_crosswalk.experiments.sweep import BACKENDS, TRAINERS

    parser = subparsers.add_parser(
        "sweep",
        help="the paper's noise sweep: settings x alpha_ped x seeds, trained and evaluated in parallel",
        description=(
            "Run every (setting, alpha_ped, seed): settings 1 and 2 are trained, then evaluated "
            "with eta = 0.5 m; setting X is evaluated. Writes OUT/results.csv (one row per run), "
            "OUT/summary.csv (median and 10/90 % quantiles per setting and alpha_ped) and each "
            "run's files and log under OUT/runs/. Running it again skips finished runs and "
            "finishes the others; a failed run is recorded and does not stop the rest."
        ),
    )
    parser.add_argument("--settings", nargs="+", type=_setting_name, choices=list(SETTINGS),
                        default=["1", "2", "X"], help="settings to run (default: 1 2 X)")
    parser.add_argument("--ped-noise", nargs="+", type=_non_negative_float, metavar="ALPHA",
                        default=list(PAPER_PED_NOISES),
                        help="alpha_ped levels (default: the paper's 0 0.1 0.2 0.3 0.4 0.5)")
    parser.add_argument("--av-noise", type=_non_negative_float, default=DEFAULT_AV_NOISE,
                        metavar="ALPHA", help="alpha_AV (default: %(default)s)")
    parser.add_argument("--seeds", type=_positive_int, default=8,
                        help="seeds per (setting, alpha_ped): 0 .. SEEDS-1 (default: %(default)s, the paper's)")
    parser.add_argument("--episodes", type=_positive_int, default=8000,
                        help="training episodes of settings 1 and 2 (default: %(default)s, the paper's)")
    parser.add_argument("--eval-episodes", type=_positive_int, default=DEFAULT_EPISODES,
                        help="evaluation episodes per run (default: %(default)s)")
    parser.add_argument("--out", required=True, help="sweep directory, created if needed")
    parser.add_argument("--workers", type=_positive_int, default=None,
                        help="parallel runs, and with the fleet trainer the number of fleets "
                        "(default: the number of cores)")
    parser.add_argument("--backend", choices=list(BACKENDS), default="local",
                        help="local process pool or Ray (default: %(default)s)")
    parser.add_argument("--ray-address", default=None, metavar="ADDR",
                        help="Ray cluster to join (default: start a local Ray)")
    parser.add_argument("--trainer", choices=sorted(TRAINERS), default=None,
                        help="trainer of settings 1 and 2: fleet (the pending runs as WORKERS "
                        "batched fleets side by side, one process and core each) or sb3 (one "
                        "CrosswalkDQN run per worker; both checkpointed and resumable). Default: "
                        "fleet with the local backend, sb3 with Ray (whose tasks are single runs)")
    parser.add_argument("--device", choices=["cpu", "cuda"], default=None,
                        help="torch device of the fleet trainer (default: cuda where torch sees a "
                        "GPU, else cpu)")
    parser.set_defaults(func=_run_sweep)


def _run_sweep(args: argparse.Namespace) -> int:
    from highway_crosswalk.experiments.sweep import default_fleet_device, make_specs, run_sweep

    try:
        specs = make_specs(args.settings, args.ped_noise, args.seeds, av_noise=args.av_noise,
                           episodes=args.episodes, eval_episodes=args.eval_episodes,
                           trainer=args.trainer or ("sb3" if args.backend == "ray" else "fleet"))
        outcome = run_sweep(specs, args.out, workers=args.workers, backend=args.backend,
                            ray_address=args.ray_address, device=args.device or default_fleet_device())
    except (ValueError, RuntimeError) as err:
        raise UsageError(str(err)) from err
    except KeyboardInterrupt:
        print(f"interrupted: the running fleets and runs kept their checkpoints; the same command "
              f"resumes them (results so far: {os.path.join(args.out, 'results.csv')})", file=sys.stderr)
        return 130
    print(f"{len(outcome.executed)} run(s) executed, {len(outcome.skipped)} skipped as finished, "
          f"{len(outcome.failed)} failed")
    for run_id in outcome.failed:
        print(f"  failed: {run_id} (see {os.path.join(args.out, 'runs', run_id, 'run.log')})")
    print(f"results: {os.path.join(args.out, 'results.csv')}; summary: {os.path.join(args.out, 'summary.csv')}")
    return 1 if outcome.failed else 0


def _add_plot(subparsers: argparse._SubParsersAction) -> None:
    """Register ``highway-crosswalk plot``."""
    parser = subparsers.add_parser(
        "plot",
        help="the paper's figures (PNG and SVG) from a sweep directory",
        description=(
            "Per setting: the collision rate against alpha_ped (median, 10-90 % band) and the AV "
            "and pedestrian times to goal; and the settings' collision rates side by side."
        ),
    )
    parser.add_argument("sweep", metavar="SWEEP", help="a directory written by `highway-crosswalk sweep`")
    parser.add_argument("--out", default=None, help="where to write the figures (default: SWEEP)")
    parser.set_defaults(func=_run_plot)


def _run_plot(args: argparse.Namespace) -> int:
    from highway_crosswalk.experiments.plotting import plot_sweep

    try:
        paths = plot_sweep(args.sweep, args.out)
    except ValueError as err:
        raise UsageError(str(err)) from err
    for path in paths:
        print(path)
    return 0


def _add_analyse(subparsers: argparse._SubParsersAction) -> None:
    """Register ``highway-crosswalk analyse``."""
    parser = subparsers.add_parser(
        "analyse",
        help="behaviour of one run: an episode over time, TTC when pedestrians start to walk",
        description=(
            "For a training run (or a setting-X sweep run): plot one evaluation episode over time "
            "(AV speed, its acceleration action, TTC, the pedestrian's action), and over many "
            "evaluation episodes the distribution of the TTC at which the pedestrian starts to "
            "walk and the share of crossings started below 3 s, by starting side. Writes "
            "RUN/analysis/."
        ),
    )
    parser.add_argument("run", metavar="RUN", help="a run directory (train --out, or SWEEP/runs/<id>)")
    parser.add_argument("--episodes", type=_positive_int, default=1000,
                        help="evaluation episodes for the statistics (default: %(default)s)")
    parser.add_argument("--seed", type=_non_negative_int, default=None,
                        help="evaluation seed (default: the run's seed + 2,000,000)")
    parser.add_argument("--out", default=None, help="output directory (default: RUN/analysis)")
    parser.set_defaults(func=_run_analyse)


def _run_analyse(args: argparse.Namespace) -> int:
    from highway_crosswalk.evaluation.analysis import analyse_run

    try:
        summary = analyse_run(args.run, episodes=args.episodes, seed=args.seed, out=args.out)
    except (ValueError, RuntimeError) as err:
        raise UsageError(str(err)) from err
    for side in ("all", "left", "right"):
        entry = summary["crossings"][side]
        index = entry["chicken_index"]
        shown = "n/a" if index is None else f"{100 * index:.1f} %"
        print(f"{side:>5}: {entry['crossings']} crossings, started in front of the AV at 0 <= TTC < 3 s: {shown}")
    for path in summary["files"]:
        print(path)
    return 0


def _add_report(subparsers: argparse._SubParsersAction) -> None:
    """Register ``highway-crosswalk report``."""
    parser = subparsers.add_parser(
        "report",
        help="write the reproduction page (figures and a table of numbers) from sweep directories",
        description=(
            "Read the sweeps' sweep.json, results.csv and summary.csv, draw the paper's figures "
            "from all of them together and write a Markdown page with the commands that were run "
            "and a table of the numbers."
        ),
    )
    parser.add_argument("sweeps", nargs="+", metavar="SWEEP", help="sweep directories")
    parser.add_argument("--out", default="docs/reproduction.md", help="the page to write (default: %(default)s)")
    parser.add_argument("--figures", default=None,
                        help="where the figures go (default: assets/reproduction beside the page)")
    parser.add_argument("--note", default="", help="a paragraph placed after the introduction")
    parser.set_defaults(func=_run_report)


def _run_report(args: argparse.Namespace) -> int:
    from highway_crosswalk.experiments.report import write_report

    try:
        path = write_report(args.sweeps, args.out, args.figures, note=args.note)
    except (ValueError, FileNotFoundError) as err:
        raise UsageError(str(err)) from err
    print(path)
    return 0


# ----------------------------------------------------------------- entry point

#: Functions that register one subcommand each, in the order ``--help`` lists them.
SUBCOMMANDS: list[Callable[[argparse._SubParsersAction], None]] = [
    _add_evaluate, _add_demo, _add_train, _add_video, _add_sweep, _add_plot, _add_analyse, _add_report,
]


def build_parser() -> argparse.ArgumentParser:
    """The ``highway-crosswalk`` parser with every subcommand of :data:`SUBCOMMANDS`."""
    parser = _Parser(
        prog="highway-crosswalk",
        description="An AV and a pedestrian at an unmarked crosswalk (Trumpp, Bayerlein, "
        "Gesbert, IEEE IV 2022): evaluation and demos.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for add in SUBCOMMANDS:
        add(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code (0 on success, 2 on bad input).

    :param argv: the arguments without the program name (default: ``sys.argv[1:]``).
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exit_:  # --help, --version, or argparse's usage error (code 2)
        return exit_.code if isinstance(exit_.code, int) else 0 if exit_.code is None else 2
    try:
        return int(args.func(args))
    except UsageError as err:
        message = " ".join(str(err).split())  # one line, whatever the message held
        print(f"{parser.prog} {args.command}: error: {message}", file=sys.stderr)
        return 2
