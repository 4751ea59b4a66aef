"""A robot node: one robot's inbound links, its knowledge of the world, its outbound messages.

Free of loops and of waiting: agents/host.py drives N nodes (one robot per process is N = 1;
the in-process transport drives them all). Every inbound message goes through the robot's
`FaultInjector` (the receiving end of its links: loss, delay, duplication, corruption,
partitions), then is validated (rejects are counted, logged, never applied) and
sequence-checked (stale and duplicate messages are discarded, gaps counted). With scoped shares
(`network.share_scope = "cells"`, protocol/scoped.py) a robot hears only the grid cells near
its own.

World time: each robot estimates the world's clock from the raw sensing stream (before fault
injection: the clock is a service, not data), and stamps and ages everything in it.

Lockstep's release rule, here once: tick k (a sensing message for control step k) is answered
exactly once (`due`), after the shares of step k-1 from every robot the tick lists alive have
arrived (`ready`): each of those robots put its share before its answer to k-1, so waiting
for them is waiting for the wire, never for a dead peer, however slow the host; computing
without one would make the trajectory depend on the host's load.
"""

from __future__ import annotations

import collections
import itertools
import logging
import math
import time
from dataclasses import dataclass

import numpy as np
import zenoh

from hocbf_swarm.agents.board import ShareBoard
from hocbf_swarm.agents.controller import Controller, ControlOutput
from hocbf_swarm.agents.estimators import PeerState, peer_of_share
from hocbf_swarm.models.base import Array
from hocbf_swarm.models.config import robot_models
from hocbf_swarm.models.rules import share_grid
from hocbf_swarm.protocol import keys
from hocbf_swarm.protocol.faults import WORLD, FaultInjector, SequenceTracker, network_model
from hocbf_swarm.protocol.inbox import Doorbell, Inbox, PerSender
from hocbf_swarm.protocol.intake import ShareIntake
from hocbf_swarm.protocol.messages import (
    Actuation,
    Dims,
    RejectCounter,
    Rejected,
    Reports,
    Sense,
    Share,
    Stats,
    Stop,
    Waiting,
    decode,
    decode_control,
    encode,
)
from hocbf_swarm.protocol.scoped import ScopedShares
from hocbf_swarm.protocol.session import QOS, inbox_capacity, qos
from hocbf_swarm.protocol.stats import Tally
from hocbf_swarm.protocol.windows import SEQ_SLACK_S, check_sense_step
from hocbf_swarm.spec import Scenario

log = logging.getLogger("agent")


@dataclass(frozen=True)
class StepInput:
    """One control step's input to the controller (`RobotNode.begin_step`)."""

    seq: int
    now: float  # world time
    sensed: np.ndarray  # the state the world sensed
    x: np.ndarray  # the state the controller is given (sensed, or brought forward to now)
    peers: list[PeerState]
# Up to this many robots a node hears each peer's shares on a ring of its own; beyond, the
# subscriptions (N per robot, N^2 in the router) cost more than the isolation is worth.
PER_SENDER_MAX_ROBOTS = 64


class RobotNode:
    """A robot's inbound links, its knowledge of the world, and its outbound messages."""

    def __init__(self, scenario: Scenario, robot_id: int, run_id: str, session: zenoh.Session,
                 doorbell: Doorbell | None = None, intake: ShareIntake | None = None,
                 board: ShareBoard | None = None) -> None:
        """`doorbell` and `intake`: shared by the nodes one process hosts (`run_agents`), so
        that one wait wakes for any of them and each share is decoded and checked once
        (protocol/intake.py). `board`: in process, the shares come from it instead of a
        subscription of this node's own (agents/board.py)."""
        self.s, self.id, self.run_id = scenario, robot_id, run_id
        self.dim, self.n = scenario.dim, scenario.n_robots
        self.lockstep = scenario.time.mode == "lockstep"
        self.per_control = scenario.steps_per_control
        self.n_steps = scenario.n_steps
        models = robot_models(scenario)
        self.model = models[robot_id]
        # Shares are world-frame (protocol/messages.py): the intake bounds their u, the sender's
        # y'', by its model's accel_bound, and their v by its speed_bound (a double integrator
        # has none: unchecked). A share claiming 10 m/s of a robot that cannot do 1 would make
        # its barrier row vacuous.
        self.intake = intake or ShareIntake.for_models(self.n, self.dim, models, scenario.control.rate_hz)
        self.sense_dims = Dims(self.dim, len(self.model.input_names), len(self.model.extra_names))
        self.controller = Controller(scenario, robot_id, models)
        self.injector = FaultInjector(network_model(scenario.network, scenario.seed), robot_id)
        self.rejects = RejectCounter(log)
        self.share_seq = SequenceTracker()
        self.sense_seq = SequenceTracker(count_gaps=False)  # sensing carries the physics step
        self.delays_ms = {"share": Tally(), "sense": Tally()}  # streaming: constant memory
        self.sent = {"share": 0, "act": 0}
        self.peers: dict[int, PeerState] = {}
        self.sensed_states = scenario.network.neighbour_states == "sensed"  # the world's word on states, not peers'
        # sensed neighbour states: the latest (seq, u, stamp) shared by robots not yet sensed
        self.unsensed_inputs: dict[int, tuple[int, np.ndarray, float]] = {}
        self.sense: Sense | None = None  # the latest released (possibly delayed) sensing
        self.tick: Sense | None = None  # the latest raw sensing: the clock, and lockstep's tick
        self.tick_mono = 0.0
        self.clock_anchor: tuple[int, float] | None = None  # realtime: the first tick's step and arrival
        self.raw_share_seq: dict[int, int] = {}  # lockstep: the newest seq seen on the wire
        self.seq = 0
        self.non_solved = 0
        self.candidates_max = self.rows_max = 0
        self.last_u = np.zeros(len(self.model.input_names))  # the input this robot last commanded
        self.braking_steps = 0  # control steps spent braking for a silent world
        self.promised_share_timeouts = 0  # lockstep: ticks answered without a promised share (host.py)
        self.periods_missed = 0  # realtime: control periods skipped because the loop ran late (host.py)
        # The clock estimate runs at most this far past the world's latest tick (Scenario.clock_lead_s)
        self.clock_lead_s = scenario.clock_lead_s
        self.stopped = False
        self.world_heard_mono = 0.0  # lockstep: the world's last `Waiting` (it is alive, held up)
        # lockstep: the last actuation sent (seq, bytes), sent again when the world's `Waiting`
        # names this robot for the tick it answered: the world never got it (a flood of forged
        # actuations on this robot's key pushed it out of the world's ring before it was read)
        self.last_act: tuple[int, bytes] | None = None
        self.acts_resent = 0
        self.lag_s = self.peer_wait_s = self.compute_s = 0.0  # lockstep timing, for the log
        self.doorbell = doorbell or Doorbell()
        # Lockstep waits for the tick: spinning polls it; sleeping has Zenoh ring the doorbell.
        self.spin = self.lockstep and scenario.time.spins(scenario.n_robots + 1)
        # Realtime: stamped inboxes (protocol/inbox.py): the loop sleeps to its next period.
        self.sense_sub = Inbox(session, keys.robot_key(run_id, "sense", robot_id), self.doorbell, 64,
                               blocking=self.lockstep and not self.spin, stamped=not self.lockstep)
        mode = scenario.time.mode
        # Shares: every robot's (one wildcard), or scoped to grid cells (geometry/cells.py).
        grid = share_grid(scenario)
        self.scope: ScopedShares | None = None
        self.scope_counts = {"out_of_scope": 0, "handover_copies": 0, "departures": 0}
        self._forgot_for: tuple[int, ...] | None = None  # the own cell peers were last checked against
        self.board = board
        if board is not None:
            board.join(self)
        elif grid is None and self.n <= PER_SENDER_MAX_ROBOTS and not hasattr(session, "subscribe_inproc"):
            # One ring per peer over Zenoh (protocol/inbox.PerSender): a flood on robot k's share
            # key (an insider with its credentials) overwrites only robot k's shares. Its own key
            # too: a share in its name from another session is a forgery, counted as own_id.
            self.share_sub = PerSender(session, [keys.robot_key(run_id, "share", j) for j in range(self.n)],
                                       self.doorbell, max(16, inbox_capacity(self.n) // self.n),
                                       remote_only=True, stamped=not self.lockstep)
        elif grid is None:  # in process (no hostile sessions) or a large swarm: one wildcard ring
            self.share_sub = Inbox(session, keys.channel_wildcard(run_id, "share"), self.doorbell,
                                   inbox_capacity(self.n), remote_only=True, stamped=not self.lockstep)
        if grid is None:
            self.share_pub = session.declare_publisher(keys.robot_key(run_id, "share", robot_id),
                                                       **qos("share", mode, scenario.network.express))
        else:
            self.scope = self.share_sub = ScopedShares(
                grid, run_id, robot_id, session, self.doorbell, inbox_capacity(self.n), scenario.starts[robot_id],
                qos("share", mode, scenario.network.express), ring=self.lockstep and not self.spin)
        # Realtime: the stop rings the doorbell of a robot asleep until its next period.
        self.ctl_sub = Inbox(session, keys.control_key(run_id), self.doorbell, 8, blocking=not self.lockstep)
        self.act_pub = session.declare_publisher(keys.robot_key(run_id, "act", robot_id),
                                                 **qos("act", mode, scenario.network.express))
        self.hello_pub = session.declare_publisher(keys.robot_key(run_id, "hello", robot_id), **QOS["hello"])
        self.stats_pub = session.declare_publisher(keys.robot_key(run_id, "stats", robot_id), **QOS["hello"])
        # Realtime: a liveliness token, and everyone's watched. A token seen and then gone is
        # a robot whose session closed (its process died): it can no longer reach the world,
        # which brakes it, so from then on it is a braked disc (agents/topology.braked_disc).
        # Lockstep has the tick's alive list instead (the same fact at the same tick for all).
        self.gone: dict[int, float] = {}  # robot -> world time its token was seen gone
        self._token_events: collections.deque = collections.deque(maxlen=4 * self.n + 16)
        self._tokens_seen: set[int] = set()
        self.alive_token = self.alive_sub = None
        if not self.lockstep and hasattr(session, "liveliness"):
            liveliness = session.liveliness()
            self.alive_token = liveliness.declare_token(keys.robot_key(run_id, "alive", robot_id))
            self.alive_sub = liveliness.declare_subscriber(keys.channel_wildcard(run_id, "alive"), self._on_token,
                                                           history=True)

    def _on_token(self, sample) -> None:
        """Zenoh's thread: note a liveliness change; `pump` takes it in."""
        self._token_events.append((str(sample.key_expr), sample.kind == zenoh.SampleKind.DELETE))
        self.doorbell.ring()

    def _take_tokens(self) -> None:
        while self._token_events:
            key, dropped = self._token_events.popleft()
            j = keys.id_from_key(key)
            if j is None or j >= self.n or j == self.id:
                continue
            if not dropped:
                self._tokens_seen.add(j)
                if self.gone.pop(j, None) is not None:
                    log.warning("robot %d: robot %d's liveliness token is back at t=%.3f", self.id, j,
                                self.world_time())
            elif j in self._tokens_seen and j not in self.gone and not self.stopped:  # (at the end all go)
                self.gone[j] = self.world_time()
                log.warning("robot %d: robot %d's liveliness token is gone at t=%.3f: counted dead", self.id, j,
                            self.gone[j])

    # -- time ------------------------------------------------------------------------------
    def world_time(self) -> float:
        """Virtual time of the current tick (lockstep) or the estimated world clock."""
        if self.tick is None:
            return 0.0
        if self.lockstep:
            return self.tick.t
        return self.world_time_at(time.monotonic())

    def world_time_at(self, mono: float) -> float:
        """Realtime: the estimated world clock at monotonic time `mono` (when a sample came).
        Never ahead of the world by more than clock_lead_s: a stalled world stops the clock.
        Before the first tick the clock reads 0 (a share can come before this robot's first
        sensing, and a hostile session can send one any time)."""
        if self.tick is None:
            return 0.0
        return self.tick.t + min(mono - self.tick_mono, self.clock_lead_s)

    def _arrival(self, sample) -> float:
        """A sample's arrival in world time (its stamp, if its inbox notes one; else now)."""
        if self.lockstep or not sample.t_mono:
            return self.world_time()
        return self.world_time_at(sample.t_mono)

    # -- inbound ---------------------------------------------------------------------------
    def pump(self) -> None:
        """Move arrived messages into the injector; release and apply what is due.

        Each message is validated once, on arrival (a rejected one never enters the link);
        only a copy the injector corrupted is decoded again when released."""
        while (sample := self.ctl_sub.try_recv()) is not None:
            try:
                msg = decode_control(sample.data)
            except Rejected as err:
                self.rejects.reject("ctl", sample.key, err)
                continue
            if isinstance(msg, Stop):
                self.stopped = True
            else:  # Waiting: the world is alive, held at a tick by a slow robot
                self.world_heard_mono = time.monotonic()
                self._answer_again(msg)
        while (sample := self.sense_sub.try_recv()) is not None:
            try:
                msg = decode(sample.data, "sense", self.sense_dims, self.id)
                self._check_sense(msg)
            except Rejected as err:
                self.rejects.reject("sense", sample.key, err)
                continue
            if self.tick is None or msg.step > self.tick.step:  # the clock: raw, before faults
                self.tick, self.tick_mono = msg, sample.t_mono or time.monotonic()
                if self.clock_anchor is None:
                    self.clock_anchor = (msg.step, self.tick_mono)
            # Lockstep: a message's fate is decided in virtual time from when it was sent, so
            # it does not depend on when the wire happened to deliver it.
            self.injector.receive("sense", WORLD, sample.data, msg.t if self.lockstep else self._arrival(sample),
                                  msg)
        self._take_shares()
        self._take_tokens()
        self.release()

    def _answer_again(self, waiting: Waiting) -> None:
        """Lockstep: the world waits for this robot's answer to the tick it already answered
        (seq = step + 1): send the same bytes again. The world takes a seq once, so a copy of
        one it did get counts as a stale command, never as a second input."""
        last = self.last_act
        if self.lockstep and last is not None and self.id in waiting.robots and last[0] == waiting.step + 1:
            self.act_pub.put(last[1])
            self.acts_resent += 1
            log.warning("robot %d: the world is waiting for step %d, which it answered: sent again", self.id,
                        waiting.step)

    def _take_shares(self) -> None:
        """The shares that arrived, admitted (protocol/intake.py) into the injector. One loop
        over every peer's share each step: its lookups are taken out of it."""
        if self.board is not None:
            self.board.take(self)
            return
        recv, admit, receive, reject = self.share_sub.try_recv, self.intake.admit, self.injector.receive, \
            self.rejects.reject
        me, lockstep, scope, raw = self.id, self.lockstep, self.scope, self.raw_share_seq
        # Both windows on this robot's own clock, never on its estimate of the world's: after a
        # stop (SIGSTOP, an overloaded host) a robot's rings hand it peers' fresh shares before
        # the world's fresh sensing (another priority queue), and its estimate is then seconds
        # old. In lockstep that clock is the tick's time, fixed once the sensing is in.
        own = self.seq_clock_s()
        while (sample := recv()) is not None:
            try:
                sender, msg = admit(sample.key, sample.data, me, own if lockstep else self.seq_clock_s())
            except Rejected as err:
                reject("share", sample.key, err)
                continue
            if scope is not None and not self._in_scope(sample.key, sender, msg):
                continue
            if lockstep:
                if msg.seq > raw.get(sender, -1):
                    raw[sender] = msg.seq
                receive("share", sender, sample.data, msg.t_sent, msg)
            else:
                receive("share", sender, sample.data, self._arrival(sample), msg)

    def _check_sense(self, msg: Sense) -> None:
        """The world's clock may only move as fast as time passes (protocol/windows.py)."""
        dt = self.s.world.physics_dt_s
        if self.tick is None:
            anchor, advance = None, math.inf
        elif self.lockstep:
            anchor, advance = self.tick.step, self.per_control
        else:
            assert self.clock_anchor is not None  # set with the first tick
            anchor = self.clock_anchor[0]
            advance = (time.monotonic() - self.clock_anchor[1] + SEQ_SLACK_S) / dt
        check_sense_step(msg.step, msg.t, dt, anchor, self.n_steps, advance)
        for name, listed in (("alive", msg.alive), ("dead", msg.dead)):
            if listed and max(listed) >= self.n:
                raise Rejected("unknown_robot", f"{name} lists {max(listed)} of {self.n} robots")

    def _in_scope(self, key: str, sender: int, msg: Share) -> bool:
        """Scoped shares (protocol/scoped.py): whether an arrived share enters the link."""
        kind = self.scope.classify(key, msg.p, msg.seq if self.lockstep else None)
        if kind == "out_of_scope":
            self.scope_counts["out_of_scope"] += 1
            return False
        if kind == "copy":  # the original is on the wire too; the world counted either
            self.scope_counts["handover_copies"] += 1
            if self.lockstep:
                self.raw_share_seq[sender] = max(self.raw_share_seq.get(sender, -1), msg.seq)
            return False
        return True

    def forget_out_of_block(self) -> None:
        """Scoped shares: robots whose last share lies beyond this robot's block are out of
        its range (more than R away): they are forgotten, not kept as silent neighbours.
        Checked when its own cell has changed (a peer's own moves are checked as its shares
        are applied); nothing to do without scoped shares."""
        if self.scope is None or self.scope.cell == self._forgot_for:
            return
        self._forgot_for = self.scope.cell
        for j in [j for j, peer in self.peers.items() if not self.scope.in_block(peer.p)]:
            del self.peers[j]
            self.share_seq.last.pop(j, None)  # its return is not a gap in its sequence

    def seq_clock_s(self) -> float:
        """How long robots can have been counting control steps, and the latest world time a
        peer's stamp can carry (protocol/windows.py): the virtual time in lockstep; in realtime
        the first accepted tick's world time plus the monotonic time since it arrived, which goes
        on when the world stalls or slips (the world never runs ahead of the wall clock)."""
        if self.lockstep or self.clock_anchor is None:
            return self.world_time()
        step, mono = self.clock_anchor
        return step * self.s.world.physics_dt_s + time.monotonic() - mono

    def release(self) -> None:
        now = self.world_time()
        # Lockstep: a share sent at this very tick (by a robot computing alongside this one)
        # is never visible in it, whether or not it has already arrived: shares are released
        # strictly before now, so the outcome does not depend on the race. The tick's own
        # sensing is due now and is used now, as in realtime.
        strict = ("share",) if self.lockstep else ()
        # A message's measured delay ends when it became available: in realtime when it fell
        # due (arrival + injected delay), not when the loop woke for its next period.
        lockstep, apply_share = self.lockstep, self._apply_share
        for channel, sender, data, msg, due in self.injector.release(now, strictly_before=strict, with_due=True):
            at = now if lockstep else min(due, now)
            if msg is not None and channel == "share":  # the most of them: every peer's, every step
                apply_share(sender, msg, at)
                continue
            if msg is None:  # a copy the injector corrupted: the codec must catch it
                try:
                    msg = decode(data, channel, self.sense_dims if channel == "sense" else self.dim,
                                 self.id if channel == "sense" else sender)
                    if channel == "share":
                        self.intake.check_values(sender, msg)
                except Rejected as err:
                    self.rejects.reject(channel, f"{channel}/{sender}", err)
                    continue
            if channel == "sense":
                self._apply_sense(msg, at)
            else:
                self._apply_share(sender, msg, at)
        if self.board is not None:  # its shares' own queue (agents/board.py); independent of sensing's
            self.board.release(self, now)

    def _apply_sense(self, msg: Sense, now: float) -> None:
        if not self.sense_seq.accept(WORLD, msg.step):
            return
        self.delays_ms["sense"].add((now - msg.t) * 1e3)
        self.sense = msg
        if self.s.network.neighbour_states == "sensed":
            for nb in msg.nbrs:
                if nb.id != self.id and 0 <= nb.id < self.n:
                    known = self.peers.get(nb.id)
                    if known is not None:
                        seq, u, u_stamp = known.seq, known.u, known.input_stamp_s
                    else:  # first sensed: the input its shares said while it was out of sight
                        seq, u, u_stamp = self.unsensed_inputs.pop(nb.id, (0, np.zeros(self.dim), msg.t))
                    self.peers[nb.id] = PeerState(nb.id, seq, msg.t, nb.p, nb.v, u, u_stamp)

    def _apply_share(self, sender: int, msg: Share, now: float, peer: PeerState | None = None) -> None:
        """Take in a released share. `peer`: `peer_of_share(sender, msg)` if already made (the
        in-process board makes it once for every receiver: agents/board.py)."""
        if not self.share_seq.accept(sender, msg.seq):
            return
        if self.scope is not None and not self.scope.in_block(msg.p):  # it left this robot's range
            self.scope_counts["departures"] += 1
            self.peers.pop(sender, None)
            self.share_seq.last.pop(sender, None)
            return
        self.delays_ms["share"].add((now - msg.t_sent) * 1e3)
        if self.sensed_states:
            # A peer's word about its own state is never taken: the world's sensing is. Only
            # its input is (bounded by its model: check_input_bound). A share from a robot the
            # world has not sensed near this one (out of range, or a ghost an insider made up)
            # places nobody; its input waits for the robot to be sensed.
            known = self.peers.get(sender)
            if known is None:
                self.unsensed_inputs[sender] = (msg.seq, msg.u, msg.t)
                return
            self.peers[sender] = PeerState(sender, msg.seq, known.stamp_s, known.p, known.v, msg.u, msg.t)
        else:
            self.peers[sender] = peer if peer is not None else peer_of_share(sender, msg)

    # -- outbound --------------------------------------------------------------------------
    def control_step(self, seq: int) -> None:
        """Compute and publish this robot's input from what it knows now (`begin_step`, the
        controller, `end_step`: the host does the three for several robots at once)."""
        step = self.begin_step(seq)
        self.end_step(step, self.controller.step(step.x, step.peers, step.now))

    def begin_step(self, seq: int) -> StepInput:
        """What the controller is given for the step of `seq`: the state, the peers, the time."""
        assert self.sense is not None
        now = self.world_time()
        sensed = self.model.state_from(self.sense.p, self.sense.v, self.sense.x)
        x = sensed
        if self.controller.auto_margin and now > self.sense.t:
            # Derived margins cover what is stale about the neighbours; the robot's own state
            # it can bring forward to now, with the input it commanded itself.
            x = self.model.predict(sensed, self.last_u, now - self.sense.t)
        # Lockstep: the tick says whom the world counts dead (raw, before faults: the same
        # list for every robot): they are braked (agents/neighbours.py). Its alive list is
        # the topology's (with scoped shares it lists only the robots this one hears).
        # Realtime: the raw tick's dead list is whom the world brakes now (world/clock.py).
        ticked = self.lockstep and self.tick is not None
        self.controller.set_liveness(self.tick.alive if ticked and self.scope is None else None,
                                     self.tick.dead if self.tick is not None else (), self.gone)
        self.forget_out_of_block()
        return StepInput(seq, now, sensed, x, list(self.peers.values()))

    def end_step(self, step: StepInput, out: ControlOutput, share: tuple[Array, Array, Array] | None = None) -> None:
        """Publish the controller's answer to `step` (its share, then its actuation); `share`:
        `Controller.shared` of it if the caller made it (agents/batch.shared_many)."""
        self._publish(step.seq, step.now, out, *(share or self.controller.shared(step.sensed, out.u)))

    def _publish(self, seq: int, now: float, out, share_p, share_v, share_u) -> None:
        self.last_u = out.u
        self.candidates_max = max(self.candidates_max, out.candidates)
        self.rows_max = max(self.rows_max, out.rows)
        if out.status.value != "solved":
            self.non_solved += 1
            if self.non_solved <= 5 or self.non_solved % 100 == 0:
                log.warning("robot %d t=%.2f: QP %s (%d so far), fallback %s", self.id, now,
                            out.status.value, self.non_solved, out.fallback)
        self.seq = seq
        # The share first: in lockstep both go in one queue (protocol/session.py), so an
        # actuation the world holds implies the share has left.
        share = encode(Share(self.id, seq, self.sense.t, share_p, share_v, share_u, now))
        if self.scope is None:
            self.share_pub.put(share)
            cell: tuple[int, ...] = ()
        else:  # subscriptions follow the share's cell before the actuation says where it went
            self.scope.move(seq, share_p)
            self.scope.publish(share)
            cell = self.scope.cell
        act = encode(Actuation(
            self.id, seq, now, out.u, out.status.value, out.solve_time_s * 1e6,
            Reports.of(out.neighbours), self.leader_code(), cell,
            self.s.command_lease_s,
        ))
        self.act_pub.put(act)
        self.last_act = (seq, act)
        self.sent["act"] += 1
        self.sent["share"] += 1

    def leader_code(self) -> int:
        """The leader (root) this robot follows now, for its actuation (agents/topology.py)."""
        topology = self.controller.topology
        return -1 if topology is None else topology.leader_code

    # -- lockstep (the Zenoh loop below and the in-process driver, hocbf_swarm/inproc.py) ----------
    def peers_promised(self, tick: Sense) -> list[int]:
        """The robots whose shares of the previous step the tick promises (it lists them alive:
        they answered it, and put their share first)."""
        return [j for j in tick.alive if j != self.id]

    def has_promised_shares(self, others: list[int], k: int) -> bool:
        """Whether the shares of step k-1 (seq k) from `others` are on the wire."""
        return not others or min(map(self.raw_share_seq.get, others, itertools.repeat(0, len(others)))) >= k

    def due(self, answered: int) -> int | None:
        """Lockstep: the control step k of the latest tick if it is newer than `answered`."""
        if self.tick is None or self.tick.step // self.per_control <= answered:
            return None
        return self.tick.step // self.per_control

    def ready(self, k: int) -> bool:
        """Lockstep: whether every share that tick k promises has arrived (module docstring)."""
        return self.has_promised_shares(self.peers_promised(self.tick), k)

    def missing(self, k: int) -> list[int]:
        """Lockstep: the robots whose promised shares of tick k have not arrived."""
        return [j for j in self.peers_promised(self.tick) if self.raw_share_seq.get(j, 0) < k]

    def answer_tick(self, tick: Sense, k: int) -> None:
        """Answer lockstep tick k: release what is due by it, compute, publish (seq k + 1)."""
        step = self.begin_tick(tick, k)
        self.end_step(step, self.controller.step(step.x, step.peers, step.now))

    def begin_tick(self, tick: Sense, k: int) -> StepInput:
        """`answer_tick` up to the controller: release what is due by tick k; its step's input."""
        self.release()
        if self.sense is None:  # the first sensing may itself be delayed by injected faults
            self.sense = tick
        return self.begin_step(k + 1)

    def brake_step(self, seq: int) -> None:
        """The world is silent (stalled or gone): command the hardest braking for the last
        sensed velocity instead of a QP on a stale state. A stalled world integrates nothing,
        so that velocity is still the true one when it resumes and applies this command."""
        assert self.sense is not None
        x = self.model.state_from(self.sense.p, self.sense.v, self.sense.x)
        u = self.model.brake(x[None, :], self.s.control_period_s)[0]
        self.last_u = u
        self.seq = seq
        self.braking_steps += 1
        cell = self.scope.cell if self.scope is not None else ()  # no share: the cell stays
        if self.scope is not None:
            self.scope.history[seq] = cell
        act = encode(Actuation(self.id, seq, self.world_time(), u, "braking", 0.0, (), self.leader_code(), cell,
                               self.s.command_lease_s))
        self.act_pub.put(act)
        self.last_act = (seq, act)
        self.sent["act"] += 1

    def stats(self) -> Stats:
        links: dict[str, dict[str, float]] = {}
        for channel, tracker in (("share", self.share_seq), ("sense", self.sense_seq)):
            inj = self.injector.stats[channel]
            delays = self.delays_ms[channel]
            held, held_corrupted = self.injector.held(channel)
            if self.board is not None and channel == "share":
                held += self.board.held(self.id)  # none of its shares is corrupted (agents/board.py)
            links[channel] = {
                "received": inj.received, "dropped_loss": inj.dropped_loss,
                "dropped_partition": inj.dropped_partition, "duplicated": inj.duplicated,
                "corrupted": inj.corrupted, "released": inj.released,
                "rejected": sum(v for k, v in self.rejects.counts.items() if k.startswith(channel + ":")),
                "stale": tracker.counts["stale"], "duplicate": tracker.counts["duplicate"],
                "gap_messages": tracker.counts["gap_messages"], "accepted": tracker.counts["accepted"],
                "delay_ms_sum": delays.total, "delay_ms_count": delays.count,
                "delay_ms_max": delays.max if delays.count else 0.0,
                "held": held, "held_corrupted": held_corrupted,
            }
        if self.scope is not None:
            links["share"].update(self.scope_counts)
        c = self.controller
        control = {"steps": self.seq, "not_solved": self.non_solved, "cap_exceeded_steps": c.cap_exceeded_steps,
                   "candidates_max": self.candidates_max, "rows_max": self.rows_max,
                   "detours": c.deadlock.detours if c.deadlock is not None else 0,
                   "braking_steps": self.braking_steps,
                   "resubscriptions": self.scope.resubscriptions if self.scope is not None else 0,
                   "reject_senders_omitted": self.rejects.omitted_senders(),
                   "promised_share_timeouts": self.promised_share_timeouts,
                   "periods_missed": self.periods_missed, "acts_resent": self.acts_resent}
        return Stats(self.id, dict(self.sent), links, control, self.rejects.as_dict(), self.rejects.senders())
