"""The robot process: one robot's asynchronous control loop over Zenoh.

Lifecycle: open a session, declare subscribers (own sensing, peers' shares, control), then
say hello to the world every 0.1 s until the first sensing message arrives (so nothing is
published into the void). From then on, at `control.rate_hz` on its own clock: drain the
inbound channels, validate every message (rejects are counted, logged, never applied), run
`RobotController.step`, publish actuation to the world and a share to the neighbours.
It ends on the world's stop message, on SIGINT/SIGTERM, or when the world has been silent
for `WORLD_SILENCE_S`.
"""

from __future__ import annotations

import logging
import os
import signal
import socket
import time

import zenoh

from agents.controller import RobotController
from agents.estimators import PeerState
from protocol import keys
from protocol.messages import (
    Actuation, Assumed, Hello, Rejected, RejectCounter, Sense, Share, Stop, check_input_bound, decode, encode,
)
from protocol.session import QOS, open_session

log = logging.getLogger("agent")
HELLO_PERIOD_S = 0.1
WORLD_SILENCE_S = 5.0


class _StopFlag:
    def __init__(self) -> None:
        self.set = False
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._handle)

    def _handle(self, signum: int, frame: object) -> None:
        self.set = True


def run_agent(scenario, robot_id: int, run_id: str, conf: zenoh.Config) -> int:
    """Run robot `robot_id` until the world stops the run. Returns the exit code."""
    stop = _StopFlag()
    controller = RobotController(scenario, robot_id)
    dim, n = scenario.dim, scenario.n_robots
    period_s = 1.0 / scenario.control.rate_hz
    rejects = RejectCounter(log)
    peers: dict[int, PeerState] = {}
    sense: Sense | None = None
    sense_mono = 0.0
    seq = 0
    non_solved = 0
    with open_session(conf, timeout_s=scenario.world.connect_timeout_s) as session:
        sense_sub = session.declare_subscriber(keys.robot_key(run_id, "sense", robot_id),
                                               zenoh.handlers.RingChannel(4))
        share_sub = session.declare_subscriber(keys.channel_wildcard(run_id, "share"),
                                               zenoh.handlers.RingChannel(256))
        ctl_sub = session.declare_subscriber(keys.control_key(run_id), zenoh.handlers.RingChannel(8))
        act_pub = session.declare_publisher(keys.robot_key(run_id, "act", robot_id), **QOS["act"])
        share_pub = session.declare_publisher(keys.robot_key(run_id, "share", robot_id), **QOS["share"])
        hello_pub = session.declare_publisher(keys.robot_key(run_id, "hello", robot_id), **QOS["hello"])
        hello = encode(Hello(robot_id, os.getpid(), socket.gethostname()))
        started_mono = time.monotonic()
        next_hello = 0.0
        next_tick = time.monotonic()
        log.info("robot %d up (pid %d), waiting for the world", robot_id, os.getpid())
        while not stop.set:
            # Inbound: latest own state, peers' shares, the world's stop.
            while (sample := sense_sub.try_recv()) is not None:
                try:
                    msg = decode(sample.payload.to_bytes(), "sense", dim, robot_id)
                except Rejected as err:
                    rejects.reject("sense", str(sample.key_expr), err)
                    continue
                if sense is None or msg.step > sense.step:
                    sense, sense_mono = msg, time.monotonic()
            if _stopped(ctl_sub, dim, rejects):
                log.info("robot %d: stop received", robot_id)
                break
            while (sample := share_sub.try_recv()) is not None:
                key = str(sample.key_expr)
                sender = keys.id_from_key(key)
                try:
                    if sender is None or sender >= n:
                        raise Rejected("unknown_sender", key)
                    msg = decode(sample.payload.to_bytes(), "share", dim, sender)
                    check_input_bound(msg.u, scenario.robots.u_max)
                except Rejected as err:
                    rejects.reject("share", key, err)
                    continue
                known = peers.get(sender)
                if sender != robot_id and (known is None or msg.seq > known.seq):
                    peers[sender] = PeerState(sender, msg.seq, msg.t, msg.p, msg.v, msg.u)
            now = time.monotonic()
            if sense is None:
                if now >= next_hello:
                    hello_pub.put(hello)
                    next_hello = now + HELLO_PERIOD_S
                if now - started_mono > scenario.world.connect_timeout_s + WORLD_SILENCE_S:
                    log.error("robot %d: no sensing from the world, giving up", robot_id)
                    return 2
                time.sleep(0.005)
                continue
            if now - sense_mono > WORLD_SILENCE_S:
                log.error("robot %d: the world has been silent for %.1f s", robot_id, now - sense_mono)
                return 3
            # Control step, at this robot's own rate.
            if now < next_tick:
                time.sleep(min(next_tick - now, 0.005))
                continue
            next_tick = max(next_tick + period_s, now)  # skip missed ticks, do not burst
            now_world = sense.t + (now - sense_mono)
            out = controller.step(sense.p, sense.v, list(peers.values()), now_world)
            if out.status.value != "solved":
                non_solved += 1
                if non_solved <= 5 or non_solved % 100 == 0:
                    log.warning("robot %d t=%.2f: QP %s (%d so far), braking", robot_id, now_world,
                                out.status.value, non_solved)
            seq += 1
            act_pub.put(encode(Actuation(
                robot_id, seq, now_world, out.u, out.status.value, out.solve_time_s * 1e6,
                tuple(Assumed(a.id, a.u_hat, a.age_s) for a in out.neighbours),
            )))
            share_pub.put(encode(Share(robot_id, seq, sense.t, sense.p, sense.v, out.u)))
    if rejects.total:
        log.warning("robot %d rejected messages: %s", robot_id, rejects.as_dict())
    log.info("robot %d done: %d steps, %d not solved", robot_id, seq, non_solved)
    return 0


def _stopped(ctl_sub: zenoh.Subscriber, dim: int, rejects: RejectCounter) -> bool:
    while (sample := ctl_sub.try_recv()) is not None:
        try:
            if isinstance(decode(sample.payload.to_bytes(), "stop", dim), Stop):
                return True
        except Rejected as err:
            rejects.reject("ctl", str(sample.key_expr), err)
    return False
