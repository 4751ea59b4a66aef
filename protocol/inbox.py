"""Subscribers drained by the process loop, and the loop's wait.

Each `Inbox` is a Zenoh subscriber with a `RingChannel` handler: samples are buffered on
Zenoh's (Rust) side without taking Python's GIL, the oldest dropped when it is full (a
full FifoChannel would block Zenoh's threads and stall the router for everyone). The loop
drains inboxes with `try_recv()`.

A `blocking` inbox instead has Zenoh call back into Python on its network thread
(`indirect=False`) for each sample: the callback moves it into a deque and rings the
`Doorbell`, so the loop sleeps in `Doorbell.wait(timeout)` and wakes the moment it arrives,
using no CPU while idle. It is for the one channel a loop sleeps on (the tick, in lockstep
when not spinning). A thread of ours parked in the handler's blocking `recv()` did the same
until it was found to abort the process now and then at exit ("FATAL: exception not
rethrown": a daemon thread still inside Zenoh when the interpreter finalises), turning
finished runs into failed ones; the subscriber cannot be undeclared from another thread while
`recv()` holds it either. Python callbacks on every subscription were tried and were slower:
each waits for the GIL while the loop computes (measured again with scoped shares: a robot's
share put spent a quarter of its time waiting for the GIL its callbacks held). A realtime robot
sleeps until its next control period and then drains its rings; a `stamped` inbox gives each
sample the arrival time the router's timestamp says.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections import deque
from typing import Any, NamedTuple

import zenoh

log = logging.getLogger("protocol")


class Received(NamedTuple):
    key: str
    data: bytes
    t_mono: float = 0.0  # a stamped inbox: when it arrived (time.monotonic); 0: not stamped


class Doorbell:
    def __init__(self) -> None:
        self._event = threading.Event()

    def ring(self) -> None:
        self._event.set()

    def wait(self, timeout_s: float) -> None:
        """Sleep until a blocking inbox receives something, or timeout_s passes."""
        self._event.wait(timeout_s)
        self._event.clear()


def spin_wait(timeout_s: float = 0.0) -> None:
    """`Doorbell.wait`'s busy counterpart (scenario `time.wait = "spin"`): give the CPU to any
    process with work and come straight back, so that it never goes idle. `timeout_s` is
    ignored: the caller polls again at once."""
    os.sched_yield()


class Inbox:
    """A subscription drained with `try_recv()`: over Zenoh, or on the in-process bus
    (protocol/inproc.py), whose sessions fill a deque directly."""

    def __init__(self, session: zenoh.Session, key_expr: str, doorbell: Doorbell, capacity: int = 1024,
                 blocking: bool = False, remote_only: bool = False, stamped: bool = False) -> None:
        """`stamped`: each sample carries its arrival time (`t_mono`), from the timestamp the
        router put on it (a realtime robot sleeps to its next control period and takes in
        what came, each sample at the time it came)."""
        self._items: deque[Received] | None = None
        if hasattr(session, "subscribe_inproc"):  # protocol/inproc.py: the in-process bus
            self._items = session.subscribe_inproc(key_expr, capacity, remote_only)
            return
        self._stamped = stamped
        handler: Any
        if blocking:
            self._items = deque(maxlen=capacity)
            handler = deque_callback(self._items, doorbell)
        else:
            handler = zenoh.handlers.RingChannel(capacity)
        # remote_only: not this session's own publications (a robot's wildcard over all shares).
        origin = zenoh.Locality.REMOTE if remote_only else zenoh.Locality.ANY
        self._subscriber: Any = session.declare_subscriber(key_expr, handler, allowed_origin=origin)


    def try_recv(self) -> Received | None:
        if self._items is not None:
            try:
                return self._items.popleft()
            except IndexError:
                return None
        sample = self._subscriber.try_recv()
        if sample is None:
            return None
        return Received(str(sample.key_expr), sample.payload.to_bytes(), arrival_mono(sample) if self._stamped else 0.0)


def deque_callback(items: deque, doorbell: Doorbell | None) -> zenoh.handlers.Callback:
    """A Zenoh handler that moves each sample, stamped with its arrival, into `items` (a
    bounded deque: the oldest dropped when full) and rings `doorbell` if given."""
    def on_sample(sample: zenoh.Sample) -> None:
        # On Zenoh's network thread: do the least (a deque append is atomic), never raise.
        try:
            items.append(Received(str(sample.key_expr), sample.payload.to_bytes(), time.monotonic()))
        except Exception:
            log.exception("inbox callback failed")
            return
        if doorbell is not None:
            doorbell.ring()

    return zenoh.handlers.Callback(on_sample, indirect=False)


def arrival_mono(sample: zenoh.Sample) -> float:
    """When a sample reached the router, on this process's monotonic clock: the router
    stamps data (Zenoh's HLC, NTP64 seconds since 1970 in the high 32 bits). On one host the
    clocks agree; across hosts their offset enters (realtime delay statistics only). 0.0
    (unknown) without a timestamp."""
    stamp = sample.timestamp
    if stamp is None:
        return 0.0
    ntp = int(str(stamp).split("/", 1)[0])
    wall = (ntp >> 32) + (ntp & 0xFFFFFFFF) / 4294967296.0
    return time.monotonic() - max(time.time() - wall, 0.0)


class PerSender:
    """One ring-buffered `Inbox` per robot key instead of one wildcard: a sender that floods its
    own key (an insider holding its credentials) overwrites only its own ring, never another
    robot's messages. `try_recv` takes the rings in turn, at most `budget` samples from each per
    pass (a pass ends when every ring is empty or spent; the next call starts a new one), so
    decoding a flood costs its sender's budget, not everyone's turn."""

    def __init__(self, session: zenoh.Session, keys: list[str], doorbell: Doorbell, capacity: int,
                 budget: int = 16, **inbox: Any) -> None:
        """`inbox`: what each `Inbox` takes besides (remote_only, stamped)."""
        self.inboxes = [Inbox(session, key, doorbell, capacity, **inbox) for key in keys]
        self.budget = budget
        self._left = [budget] * len(self.inboxes)
        self._next = 0

    def try_recv(self) -> Received | None:
        n = len(self.inboxes)
        for _ in range(n):
            k = self._next
            self._next = (k + 1) % n
            if self._left[k] <= 0:
                continue
            sample = self.inboxes[k].try_recv()
            if sample is None:
                self._left[k] = 0
                continue
            self._left[k] -= 1
            return sample
        self._left = [self.budget] * n  # a pass is over: every ring empty or spent
        return None
