"""Subscribers drained by the process loop, and the loop's short wait.

Each `Inbox` is a Zenoh subscriber with a `RingChannel` handler: samples are buffered on
Zenoh's (Rust) side without taking Python's GIL, the oldest dropped when it is full (a
full FifoChannel would block Zenoh's threads and stall the router for everyone). The loop
drains inboxes with `try_recv()` and sleeps briefly between polls (`Doorbell.wait`).
Python callbacks were tried and were three times slower in lockstep: the callback thread
waits for the GIL while the loop computes.
"""

from __future__ import annotations

import time
from typing import NamedTuple

import zenoh


class Received(NamedTuple):
    key: str
    data: bytes


class Doorbell:
    """The loop's wait between polls."""

    def __init__(self, poll_s: float = 0.0002) -> None:
        self.poll_s = poll_s

    def wait(self, timeout_s: float) -> None:
        time.sleep(min(timeout_s, self.poll_s))


class Inbox:
    def __init__(self, session: zenoh.Session, key_expr: str, doorbell: Doorbell, capacity: int = 1024) -> None:
        self._subscriber = session.declare_subscriber(key_expr, zenoh.handlers.RingChannel(capacity))

    def try_recv(self) -> Received | None:
        sample = self._subscriber.try_recv()
        if sample is None:
            return None
        return Received(str(sample.key_expr), sample.payload.to_bytes())
