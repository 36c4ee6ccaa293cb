"""The ``highway-crosswalk`` command line.

Each command is one module of this package with ``add(subparsers)``, which builds its parser
and sets ``func``, the function that runs it and returns the exit code; :data:`COMMANDS` lists
them in the order ``--help`` shows. A new command is a new module and one entry in the list.

Bad input (a negative noise, an unknown setting, a missing model) ends with a one-line error on
stderr and exit code 2, argparse's convention, never with a traceback.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from highway_crosswalk import __version__
from highway_crosswalk.cli import analyse, demo, evaluate, plot, report, sweep, train, tune, video
from highway_crosswalk.cli.common import AddCommand, Parser, UsageError

#: The commands' ``add`` functions, in the order ``--help`` lists them.
COMMANDS: list[AddCommand] = [
    evaluate.add,
    demo.add,
    train.add,
    video.add,
    sweep.add,
    tune.add,
    plot.add,
    analyse.add,
    report.add,
]


def build_parser() -> argparse.ArgumentParser:
    """The ``highway-crosswalk`` parser with every command of :data:`COMMANDS`."""
    parser = Parser(
        prog="highway-crosswalk",
        description="An AV and a pedestrian at an unmarked crosswalk (Trumpp, Bayerlein, "
        "Gesbert, IEEE IV 2022): evaluation, training, sweeps, figures and videos.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for add in COMMANDS:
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
