"""An in-process bus with the slice of Zenoh's session API the nodes use (`time.transport =
"inproc"`, swarm/inproc.py): publishers that put bytes under a key, subscriptions on key
expressions (`*` one chunk, `**` any), a subscriber's own session's publications left out when
it asks for remote samples only, and ring buffers that drop the oldest when full, as Zenoh's
RingChannel does. Delivery is synchronous and in put order: the same encoded bytes, decoded
and validated by the same codec, reach the same node code as over Zenoh.
"""

from __future__ import annotations

from collections import deque
from typing import Any

from protocol.inbox import Received


def key_matches(pattern: str, key: str) -> bool:
    """Whether a concrete key lies in a key expression: `*` is one chunk, `**` any chunks."""
    p, k = pattern.split("/"), key.split("/")

    def match(i: int, j: int) -> bool:
        if i == len(p):
            return j == len(k)
        if p[i] == "**":
            return any(match(i + 1, jj) for jj in range(j, len(k) + 1))
        return j < len(k) and (p[i] == "*" or p[i] == k[j]) and match(i + 1, j + 1)

    return match(0, 0)


class Bus:
    """Every session's subscriptions; a put reaches each matching one at once."""

    def __init__(self) -> None:
        self._subs: list[tuple[str, int, bool, deque]] = []
        self._match_cache: dict[str, list[tuple[int, bool, deque]]] = {}
        self.delivered = 0

    def subscribe(self, key_expr: str, session_id: int, remote_only: bool, capacity: int) -> deque:
        items: deque = deque(maxlen=capacity)
        self._subs.append((key_expr, session_id, remote_only, items))
        self._match_cache.clear()
        return items

    def put(self, key: str, data: bytes, sender_session: int) -> None:
        targets = self._match_cache.get(key)
        if targets is None:
            targets = self._match_cache[key] = [(sid, remote, items) for expr, sid, remote, items in self._subs
                                                if key_matches(expr, key)]
        sample = Received(key, data)
        for sid, remote_only, items in targets:
            if not (remote_only and sid == sender_session):
                items.append(sample)
                self.delivered += 1


class InprocPublisher:
    def __init__(self, bus: Bus, key: str, session_id: int) -> None:
        self._bus, self._key, self._sid = bus, key, session_id

    def put(self, data: bytes) -> None:
        self._bus.put(self._key, bytes(data), self._sid)


class InprocSession:
    """One node's session on a `Bus` (its own id, for remote-only subscriptions)."""

    _next_id = 0

    def __init__(self, bus: Bus) -> None:
        self.bus = bus
        InprocSession._next_id += 1
        self.id = InprocSession._next_id

    def declare_publisher(self, key: str, **qos: Any) -> InprocPublisher:
        return InprocPublisher(self.bus, key, self.id)  # QoS: delivery here is lossless and in order

    def subscribe_inproc(self, key_expr: str, capacity: int, remote_only: bool) -> deque:
        return self.bus.subscribe(key_expr, self.id, remote_only, capacity)

    def put(self, key: str, data: bytes) -> None:
        self.bus.put(key, bytes(data), self.id)
