"""Subscribers drained by the process loop, and the loop's wait.

Each `Inbox` is a Zenoh subscriber with a `RingChannel` handler: samples are buffered on
Zenoh's (Rust) side without taking Python's GIL, the oldest dropped when it is full (a
full FifoChannel would block Zenoh's threads and stall the router for everyone). The loop
drains inboxes with `try_recv()`.

A `blocking` inbox also has a thread parked in the handler's `recv()` (which releases the
GIL), moving each sample into a deque and ringing the `Doorbell`; the loop sleeps in
`Doorbell.wait(timeout)` and wakes the moment it arrives, using no CPU while idle. It is
for the one channel a loop waits on (the tick in lockstep, the answers at the world): idle
polling of six processes on two cores cost more CPU than the control itself. Python
callbacks on every subscription were tried and were slower still: each waits for the GIL
while the loop computes.
"""

from __future__ import annotations

import logging
import threading
from collections import deque
from typing import NamedTuple

import zenoh

log = logging.getLogger("protocol")


class Received(NamedTuple):
    key: str
    data: bytes


class Doorbell:
    def __init__(self) -> None:
        self._event = threading.Event()

    def ring(self) -> None:
        self._event.set()

    def wait(self, timeout_s: float) -> None:
        """Sleep until a blocking inbox receives something, or timeout_s passes."""
        self._event.wait(timeout_s)
        self._event.clear()


class Inbox:
    def __init__(self, session: zenoh.Session, key_expr: str, doorbell: Doorbell, capacity: int = 1024,
                 blocking: bool = False) -> None:
        self._subscriber = session.declare_subscriber(key_expr, zenoh.handlers.RingChannel(capacity))
        self._items: deque[Received] | None = None
        if blocking:
            self._items = deque(maxlen=capacity)
            self._doorbell = doorbell
            threading.Thread(target=self._pump, name=f"inbox {key_expr}", daemon=True).start()

    def _pump(self) -> None:
        while True:
            try:
                sample = self._subscriber.recv()
            except zenoh.ZError:  # the subscriber or session was closed: the loop is over
                log.debug("inbox closed")
                return
            self._items.append(Received(str(sample.key_expr), sample.payload.to_bytes()))
            self._doorbell.ring()

    def try_recv(self) -> Received | None:
        if self._items is not None:
            try:
                return self._items.popleft()
            except IndexError:
                return None
        sample = self._subscriber.try_recv()
        if sample is None:
            return None
        return Received(str(sample.key_expr), sample.payload.to_bytes())
