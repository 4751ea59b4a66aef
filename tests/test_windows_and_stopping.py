"""Plausibility windows (protocol/windows.py) and stopping on a signal (protocol/stopping.py)."""

from __future__ import annotations

import os
import signal

import pytest

from hocbf_swarm.protocol.messages import Rejected
from hocbf_swarm.protocol.stopping import StopFlag
from hocbf_swarm.protocol.windows import SEQ_SLACK_S, check_sense_step, check_seq, check_stamp, seq_limit


def test_a_seq_may_lead_the_clock_by_the_slack_and_no_more():
    limit = seq_limit(1.0, 50.0)
    assert limit == int((1.0 + SEQ_SLACK_S) * 50) + 1
    check_seq(limit, 1.0, 50.0)
    with pytest.raises(Rejected, match="seq_ahead"):
        check_seq(limit + 1, 1.0, 50.0)


def test_stamps_are_not_negative_nor_far_ahead():
    check_stamp(0.5, 0.4)
    with pytest.raises(Rejected) as ahead:
        check_stamp(10.0, 0.4)
    assert ahead.value.reason == "time_ahead"
    with pytest.raises(Rejected) as negative:
        check_stamp(-0.1, 0.4)
    assert negative.value.reason == "time_negative"


def test_the_worlds_step_must_match_its_time_and_move_only_as_fast_as_time():
    check_sense_step(100, 0.2, 0.002, 90, 1000, 10)
    with pytest.raises(Rejected, match="inconsistent_time"):
        check_sense_step(100, 0.3, 0.002, 90, 1000, 10)
    with pytest.raises(Rejected, match="step_ahead"):
        check_sense_step(2000, 4.0, 0.002, None, 1000, 10)  # beyond the run's last step
    with pytest.raises(Rejected, match="step_ahead"):
        check_sense_step(200, 0.4, 0.002, 90, 1000, 10)  # further than time allows


def test_a_signal_sets_the_flag_and_the_previous_handler_comes_back():
    before = signal.getsignal(signal.SIGINT)
    with StopFlag() as stop:
        assert not stop.set
        os.kill(os.getpid(), signal.SIGINT)  # handled at once, in this (the main) thread
        assert stop.set and stop.reason == "interrupted"
    assert signal.getsignal(signal.SIGINT) is before
    with StopFlag() as stop:
        stop.request("done")
        assert stop.reason == "done"
