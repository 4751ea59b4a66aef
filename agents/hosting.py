"""Several robot nodes in one process (`swarm agent --ids 0-49`, `launch.robots_per_process`).

Each hosted robot is a whole `RobotNode` with its own Zenoh session (its own credentials
and ACL identity), its own keys and its own fault-injected links: the network between two
robots of one process is the real one, through the router. What they share is the
interpreter (memory: ~80 MB per process instead of per robot) and its one thread: the loops
below visit every node in turn, with the same rules as the one-robot loops of
agents/process.py (lockstep: answer each tick once, after the promised shares of the step
before have arrived; realtime: each node on its own control period, braking when its world
falls silent). Lockstep trajectories are therefore those of one robot per process, bit for
bit (tests/test_hosting_runs.py).
"""

from __future__ import annotations

import contextlib
import logging
import os
import socket
import time

import zenoh

from hocbf_swarm.agents.process import (
    EXIT_NO_WORLD, EXIT_OK, HELLO_PERIOD_S, PEER_WAIT_LIMIT_S, WORLD_SILENCE_S, RobotNode, _StopFlag, _world_silent,
)
from hocbf_swarm.protocol.inbox import Doorbell, spin_wait
from hocbf_swarm.protocol.messages import Hello, encode
from hocbf_swarm.protocol.session import open_session

log = logging.getLogger("agent")


def parse_ids(text: str, n_robots: int) -> list[int]:
    """`0-4`, `0,2,5` or `0-2,7` -> sorted distinct ids, each in [0, n_robots)."""
    ids: set[int] = set()
    for part in text.split(","):
        part = part.strip()
        lo, _, hi = part.partition("-")
        try:
            a, b = int(lo), int(hi) if hi else int(lo)
        except ValueError:
            raise ValueError(f"--ids takes ranges and lists such as 0-4 or 0,2,5. Got: {text!r}") from None
        if a > b:
            raise ValueError(f"--ids: range {part!r} is empty")
        ids.update(range(a, b + 1))
    bad = [i for i in sorted(ids) if not 0 <= i < n_robots]
    if bad:
        raise ValueError(f"--ids must be in [0, {n_robots}) for this scenario. Got: {bad}")
    return sorted(ids)


def run_agents(scenario, ids: list[int], run_id: str, confs: dict[int, zenoh.Config]) -> int:
    """Host robots `ids`, each on its own session; returns the worst of their exit codes."""
    stop = _StopFlag()
    doorbell = Doorbell()
    with contextlib.ExitStack() as stack:
        nodes = []
        for i in ids:
            session = stack.enter_context(open_session(confs[i], timeout_s=scenario.world.connect_timeout_s))
            nodes.append(RobotNode(scenario, i, run_id, session, doorbell))
        log.info("robots %s up in one process (pid %d, %s), waiting for the world", ids, os.getpid(),
                 scenario.time.mode)
        hellos = {node.id: encode(Hello(node.id, os.getpid(), socket.gethostname())) for node in nodes}
        loop = _lockstep_many if scenario.time.mode == "lockstep" else _realtime_many
        codes = loop(nodes, hellos, stop, doorbell)
        for node in nodes:
            if node.stopped:
                node.stats_pub.put(encode(node.stats()))
        time.sleep(0.05)  # let the reliable stats messages leave before the sessions close
    for node in nodes:
        log.info("robot %d done: %d steps, %d not solved, links %s", node.id, node.seq, node.non_solved,
                 node.injector.summary())
    return max(codes.values())


def _await_start_many(nodes: list[RobotNode], hellos: dict[int, bytes], stop: _StopFlag, doorbell: Doorbell) -> bool:
    started = time.monotonic()
    next_hello = 0.0
    timeout_s = nodes[0].s.world.connect_timeout_s + WORLD_SILENCE_S
    while not stop.set and any(node.tick is None and not node.stopped for node in nodes):
        now = time.monotonic()
        for node in nodes:
            node.pump()
            if node.tick is None and now >= next_hello:
                node.hello_pub.put(hellos[node.id])
        if now >= next_hello:
            next_hello = now + HELLO_PERIOD_S
        if now - started > timeout_s:
            log.error("robots %s: no sensing from the world, giving up", [n.id for n in nodes if n.tick is None])
            return False
        doorbell.wait(0.005)
    return all(node.tick is not None or node.stopped for node in nodes)


def _pumped(nodes: list[RobotNode], codes: dict[int, int]):
    """The nodes still running, each having taken in what arrived; one the world stopped
    ends here (exit 0, in `codes`)."""
    for node in nodes:
        if node.id in codes:
            continue
        node.pump()
        if node.stopped:
            codes[node.id] = EXIT_OK
            continue
        yield node


def _lockstep_many(nodes: list[RobotNode], hellos: dict[int, bytes], stop: _StopFlag,
                   doorbell: Doorbell) -> dict[int, int]:
    """Each node answers each tick k once, after the shares of k-1 from the living have come
    (the rule and its reasons: agents/process.py, _lockstep_loop)."""
    if not _await_start_many(nodes, hellos, stop, doorbell):
        return {n.id: EXIT_OK if (stop.set or n.stopped) else EXIT_NO_WORLD for n in nodes}
    s = nodes[0].s
    per_control = max(1, int(round(1.0 / (s.control.rate_hz * s.world.physics_dt_s))))
    answered = {node.id: -1 for node in nodes}
    waiting_since: dict[int, float] = {}
    last_progress = time.monotonic()
    wait = spin_wait if nodes[0].spin else doorbell.wait
    codes: dict[int, int] = {}
    while not stop.set and len(codes) < len(nodes):
        progressed = waiting = False
        for node in _pumped(nodes, codes):
            tick = node.tick
            if tick is None or tick.step // per_control <= answered[node.id]:
                continue
            k = tick.step // per_control
            since = waiting_since.setdefault(node.id, time.monotonic())
            if not node.has_promised_shares(node.peers_promised(tick), k):
                if time.monotonic() - since <= PEER_WAIT_LIMIT_S:
                    waiting = True
                    continue
                log.error("robot %d step %d: promised shares missing after %.0f s; computing without them", node.id,
                          k, PEER_WAIT_LIMIT_S)
            waiting_since.pop(node.id)
            node.answer_tick(tick, k)
            answered[node.id] = k
            progressed = True
        now = time.monotonic()
        if progressed:
            last_progress = now
            continue
        heard = max([last_progress] + [n.world_heard_mono for n in nodes])
        if now - heard > WORLD_SILENCE_S + s.time.deadline_s:
            for node in nodes:
                codes.setdefault(node.id, _world_silent(node, now - heard))
            break
        wait(0.0002 if waiting else 0.02)
    for node in nodes:
        codes.setdefault(node.id, EXIT_OK)
    return codes


def _realtime_many(nodes: list[RobotNode], hellos: dict[int, bytes], stop: _StopFlag,
                   doorbell: Doorbell) -> dict[int, int]:
    """Each node on its own control period (agents/process.py, _realtime_loop)."""
    if not _await_start_many(nodes, hellos, stop, doorbell):
        return {n.id: EXIT_OK if (stop.set or n.stopped) else EXIT_NO_WORLD for n in nodes}
    s = nodes[0].s
    period_s = 1.0 / s.control.rate_hz
    next_tick = {node.id: time.monotonic() for node in nodes}
    seq = {node.id: 0 for node in nodes}
    codes: dict[int, int] = {}
    while not stop.set and len(codes) < len(nodes):
        for node in _pumped(nodes, codes):
            now = time.monotonic()
            silent_s = now - node.tick_mono
            if silent_s > WORLD_SILENCE_S:
                codes[node.id] = _world_silent(node, silent_s)
                continue
            if now < next_tick[node.id] or node.sense is None:
                continue
            next_tick[node.id] = max(next_tick[node.id] + period_s, now)  # skip missed ticks, do not burst
            seq[node.id] += 1
            if silent_s > s.world.command_timeout_s:
                node.brake_step(seq[node.id])
            else:
                node.control_step(seq[node.id])
        pending = [next_tick[n.id] for n in nodes if n.id not in codes]
        if pending:  # to the next period of any of them (agents/process.py, _realtime_loop)
            doorbell.wait(max(min(pending) - time.monotonic(), 0.0005))
    return codes
