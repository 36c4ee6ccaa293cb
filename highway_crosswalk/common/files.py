"""Files that readers never see half-written, JSON of plain values, and the versions a record
names."""

from __future__ import annotations

import errno
import json
import os
import platform
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import numpy as np

#: The packages whose versions every record (config.json, result.json, sweep.json) names.
RECORDED_PACKAGES = (
    "highway-crosswalk",
    "highway-env",
    "gymnasium",
    "stable-baselines3",
    "torch",
    "numpy",
)


def package_versions() -> dict[str, str]:
    """Python's version and each of :data:`RECORDED_PACKAGES`' ('not installed' if missing)."""
    found = {"python": platform.python_version()}
    for name in RECORDED_PACKAGES:
        try:
            found[name] = version(name)
        except PackageNotFoundError:
            found[name] = "not installed"
    return found


@contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """A temporary path beside ``path`` to write to; on leaving without an error it replaces
    ``path`` in one step (:func:`os.replace`), on an error it is removed.

    :raises IsADirectoryError: naming ``path`` where it is a directory, before anything is
        written.
    """
    target = Path(path)
    if target.is_dir():  # refused here: os.replace's own error would name the temporary file
        raise IsADirectoryError(errno.EISDIR, os.strerror(errno.EISDIR), str(target))
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
    try:
        yield tmp
        os.replace(tmp, target)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_atomic(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` to ``path`` so that readers see the old or the new file, never a part."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def json_text(data: Any) -> str:
    """``data`` as the indented JSON text :func:`write_json` writes; NaN and infinity are
    refused."""
    return json.dumps(data, indent=2, allow_nan=False) + "\n"


def write_json(path: str | os.PathLike[str], data: Any) -> None:
    """Write ``data`` as indented JSON, atomically; NaN and infinity are refused."""
    write_atomic(path, json_text(data))


def read_json(path: str | os.PathLike[str]) -> Any | None:
    """The JSON in ``path``, or None when it is missing or unreadable."""
    try:
        return json.loads(Path(path).read_text(encoding="utf-8"))
    except (FileNotFoundError, json.JSONDecodeError):
        return None


def json_safe(value: Any) -> Any:
    """``value`` with mappings, sequences and numpy scalars made plain JSON (anything else as
    its ``repr``)."""
    if isinstance(value, Mapping):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return repr(value)
