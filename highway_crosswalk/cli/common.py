"""What every command shares: the one-line usage error, and argparse types made from the
package's argument checks (:mod:`highway_crosswalk.common.checks`)."""

from __future__ import annotations

import argparse
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from highway_crosswalk.common.checks import (
    argparse_type,
    check_noise,
    check_positive_int,
    check_seed,
)

#: Errors of the API that are the user's input (a bad value, a missing file) and become
#: ``<prog> <command>: error: ...`` with exit code 2.
INPUT_ERRORS: tuple[type[Exception], ...] = (ValueError, FileNotFoundError, RuntimeError)


class UsageError(Exception):
    """Bad command-line input found after parsing; reported as ``<prog>: error: ...``, exit 2."""


class Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line on stderr (with a pointer to ``--help``)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        """Print ``<prog>: error: <message>`` and exit with code 2 (argparse's convention)."""
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


@contextmanager
def input_errors(kinds: tuple[type[Exception], ...] = INPUT_ERRORS) -> Iterator[None]:
    """Turn the API's errors of bad input raised inside into :class:`UsageError`."""
    try:
        yield
    except kinds as error:
        raise UsageError(str(error)) from error


#: argparse type: a noise level, a finite number >= 0.
non_negative_float = argparse_type(check_noise)
#: argparse type: a count, an integer >= 1.
positive_int = argparse_type(check_positive_int, int)
#: argparse type: a seed, an integer >= 0.
non_negative_int = argparse_type(check_seed, int)


def setting_name(text: str) -> str:
    """argparse type: a setting name, case-insensitive ('x' is 'X')."""
    return text.upper()


#: Registers one command on the ``add_subparsers()`` object and sets its ``func``.
AddCommand = Callable[[argparse._SubParsersAction], None]
