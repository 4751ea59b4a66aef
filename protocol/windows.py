"""Plausibility windows: how far a sender's counters and stamps may move forward.

A receiver discards stale and duplicate sequence numbers, so a forged message with a huge
`seq` (or a sensing `step`, or a time stamp far ahead) would otherwise become the sender's
high-water mark and make every later genuine message "stale": one message silences a
robot. A counter or stamp beyond its window is rejected and counted (reason `seq_ahead`,
`step_ahead` or `time_ahead`), never adopted. The windows, derived from the rates and the
world clock:

- **a robot's seq** (share, act) counts its control steps since it started, which it did
  after the world's first sensing: seq <= ceil((elapsed + SEQ_SLACK_S) * rate_hz) + 1, where
  `elapsed` is measured on the receiver's own clock, never on the world's (which slips when
  the world falls behind or is stopped, while robots go on counting periods of the wall
  clock; a window in world time locked every robot out for good after a 4 s stall of the
  world). The world measures the wall time since it sent its first sensing; a robot, the
  world time of the first tick it accepted plus the monotonic time since it arrived. In
  lockstep `elapsed` is the virtual time and seq is exactly k + 1 at tick k, well inside.
  SEQ_SLACK_S covers a clock slip before the receiver's first tick and a slow start.
- **a stamp** (share t and t_sent, act t): 0 <= t <= now + TIME_SLACK_S, and a share's
  state is not stamped after it was sent (t <= t_sent + TIME_SLACK_S). `now` is the world's
  own clock for an actuation (a robot's stamp is its estimate of that clock, which never runs
  ahead of the last tick by more than two periods); for a share, the receiver's own clock as
  for seq (after a SIGSTOP a robot's rings gave it peers' fresh shares before the world's
  fresh sensing, and a window on its stale estimate refused them as `time_ahead`).
- **the world's sensing step** (the robots' clock): consistent with its time
  (|t - step * physics_dt| tiny: the world sends exactly that), at most the run's last step,
  and in realtime no further from the first step this robot accepted than the monotonic
  time it has waited since, plus SEQ_SLACK_S (the world never runs ahead of the wall
  clock; anchoring at the first tick, not the last, keeps a backlog of ticks that a stalled
  robot drains at once inside the window); in lockstep one control period past the last
  (the world ticks once per period and waits for everyone).

The slacks are generous on purpose: within them a forger holding a robot's credentials can
hold that robot's mark ahead for at most SEQ_SLACK_S, or freeze a phantom state of it for
at most TIME_SLACK_S (docs/security.md).

None of this authenticates anybody: with `[security] mode = "off"` a forger that stays
inside the windows is still believed (docs/security.md).
"""

from __future__ import annotations

import math

from hocbf_swarm.protocol.messages import Rejected

SEQ_SLACK_S = 3.0
TIME_SLACK_S = 2.0


def seq_limit(now_s: float, rate_hz: float) -> int:
    """The largest control-step counter a robot can have reached `now_s` seconds of wall
    time (lockstep: virtual time) after the world's first sensing."""
    return int(math.ceil((max(now_s, 0.0) + SEQ_SLACK_S) * rate_hz)) + 1


def check_seq(seq: int, now_s: float, rate_hz: float) -> None:
    if seq > seq_limit(now_s, rate_hz):
        raise Rejected("seq_ahead", f"seq={seq} > {seq_limit(now_s, rate_hz)} at t={now_s:.3f}")


def check_stamp(t: float, now_s: float, name: str = "t") -> None:
    if not 0.0 <= t <= max(now_s, 0.0) + TIME_SLACK_S:
        raise Rejected("time_ahead" if t > 0 else "time_negative", f"{name}={t:.3f} at t={now_s:.3f}")


def check_sense_step(step: int, t: float, physics_dt_s: float, last_step: int | None, max_step: int,
                     advance_steps: float) -> None:
    """`advance_steps`: how far past `last_step` (the anchor) the clock can have moved."""
    if abs(t - step * physics_dt_s) > 1e-9 * max(1, step) + 1e-12:
        raise Rejected("inconsistent_time", f"step={step} t={t}")
    if step > max_step:
        raise Rejected("step_ahead", f"step={step} > the run's last step {max_step}")
    if last_step is not None and step > last_step + advance_steps:
        raise Rejected("step_ahead", f"step={step} > {last_step} + {advance_steps:.0f}")
