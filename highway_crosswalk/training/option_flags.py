"""The training options' command-line flags: one flag per row of
:data:`~highway_crosswalk.training.options.OPTIONS`, in ``--help`` sections by the table's
groups, and the complete options of the flags a command was given."""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from typing import Any

from highway_crosswalk.training.options import GROUPS, OPTIONS, PRESETS, Option, resolve_options


def _flag_type(row: Option) -> Callable[[str], Any]:
    """The argparse type of ``row``'s flag: parsed, then checked (one-line usage errors)."""
    parse = row.parse or str

    def convert(text: str) -> Any:
        try:
            value = parse(text)
        except ValueError as error:
            raise argparse.ArgumentTypeError(str(error) or f"cannot read {text!r}") from None
        if row.name == "env_options":  # (one KEY=VALUE; the whole mapping is checked later)
            return value
        try:
            return row.check(value)
        except ValueError as error:
            raise argparse.ArgumentTypeError(f"{error} (from {text!r})") from None

    convert.__name__ = row.name
    return convert


def _shown(value: Any) -> str:
    if value is None:
        return "none"
    if isinstance(value, (list, tuple)):
        return ",".join(str(v) for v in value)
    if isinstance(value, dict):
        return "none" if not value else ", ".join(f"{k}={v}" for k, v in value.items())
    return str(value)


def add_flags(parser: argparse.ArgumentParser, skip: Sequence[str] = ()) -> None:
    """Add a flag for every option of :data:`OPTIONS` (but ``skip``), in argument groups by
    the table's group, and ``--preset``. A flag left out is absent from the parsed namespace,
    so that :func:`options_from_args` can put the preset under the given values.

    :param parser: a command's parser.
    :param skip: names of options the command sets otherwise.
    """
    groups = {name: parser.add_argument_group(title) for name, title in GROUPS.items()}
    groups["run"].add_argument(
        "--preset",
        choices=list(PRESETS),
        default="default",
        help="a named set of options, under the flags given: default (the validated average, "
        "epsilon floor 0.05, held random actions) or paper (the paper's procedure: the final "
        "policies, per-decision epsilon-greedy, epsilon floor 0.01) (default: %(default)s)",
    )
    for name, row in OPTIONS.items():
        if name in skip:
            continue
        unit = f" [{row.unit}]" if row.unit else ""
        text = f"{row.doc}{unit} (default: {_shown(row.default)})"
        group = groups[row.group]
        if row.parse is None:  # a boolean: --name / --no-name
            group.add_argument(
                row.cli_flag,
                dest=name,
                action=argparse.BooleanOptionalAction,
                default=argparse.SUPPRESS,
                help=text,
            )
        else:
            group.add_argument(
                row.cli_flag,
                dest=name,
                type=_flag_type(row),
                action="append" if name == "env_options" else "store",
                metavar=row.metavar,
                default=argparse.SUPPRESS,
                help=text,
            )


def options_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """The complete options of parsed :func:`add_flags` flags (:func:`resolve_options` of
    the flags given and ``--preset``).

    :raises ValueError: naming the flag, e.g. ``--batch-size: batch_size must be an integer
        >= 1; got 0.``
    """
    given = {name: getattr(args, name) for name in OPTIONS if hasattr(args, name)}
    if "env_options" in given:
        given["env_options"] = dict(given["env_options"])
    try:
        return resolve_options(given, getattr(args, "preset", "default"))
    except ValueError as error:
        flags = " ".join(OPTIONS[name].cli_flag for name in given) or "--preset"
        raise ValueError(f"{flags}: {error}") from None


__all__ = ["add_flags", "options_from_args"]
