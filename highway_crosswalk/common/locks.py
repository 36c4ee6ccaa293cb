"""One process at a time in a run or sweep directory.

A directory in use holds ``.lock`` (an OS file lock, :mod:`filelock`) and ``.lock.json`` (who
holds it: the command, process id, host and since when). The OS releases the lock when its
process ends, however it ends, so a killed process's lock is simply taken over by the next
one; the owner file is then rewritten.
"""

from __future__ import annotations

import contextlib
import os
import socket
import time
from collections.abc import Iterator
from pathlib import Path

from filelock import FileLock, Timeout

from highway_crosswalk.common.files import read_json, write_json

#: The lock file and the file naming its holder, in the locked directory.
LOCK_NAME = ".lock"
OWNER_NAME = ".lock.json"


class DirectoryInUse(RuntimeError):
    """Another live process holds the directory (the message names it and the holder)."""


@contextlib.contextmanager
def exclusive(directory: str | os.PathLike[str], what: str) -> Iterator[Path]:
    """Hold ``directory`` (created if needed) for this process while inside.

    :param directory: the run or sweep directory.
    :param what: what holds it, for the message another process gets (e.g. 'train').
    :raises DirectoryInUse: if a live process holds it, naming that process.
    """
    path = Path(directory)
    path.mkdir(parents=True, exist_ok=True)
    lock = FileLock(path / LOCK_NAME)
    try:
        lock.acquire(timeout=0)
    except Timeout:
        owner = read_json(path / OWNER_NAME) or {}
        holder = (
            f"{owner.get('what', 'another process')} (pid {owner.get('pid', '?')} on "
            f"{owner.get('host', '?')}, since {owner.get('since', '?')})"
        )
        raise DirectoryInUse(
            f"{str(path)!r} is in use by {holder}; wait for it to end or use another directory."
        ) from None
    try:
        write_json(
            path / OWNER_NAME,
            {
                "what": what,
                "pid": os.getpid(),
                "host": socket.gethostname(),
                "since": time.strftime("%Y-%m-%d %H:%M:%S"),
            },
        )
        yield path
    finally:
        (path / OWNER_NAME).unlink(missing_ok=True)
        lock.release()


__all__ = ["LOCK_NAME", "OWNER_NAME", "DirectoryInUse", "exclusive"]
