"""``highway-crosswalk report``: the reproduction page from sweep directories."""

from __future__ import annotations

import argparse
from pathlib import Path

from highway_crosswalk.cli.common import input_errors


def add(subparsers: argparse._SubParsersAction) -> None:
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
    parser.add_argument(
        "--out", default="docs/reproduction.md", help="the page to write (default: %(default)s)"
    )
    parser.add_argument(
        "--figures",
        default=None,
        help="where the figures go (default: assets/reproduction beside the page)",
    )
    notes = parser.add_mutually_exclusive_group()
    notes.add_argument("--note", default="", help="a paragraph placed after the introduction")
    notes.add_argument(
        "--note-file",
        default=None,
        metavar="FILE",
        help="the same paragraph(s) read from a Markdown file (kept beside the results)",
    )
    parser.add_argument(
        "--before",
        nargs="+",
        default=[],
        metavar="SWEEP",
        help="earlier sweep directories: a table puts their medians beside these sweeps'",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the command for parsed ``args``; returns the exit code."""
    from highway_crosswalk.experiments.report import write_report

    with input_errors((ValueError, OSError)):
        note = args.note
        if args.note_file is not None:
            note = Path(args.note_file).read_text(encoding="utf-8").strip()
        path = write_report(args.sweeps, args.out, args.figures, note=note, before=args.before)
    print(path)
    return 0
