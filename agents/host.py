"""The robot process: N robot nodes (agents/node.py) in one thread, each on its own session.

`swarm agent --id I` hosts one robot, `--ids 0-49` (`launch.robots_per_process`) several: the
same loop either way. Each hosted robot has its own Zenoh session (its own credentials and ACL
identity), its own keys and its own fault-injected links: the network between two robots of
one process is the real one, through the router. What they share is the interpreter (memory)
and its one thread (CPU).

Lifecycle: every node declares its subscribers, then says hello to the world every 0.1 s
until its first sensing arrives (so nothing is published into the void). Then:

- lockstep (`NodeHost.lockstep`): each node answers each tick k exactly once, after the shares
  of k-1 from the living have come (the rule and its reasons: agents/node.py); one pass over
  the nodes (`answer_due`) is also what the in-process transport runs at every tick
  (hocbf_swarm/inproc.py), so one rule serves both transports;
- realtime (`NodeHost.realtime`): each node on its own control period, sleeping between
  periods; what arrived meanwhile is taken in at the next period, each sample at the arrival
  time the router stamped on it. A node whose world has been silent longer than the command
  timeout brakes, as the world does.

A node ends on the world's stop message (it then sends its link statistics), on
SIGINT/SIGTERM, or when the world has been silent for `WORLD_SILENCE_S`: exit 0 if the world
had reached its duration, 3 if it vanished mid-run, 2 if no sensing ever came.
"""

from __future__ import annotations

import contextlib
import logging
import os
import socket
import time
from collections.abc import Iterator

import zenoh

from hocbf_swarm.agents.batch import shared_many, step_many
from hocbf_swarm.agents.node import RobotNode, StepInput
from hocbf_swarm.models.config import robot_models
from hocbf_swarm.protocol.inbox import Doorbell, spin_wait
from hocbf_swarm.protocol.intake import ShareIntake
from hocbf_swarm.protocol.messages import Hello, encode
from hocbf_swarm.protocol.session import open_session
from hocbf_swarm.protocol.stopping import StopFlag
from hocbf_swarm.spec import Scenario

log = logging.getLogger("agent")
HELLO_PERIOD_S = 0.1
WORLD_SILENCE_S = 5.0  # a world silent this long (wall time) has gone: the robot exits
# Lockstep: the longest wait for a share the world's tick promises. Past it the robot computes
# without it, counts it (`promised_share_timeouts`: the run's health says degraded, and its
# trajectory may depend on the host's load), and goes on. A promise the world made from a
# robot's wrong word about its share cell would otherwise stall everyone for good.
PEER_WAIT_LIMIT_S = 10.0
# Exit statuses of `swarm agent` (docs/outputs.md, "Exit statuses"):
EXIT_OK = 0  # the world's stop arrived, or the world's clock had reached duration_s (it finished)
EXIT_NO_WORLD = 2  # no sensing ever came
EXIT_WORLD_VANISHED = 3  # the world went silent mid-run for WORLD_SILENCE_S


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


def world_finished(t_last_s: float, duration_s: float, control_period_s: float) -> bool:
    """Whether a world whose last tick was at t_last_s had finished its run: its last tick
    comes within one control period of the end."""
    return t_last_s >= duration_s - control_period_s - 1e-9


def world_silent(node: RobotNode, silent_s: float) -> int:
    """A silent world that had reached its duration finished (its stop was lost or late):
    exit 0. One that went silent mid-run vanished: exit 3."""
    t_last = node.tick.t if node.tick is not None else 0.0
    if world_finished(t_last, node.s.duration_s, node.s.control_period_s):
        log.info("robot %d: the world reached t=%.3f of %.3f s and went quiet: it finished", node.id, t_last,
                 node.s.duration_s)
        return EXIT_OK
    log.error("robot %d: the world has been silent for %.1f s since t=%.3f (of %.3f s): it vanished", node.id,
              silent_s, t_last, node.s.duration_s)
    return EXIT_WORLD_VANISHED


class NodeHost:
    """N robot nodes driven in one thread (module docstring). `codes` holds each ended
    node's exit code."""

    def __init__(self, nodes: list[RobotNode], doorbell: Doorbell, stop: StopFlag) -> None:
        self.nodes = nodes
        self.doorbell, self.stop = doorbell, stop
        self.s = nodes[0].s
        self.codes: dict[int, int] = {}
        self.answered = {node.id: -1 for node in nodes}
        self._waiting_since: dict[int, float] = {}

    def running(self) -> Iterator[RobotNode]:
        """The nodes still running, each having taken in what arrived; one the world stopped
        ends here (exit 0)."""
        for node in self.nodes:
            if node.id in self.codes:
                continue
            node.pump()
            if node.stopped:
                self.codes[node.id] = EXIT_OK
                continue
            yield node

    def await_start(self) -> bool:
        """Say hello until every node has its first sensing (or the world stopped it)."""
        hellos = {node.id: encode(Hello(node.id, os.getpid(), socket.gethostname())) for node in self.nodes}
        started = time.monotonic()
        next_hello = 0.0
        timeout_s = self.s.world.connect_timeout_s + WORLD_SILENCE_S
        while not self.stop.set and any(node.tick is None and not node.stopped for node in self.nodes):
            now = time.monotonic()
            for node in self.nodes:
                node.pump()
                if node.tick is None and now >= next_hello:
                    node.hello_pub.put(hellos[node.id])
            if now >= next_hello:
                next_hello = now + HELLO_PERIOD_S
            if now - started > timeout_s:
                log.error("robots %s: no sensing from the world, giving up",
                          [n.id for n in self.nodes if n.tick is None])
                return False
            self.doorbell.wait(0.005)
        return all(node.tick is not None or node.stopped for node in self.nodes)

    def _not_started(self) -> dict[int, int]:
        return {n.id: EXIT_OK if (self.stop.set or n.stopped) else EXIT_NO_WORLD for n in self.nodes}

    # -- lockstep -------------------------------------------------------------------------
    def answer_due(self, strict: bool = False) -> tuple[bool, bool]:
        """One pass: every running node answers its new tick if the shares it promises are in,
        all of them in one call of the controllers (agents/controller.step_many), then each
        publishes in id order. Returns (some node answered, some node waits for shares).
        `strict`: a node whose promised shares are missing is a bug (the in-process bus loses
        nothing), raised at once."""
        waiting = False
        due: list[tuple[RobotNode, StepInput]] = []
        answering = time.monotonic()
        for node in self.running():
            k = node.due(self.answered[node.id])
            if k is None:
                continue
            if not node.ready(k):
                if strict:
                    raise RuntimeError(f"robot {node.id} step {k}: promised shares of {node.missing(k)} missing "
                                       "on the in-process bus")
                since = self._waiting_since.setdefault(node.id, time.monotonic())
                if time.monotonic() - since <= PEER_WAIT_LIMIT_S:
                    waiting = True
                    continue
                log.error("robot %d step %d: shares of %s missing after %.0f s; computing without them", node.id,
                          k, node.missing(k), PEER_WAIT_LIMIT_S)
                node.promised_share_timeouts += 1
            noticed = self._waiting_since.pop(node.id, None) or time.monotonic()
            node.lag_s += max(0.0, noticed - node.tick_mono)
            node.peer_wait_s += max(0.0, answering - noticed)
            due.append((node, node.begin_tick(node.tick, k)))
            self.answered[node.id] = k
        if not due:
            return False, waiting
        steps = [step for _, step in due]
        outs = step_many([node.controller for node, _ in due], [s.x for s in steps], [s.peers for s in steps],
                         [s.now for s in steps])
        shares = shared_many([node.controller for node, _ in due], [s.sensed for s in steps], [o.u for o in outs])
        for (node, step), out, share in zip(due, outs, shares):
            node.end_step(step, out, share)
        share_s = (time.monotonic() - answering) / len(due)  # the batch's time, in equal parts
        for node, _ in due:
            node.compute_s += share_s
        return True, waiting

    def lockstep(self) -> dict[int, int]:
        """Answer every tick of every node until the world stops them (module docstring)."""
        if not self.await_start():
            return self._not_started()
        last_progress = time.monotonic()
        wait = spin_wait if self.nodes[0].spin else self.doorbell.wait
        while not self.stop.set and len(self.codes) < len(self.nodes):
            progressed, waiting = self.answer_due()
            now = time.monotonic()
            if progressed:
                last_progress = now
                continue
            heard = max([last_progress] + [n.world_heard_mono for n in self.nodes])
            if now - heard > WORLD_SILENCE_S + self.s.time.deadline_s:
                for node in self.nodes:
                    self.codes.setdefault(node.id, world_silent(node, now - heard))
                break
            wait(0.0002 if waiting else 0.02)  # a sleeping robot is woken by the tick itself
        for node in self.nodes:
            self.codes.setdefault(node.id, EXIT_OK)
        return self.codes

    # -- realtime -------------------------------------------------------------------------
    def realtime(self) -> dict[int, int]:
        """Each node on its own control period until the world stops it (module docstring)."""
        if not self.await_start():
            return self._not_started()
        period_s = self.s.control_period_s
        timeout_s = self.s.world.command_timeout_s
        next_tick = {node.id: time.monotonic() for node in self.nodes}
        seq = {node.id: 0 for node in self.nodes}
        while not self.stop.set and len(self.codes) < len(self.nodes):
            for node in self.running():
                now = time.monotonic()
                silent_s = now - node.tick_mono
                if silent_s > WORLD_SILENCE_S:
                    self.codes[node.id] = world_silent(node, silent_s)
                    continue
                if now < next_tick[node.id] or node.sense is None:
                    continue
                late = now - next_tick[node.id]
                if late >= period_s:  # periods this robot's host was too busy (or stopped) to run
                    node.periods_missed += int(late // period_s)
                next_tick[node.id] = max(next_tick[node.id] + period_s, now)  # skip missed ticks, do not burst
                seq[node.id] += 1
                if silent_s > timeout_s:  # the world's own rule, mirrored
                    if node.braking_steps == 0 or silent_s - period_s <= timeout_s:
                        log.warning("robot %d: no sensing for %.2f s at world t=%.2f: braking", node.id, silent_s,
                                    node.tick.t)
                    node.brake_step(seq[node.id])
                else:
                    node.control_step(seq[node.id])
            pending = [next_tick[n.id] for n in self.nodes if n.id not in self.codes]
            if pending:  # sleep to the next period of any of them; arrivals are stamped meanwhile
                self.doorbell.wait(max(min(pending) - time.monotonic(), 0.0005))
        return self.codes


def run_agents(scenario: Scenario, ids: list[int], run_id: str, confs: dict[int, zenoh.Config]) -> int:
    """Host robots `ids`, each on its own session, until the world stops the run; returns the
    worst of their exit codes."""
    doorbell = Doorbell()
    with StopFlag() as stop, contextlib.ExitStack() as stack:
        nodes = []
        intake = ShareIntake.for_models(scenario.n_robots, scenario.dim, robot_models(scenario),
                                        scenario.control.rate_hz)  # each share decoded once here
        for i in ids:
            session = stack.enter_context(open_session(confs[i], timeout_s=scenario.world.connect_timeout_s))
            nodes.append(RobotNode(scenario, i, run_id, session, doorbell, intake))
        log.info("robot%s %s up (pid %d, %s), waiting for the world", "s" if len(ids) > 1 else "",
                 ids if len(ids) > 1 else ids[0], os.getpid(), scenario.time.mode)
        host = NodeHost(nodes, doorbell, stop)
        codes = host.lockstep() if scenario.time.mode == "lockstep" else host.realtime()
        for node in nodes:
            if node.stopped:
                node.stats_pub.put(encode(node.stats()))
        time.sleep(0.05)  # let the reliable stats messages leave before the sessions close
    for node in nodes:
        if node.rejects.total:
            log.warning("robot %d rejected messages: %s", node.id, node.rejects.as_dict())
        log.info("robot %d done: %d steps, %d not solved, links %s", node.id, node.seq, node.non_solved,
                 node.injector.summary())
        if node.lockstep:
            log.info("robot %d lockstep timing: %.2f s from tick to noticing it, %.2f s waiting for peers, "
                     "%.2f s computing and publishing", node.id, node.lag_s, node.peer_wait_s, node.compute_s)
    return max(codes.values())


def run_agent(scenario: Scenario, robot_id: int, run_id: str, conf: zenoh.Config) -> int:
    """Run robot `robot_id` alone in this process (`run_agents` with one robot)."""
    return run_agents(scenario, [robot_id], run_id, {robot_id: conf})
