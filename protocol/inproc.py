"""An in-process bus with the slice of Zenoh's session API the nodes use (`time.transport =
"inproc"`, hocbf_swarm/inproc.py): publishers that put bytes under a key, subscriptions on key
expressions (`*` one chunk, `**` any), a subscriber's own session's publications left out when
it asks for remote samples only, and ring buffers that drop the oldest when full, as Zenoh's
RingChannel does. Delivery is synchronous and in put order: the same encoded bytes, decoded
and validated by the same codec, reach the same node code as over Zenoh.
"""

from __future__ import annotations

from collections import deque
from typing import Any

from hocbf_swarm.protocol.inbox import Received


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
    """Every session's subscriptions; a put reaches each matching one at once.

    Subscriptions are kept by key expression: a key's matching expressions are found once
    (and a new expression added to the keys it matches), so robots that re-subscribe to grid cells as they
    move (geometry/cells.py) cost a dictionary update, not a rescan of every subscription."""

    def __init__(self) -> None:
        self._by_expr: dict[str, list[tuple[int, bool, deque]]] = {}
        self._match_cache: dict[str, list[str]] = {}
        self.delivered = 0

    def subscribe(self, key_expr: str, session_id: int, remote_only: bool, capacity: int,
                  into: deque | None = None) -> deque:
        """Subscribe; `into` shares one deque among several subscriptions (a robot's cells)."""
        items: deque = deque(maxlen=capacity) if into is None else into
        if key_expr not in self._by_expr:
            self._by_expr[key_expr] = []
            # The keys already seen gain the new expression where it matches them, last, as a
            # rescan in the order expressions came would place it
            if "*" not in key_expr:
                if key_expr in self._match_cache:
                    self._match_cache[key_expr].append(key_expr)
            else:
                for key, exprs in self._match_cache.items():
                    if key_matches(key_expr, key):
                        exprs.append(key_expr)
        self._by_expr[key_expr].append((session_id, remote_only, items))
        return items

    def unsubscribe(self, key_expr: str, items: deque) -> None:
        subs = self._by_expr.get(key_expr, [])
        for k, entry in enumerate(subs):
            if entry[2] is items:
                del subs[k]
                return

    def put(self, key: str, data: bytes, sender_session: int) -> None:
        exprs = self._match_cache.get(key)
        if exprs is None:
            exprs = self._match_cache[key] = [expr for expr in self._by_expr
                                              if expr == key or ("*" in expr and key_matches(expr, key))]
        sample = Received(key, data)
        delivered = 0
        for expr in exprs:
            for sid, remote_only, items in self._by_expr[expr]:
                if not (remote_only and sid == sender_session):
                    items.append(sample)
                    delivered += 1
        self.delivered += delivered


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

    def subscribe_inproc(self, key_expr: str, capacity: int, remote_only: bool, into: deque | None = None) -> deque:
        return self.bus.subscribe(key_expr, self.id, remote_only, capacity, into)

    def unsubscribe_inproc(self, key_expr: str, items: deque) -> None:
        self.bus.unsubscribe(key_expr, items)

    def put(self, key: str, data: bytes) -> None:
        self.bus.put(key, bytes(data), self.id)
