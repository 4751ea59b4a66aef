"""A process's share intake: each share's bytes decoded and checked once per process, however
many of the robots it hosts receive them.

Every robot hears every share (outside scoped shares), so a process hosting K robots (all N in
process, `launch.robots_per_process` over Zenoh) would decode and check each share K times.
What a share is does not depend on who receives it: its sender (the key), its decoded fields,
and the sender-level checks (u within the sender's acceleration bound, v within its speed
bound: agents/node.py) are pure functions of the key and the bytes, so they are remembered by
(key, bytes) and shared. Two things depend on the receiver and are checked for each:
- a share in the receiver's own name (`own_id`: its own shares are never delivered back, so
  another session forged it), checked between the decoding and the value checks, as before;
- the windows on seq and t_sent (protocol/windows.py), against the receiver's own clock. Both
  only widen as that clock advances, so a share that passed at clock c passes at every clock
  >= c: the smallest clock it passed at is remembered, and an earlier clock is checked anew.
A rejection is remembered as its reason and detail, and raised afresh for each receiver (each
counts it, as each counted it before).

The decoded share is shared by the receivers: its arrays are read-only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hocbf_swarm.protocol.keys import id_from_key
from hocbf_swarm.protocol.messages import Rejected, Share, check_input_bound, decode
from hocbf_swarm.protocol.windows import check_seq, check_stamp

ENTRIES = 8192  # remembered shares; the memo starts afresh when full (N robots x a few steps)


@dataclass
class _Entry:
    sender: int | None
    msg: Share | None
    decode_error: tuple[str, str] | None  # the key or the bytes: nobody can use it
    value_error: tuple[str, str] | None  # the sender's bounds: refused unless it is the receiver's own id
    passed_at: float = math.inf  # the smallest receiver clock at which the windows passed


class ShareIntake:
    """Shares of one run, decoded and checked once per process (module docstring).

    `accel_bounds[j]` and `speed_bounds[j]` are robot j's (its model's accel_bound; its
    speed_bound with the node's slack, None when it has none)."""

    def __init__(self, n_robots: int, dim: int, accel_bounds: list[float], speed_bounds: list[float | None],
                 rate_hz: float) -> None:
        self.n, self.dim, self.rate_hz = n_robots, dim, rate_hz
        self.accel_bounds, self.speed_bounds = accel_bounds, speed_bounds
        self._memo: dict[tuple[str, bytes], _Entry] = {}

    def admit(self, key: str, data: bytes, receiver: int, own_clock_s: float) -> tuple[int, Share]:
        """The sender and the decoded share that arrived on `key` at robot `receiver` whose
        clock reads own_clock_s, or Rejected (the same reasons, in the same order, as checking
        it alone: unknown sender, the codec's, own_id, the bounds, the windows)."""
        memo_key = (key, data if type(data) is bytes else bytes(data))
        entry = self._memo.get(memo_key)
        if entry is None:
            entry = self._check(key, memo_key[1])
            if len(self._memo) >= ENTRIES:
                self._memo.clear()
            self._memo[memo_key] = entry
        if entry.decode_error is not None:
            raise Rejected(*entry.decode_error)
        assert entry.sender is not None and entry.msg is not None
        if entry.sender == receiver:  # its own shares are not delivered back: someone forged one
            raise Rejected("own_id", f"a share in robot {receiver}'s name from another session")
        if entry.value_error is not None:
            raise Rejected(*entry.value_error)
        if own_clock_s < entry.passed_at:
            msg = entry.msg
            check_seq(msg.seq, own_clock_s, self.rate_hz)
            check_stamp(msg.t_sent, own_clock_s, "t_sent")
            check_stamp(msg.t, msg.t_sent, "t")
            entry.passed_at = own_clock_s
        return entry.sender, entry.msg

    def _check(self, key: str, data: bytes) -> _Entry:
        sender = id_from_key(key)
        if sender is None or sender >= self.n:
            return _Entry(None, None, ("unknown_sender", key), None)
        try:
            msg = decode(data, "share", self.dim, sender)
        except Rejected as err:
            return _Entry(sender, None, (err.reason, err.detail), None)
        assert isinstance(msg, Share)
        for array in (msg.p, msg.v, msg.u):
            array.flags.writeable = False
        try:
            self.check_values(sender, msg)
        except Rejected as err:
            return _Entry(sender, msg, None, (err.reason, err.detail))
        return _Entry(sender, msg, None, None)

    @classmethod
    def for_models(cls, n_robots: int, dim: int, models: list, rate_hz: float) -> ShareIntake:
        """The intake of a run whose robots have `models` (models/base.RobotModel): a share's
        u is its sender's y'', bounded by accel_bound; its v by speed_bound, with a relative
        slack of 1e-6 (a double integrator has none: unchecked)."""
        speeds = [m.speed_bound * (1.0 + 1e-6) + 1e-9 if math.isfinite(m.speed_bound) else None for m in models]
        return cls(n_robots, dim, [m.accel_bound for m in models], speeds, rate_hz)

    def check_values(self, sender: int, msg: Share) -> None:
        """What the sender's model allows: u within its acceleration bound, v within its speed
        bound (a share claiming 10 m/s of a robot that cannot do 1 would make its row vacuous)."""
        check_input_bound(msg.u, self.accel_bounds[sender])
        bound = self.speed_bounds[sender]
        if bound is not None and not math.hypot(*msg.v.tolist()) <= bound:
            raise Rejected("out_of_range", f"||v|| = {math.hypot(*msg.v.tolist()):.4g} m/s beyond robot {sender}'s "
                           f"speed bound {bound:.4g}")
