"""The ``highway-crosswalk`` command line: argparse only, one module per command."""

from __future__ import annotations

from highway_crosswalk.cli.main import build_parser, main

__all__ = ["build_parser", "main"]
