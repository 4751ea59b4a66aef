"""The share intake (protocol/intake.py): one decode per process, the same verdicts, in the
same order, as checking each share alone at each receiver."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hocbf_swarm.protocol import intake as intake_module
from hocbf_swarm.protocol.intake import ShareIntake
from hocbf_swarm.protocol.messages import Rejected, Share, check_input_bound, decode_from_robot, encode
from hocbf_swarm.protocol.windows import check_seq, check_stamp

N, DIM, RATE = 4, 2, 20.0
ACCEL = [2.0, 2.0, 1.0, 2.0]
SPEED = [None, 1.5, None, 0.5]


def _intake() -> ShareIntake:
    return ShareIntake(N, DIM, ACCEL, SPEED, RATE)


def _alone(key: str, data: bytes, receiver: int, own: float) -> tuple[int, Share]:
    """The checks as each receiver ran them before the intake (agents/node.py, up to 2858b2f)."""
    sender, msg = decode_from_robot(key, data, "share", DIM, N)
    if sender == receiver:
        raise Rejected("own_id", "")
    check_input_bound(msg.u, ACCEL[sender])
    if SPEED[sender] is not None and not math.hypot(*msg.v.tolist()) <= SPEED[sender]:
        raise Rejected("out_of_range", "")
    check_seq(msg.seq, own, RATE)
    check_stamp(msg.t_sent, own, "t_sent")
    check_stamp(msg.t, msg.t_sent, "t")
    return sender, msg


def _verdict(fn, *args):
    try:
        sender, msg = fn(*args)
    except Rejected as err:
        return err.reason
    return sender, msg.seq, msg.p.tolist(), msg.v.tolist(), msg.u.tolist()


def test_a_share_is_decoded_once_and_its_arrays_are_read_only():
    share = encode(Share(1, 3, 0.1, np.array([1.0, 2.0]), np.array([0.5, 0.0]), np.array([0.1, 0.2]), 0.15))
    desk = _intake()
    got = [desk.admit("swarm/r/share/1", share, receiver, 1.0) for receiver in (0, 2, 3)]
    assert all(msg is got[0][1] for _, msg in got) and {s for s, _ in got} == {1}
    assert not got[0][1].p.flags.writeable
    with pytest.raises(Rejected, match="own_id"):  # robot 1's own share came back: a forgery
        desk.admit("swarm/r/share/1", share, 1, 1.0)


def test_the_windows_are_the_receivers_own_clock():
    # seq 100 at 20 Hz is within the window from t = 1.95 s on (ceil((t + 3) * 20) + 1 >= 100)
    share = encode(Share(2, 100, 1.0, np.zeros(2), np.zeros(2), np.zeros(2), 1.0))
    desk = _intake()
    assert desk.admit("swarm/r/share/2", share, 0, 2.0)[0] == 2
    with pytest.raises(Rejected, match="seq_ahead"):  # another receiver, its clock behind
        desk.admit("swarm/r/share/2", share, 1, 1.0)
    assert desk.admit("swarm/r/share/2", share, 3, 5.0)[0] == 2


def test_the_memo_starts_afresh_when_full(monkeypatch):
    monkeypatch.setattr(intake_module, "ENTRIES", 3)
    desk = _intake()
    for seq in range(1, 8):
        share = encode(Share(1, seq, 0.1, np.zeros(2), np.zeros(2), np.zeros(2), 0.1))
        desk.admit("swarm/r/share/1", share, 0, 1.0)
        assert len(desk._memo) <= 3


numbers = st.floats(-3.0, 3.0, allow_nan=False) | st.sampled_from([math.nan, math.inf, 1e308])


@settings(max_examples=300, deadline=None)
@given(sender=st.integers(0, 5), key_id=st.sampled_from(["0", "1", "2", "3", "9", "01", "x"]),
       seq=st.integers(0, 200), t=st.floats(-1.0, 8.0), lag=st.floats(0.0, 3.0), p=st.lists(numbers, min_size=2,
       max_size=2), v=st.lists(numbers, min_size=2, max_size=2), u=st.lists(numbers, min_size=2, max_size=2),
       flip=st.integers(-1, 60), clocks=st.lists(st.tuples(st.integers(0, 3), st.floats(0.0, 6.0)), min_size=1,
       max_size=6))
def test_the_intake_says_what_checking_alone_says(sender, key_id, seq, t, lag, p, v, u, flip, clocks):
    data = encode(Share(sender, seq, t, np.array(p), np.array(v), np.array(u), t + lag))
    if 0 <= flip < len(data):  # now and then a corrupted copy
        data = data[:flip] + bytes([data[flip] ^ 0x5A]) + data[flip + 1:]
    key = f"swarm/r/share/{key_id}"
    desk = _intake()
    for receiver, own in clocks:  # several receivers of one process, each at its own clock
        assert _verdict(desk.admit, key, data, receiver, own) == _verdict(_alone, key, data, receiver, own)
