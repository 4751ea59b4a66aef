"""A robot's end of scoped shares (geometry/cells.py): its cell subscriptions and share keys.

The robot subscribes to every cell within reach + 1 of its own share cell. In lockstep each
subscription is a Zenoh callback into one deque (a ring: the oldest dropped when full) that
rings the doorbell, so a robot waiting for a promised share wakes when it comes; in realtime
each is a ring drained once per control period (callbacks would contend for the GIL with the
control loop); over the in-process bus the subscriptions fill the deque directly.
Moving to a new cell declares the cells that enter the subscribed square before undeclaring
those that leave it. Shares are published under the current cell, and once more under the
previous one when it changed (the hand-over copy).

Which arrived shares count (`classify`), for a share of seq q under key cell c with position
cell c_p, robot i's filter cell f (lockstep: its share cell at seq q-1, whose block is certain
to have been subscribed in time; realtime: its current one):
- c not within reach of f: "out_of_scope" (not promised, maybe not even delivered: dropped);
- c == c_p: "share" (used);
- c != c_p (a hand-over copy) and c_p within reach of f: "copy" (the original under c_p
  arrives too: dropped, but it counts as on the wire);
- c != c_p and c_p beyond reach: "departure" (the sender left: forget it, after the faults).
"""

from __future__ import annotations

import logging
from collections import deque
from typing import Any

import zenoh

from hocbf_swarm.geometry import cells
from hocbf_swarm.protocol import keys
from hocbf_swarm.protocol.inbox import Doorbell, Received, arrival_mono, deque_callback

log = logging.getLogger("protocol")
HISTORY = 64  # lockstep: own share cells kept by seq (a share arrives within a few ticks)
KEY_CACHE = 65536  # share keys whose cells are remembered


class ScopedShares:
    def __init__(self, grid: cells.Grid, run_id: str, robot_id: int, session, doorbell: Doorbell,
                 capacity: int, start_p, share_qos: dict, ring: bool) -> None:
        """`ring`: ring the doorbell on each share (lockstep waits for them; realtime polls)."""
        self.grid, self.run_id, self.id = grid, run_id, robot_id
        self.session, self.doorbell, self.ring, self.share_qos = session, doorbell, ring, share_qos
        self.capacity = capacity
        self.items: deque[Received] = deque(maxlen=capacity)
        self.inproc = hasattr(session, "subscribe_inproc")
        self.subs: dict[cells.Cell, Any] = {}  # a Zenoh subscriber, or an in-process key
        self.pubs: dict[cells.Cell, object] = {}
        self.cell = grid.cell(start_p)  # seq 0: the start, which the world knows too
        self.history: dict[int, cells.Cell] = {0: self.cell}
        self.previous = self.cell
        self.resubscriptions = 0
        self._key_cells: dict[str, cells.Cell | None] = {}
        self._subscribe(grid.subscribed(self.cell))

    # -- subscriptions ----------------------------------------------------------------------
    def _subscribe(self, wanted: set[cells.Cell]) -> None:
        for cell in sorted(wanted - set(self.subs)):  # make before break
            expr = keys.share_cell_wildcard(self.run_id, cells.chunk(cell))
            if self.inproc:
                self.session.subscribe_inproc(expr, self.items.maxlen, True, into=self.items)
                self.subs[cell] = expr
            elif self.ring:  # lockstep: a callback wakes the robot waiting for a promised share
                self.subs[cell] = self.session.declare_subscriber(
                    expr, deque_callback(self.items, self.doorbell), allowed_origin=zenoh.Locality.REMOTE)
            else:  # realtime: a ring per cell, drained once per control period
                self.subs[cell] = self.session.declare_subscriber(
                    expr, zenoh.handlers.RingChannel(self.capacity), allowed_origin=zenoh.Locality.REMOTE)
        for cell in sorted(set(self.subs) - wanted):
            handle = self.subs.pop(cell)
            if self.inproc:
                self.session.unsubscribe_inproc(handle, self.items)
            else:
                handle.undeclare()

    def try_recv(self) -> Received | None:
        if not self.items and not self.ring and not self.inproc:
            for sub in self.subs.values():  # realtime: move what the rings hold into the deque
                while (sample := sub.try_recv()) is not None:
                    self.items.append(Received(str(sample.key_expr), sample.payload.to_bytes(), arrival_mono(sample)))
        try:
            return self.items.popleft()
        except IndexError:
            return None

    # -- own cell -----------------------------------------------------------------------------
    def move(self, seq: int, p) -> None:
        """The share of `seq` is at position p: take its cell, re-subscribe if it changed."""
        self.previous = self.cell
        self.cell = self.grid.cell(p)
        self.history[seq] = self.cell
        self.history.pop(seq - HISTORY, None)
        if self.cell != self.previous:
            if cells.chebyshev(self.cell, self.previous) > 1:
                log.warning("robot %d: share cell jumped from %s to %s in one step (faster than the grid "
                            "allows): shares in between may be missed", self.id, self.previous, self.cell)
            self.resubscriptions += 1
            self._subscribe(self.grid.subscribed(self.cell))
            for old in [c for c in self.pubs if c not in (self.cell, self.previous)]:
                pub = self.pubs.pop(old)
                if hasattr(pub, "undeclare"):
                    pub.undeclare()

    def publish(self, data: bytes) -> None:
        """The share under the current cell, and under the one just left (the hand-over copy)."""
        self._publisher(self.cell).put(data)
        if self.previous != self.cell:
            self._publisher(self.previous).put(data)

    def _publisher(self, cell: cells.Cell):
        pub = self.pubs.get(cell)
        if pub is None:
            key = keys.share_cell_key(self.run_id, cells.chunk(cell), self.id)
            pub = self.pubs[cell] = self.session.declare_publisher(key, **self.share_qos)
        return pub

    # -- what counts ------------------------------------------------------------------------
    def filter_cell(self, seq: int | None) -> cells.Cell | None:
        """The cell a share of `seq` is judged by (lockstep: own cell at seq - 1; realtime: now)."""
        if seq is None:
            return self.cell
        return self.history.get(seq - 1)

    def key_cell(self, key: str) -> cells.Cell | None:
        """The cell a share key names (cached: keys repeat, one per robot and cell)."""
        try:
            return self._key_cells[key]
        except KeyError:
            pass
        text = keys.cell_chunk_of(key)
        cell = cells.parse_chunk(text, self.grid.dim) if text is not None else None
        if len(self._key_cells) >= KEY_CACHE:  # a flood of made-up keys must not grow it
            self._key_cells.clear()
        self._key_cells[key] = cell
        return cell

    def classify(self, key: str, p, seq: int | None) -> str:
        key_cell = self.key_cell(key)
        own = self.filter_cell(seq)
        if key_cell is None or own is None or not self.grid.uses(own, key_cell):
            return "out_of_scope"
        p_cell = self.grid.cell(p)
        if p_cell == key_cell:
            return "share"
        return "copy" if self.grid.uses(own, p_cell) else "departure"

    def in_block(self, p) -> bool:
        """Whether a position lies in the block of the robot's current cell."""
        return self.grid.uses(self.cell, self.grid.cell(p))
