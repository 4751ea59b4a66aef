"""Stopping a process's loop on SIGINT or SIGTERM, and leaving the handlers as they were.

    with StopFlag() as stop:
        while not stop.set:
            ...

The loops of the world and the robots poll the flag (a signal must never interrupt them
half-way through a step); on leaving the block the previous handlers come back, so a run
started from a user's Python (hocbf_swarm.run, a pytest) leaves Ctrl-C working there. Outside
the main thread (where Python allows no handlers) the flag installs none and is set only by
`request`.
"""

from __future__ import annotations

import signal
import threading
from types import FrameType
from typing import Any

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopFlag:
    """Set by SIGINT/SIGTERM (or `request`); `reason` says why ("interrupted")."""

    def __init__(self) -> None:
        self.reason: str | None = None
        self._previous: dict[int, Any] = {}

    @property
    def set(self) -> bool:
        return self.reason is not None

    def request(self, reason: str = "interrupted") -> None:
        self.reason = reason

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        self.request("interrupted")

    def __enter__(self) -> StopFlag:
        if threading.current_thread() is threading.main_thread():
            for sig in SIGNALS:
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()
