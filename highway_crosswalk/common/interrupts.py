"""Ctrl-C at safe points: long jobs (a fleet's joint steps, a sweep's pool) finish what they
are doing, keep their checkpoints, and only then stop."""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any


@contextmanager
def deferred_interrupt() -> Iterator[list[bool]]:
    """While inside, SIGINT (Ctrl-C) sets ``flag[0]`` instead of raising KeyboardInterrupt
    wherever the program is; the caller checks it at a safe point. Only in the main thread
    (where Python handles signals); elsewhere the flag stays False."""
    flag = [False]
    if threading.current_thread() is not threading.main_thread():
        yield flag
        return

    def handler(signum: int, frame: Any) -> None:
        flag[0] = True

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield flag
    finally:
        signal.signal(signal.SIGINT, previous)
