"""In process, every hosted robot takes in a tick's shares from one board (`time.transport = "inproc"`).

Over Zenoh each robot node has its own share subscription, and each share it hears goes through
its fault injector (agents/node.py). The share is admitted by the intake, its link's fate is
drawn, and it is held until due: strictly before the tick it was sent in. Then it is applied:
the sequence, the delay statistics, the peer's state. With all N robots in one process that is
N - 1 trips per share through five layers of calls, with a queue entry, a heap push and a pop
each. At 20 robots it was a third of a lockstep run's time.

The board subscribes once to every share. A node's pump takes from it the shares that came since
its last pump. It does the same steps in one loop, on the node's own objects: its intake, its
links' generators (the same draws in the same order), its injector's statistics, its sequence
tracker, its delay tally and its peers. The shares are released in the injector's order, by due
time and then arrival, and applied by the node's own `_apply_share`. So after every pump the node
is in the state that the per-node path leaves (tests/test_board.py compares the two field by
field, and the trajectories by hash), and nothing else in the node changes.

The board serves the runs it can reproduce exactly (`ShareBoard.serves`):
- share links with nothing but loss and delay (any loss model, jitter, reordering);
- no duplication and no corruption, which draw copies and flip bytes of their own;
- no partition on the share channel;
- no scoped shares, and neighbour states that are shared, not sensed.
Other runs keep the per-node path.
"""

from __future__ import annotations

from collections import deque
from typing import TYPE_CHECKING

from hocbf_swarm.agents.estimators import peer_of_share
from hocbf_swarm.agents.share_fates import ShareFates
from hocbf_swarm.models.rules import share_grid
from hocbf_swarm.protocol import keys
from hocbf_swarm.protocol.faults import SAME_INSTANT_S, network_model
from hocbf_swarm.protocol.messages import Rejected
from hocbf_swarm.spec import Scenario

if TYPE_CHECKING:
    from hocbf_swarm.agents.node import RobotNode
    from hocbf_swarm.protocol.inproc import InprocSession


class ShareBoard:
    """Every share of an in-process run, taken in by each node at its pump (module docstring)."""

    def __init__(self, session: InprocSession, run_id: str, capacity: int) -> None:
        """`session`: the board's own session on the bus. It hears every robot's share key;
        `capacity` bounds what waits between two pumps, as each node's ring did."""
        self._arrived: deque = session.subscribe_inproc(keys.channel_wildcard(run_id, "share"), capacity, False)
        # Shares in the order they came, in batches: each batch is what arrived between two pumps.
        self._batches: list[_Batch] = []
        self._first = 0  # the number of the batch _batches[0]
        self._taken: dict[int, int] = {}  # robot -> batches it has taken
        self._held: dict[int, list[tuple]] = {}  # robot -> (due, arrival, sender, share, peer), not yet due
        self._arrivals: dict[int, int] = {}  # robot -> shares it has taken in (ties of due time)
        self._fates: dict[int, ShareFates] = {}  # robot -> its share links (agents/share_fates.py)

    @staticmethod
    def serves(scenario: Scenario) -> bool:
        """Whether the board reproduces the per-node path exactly for this run (module docstring)."""
        if scenario.time.mode != "lockstep" or share_grid(scenario) is not None:
            return False
        if scenario.network.neighbour_states == "sensed":
            return False
        model = network_model(scenario.network, scenario.seed)
        if any("share" in p.channels for p in model.partitions):
            return False
        return all(rule.faults.duplicate == 0 and rule.faults.corrupt == 0
                   for rule in model.rules if "share" in rule.channels)

    def join(self, node: RobotNode) -> None:
        """Node `node` takes in shares from now on."""
        self._taken[node.id] = self._first + len(self._batches)
        self._held[node.id] = []
        self._arrivals[node.id] = 0

    def leave(self, robot: int) -> None:
        """Robot `robot` takes in no more (a process fault took it out of the run)."""
        self._taken.pop(robot, None)
        self._trim()

    def held(self, robot: int) -> int:
        """Shares robot `robot` holds, not yet due (its injector's `held("share")`: none corrupted)."""
        return len(self._held.get(robot, ()))

    def take(self, node: RobotNode) -> None:
        """The node's `_take_shares`: what came since its last pump, each share admitted by its
        intake and through its link's fate (`FaultInjector.receive`, for a link without
        duplication or corruption), into its held list.

        What admission says of a share depends on the receiver only through its clock (its own
        id aside: its own shares never reach it), so it is asked once per batch and clock, for
        every receiver at that clock; a refusal is counted by each, as each counted it. A
        receiver whose links from every sender of a batch are clean takes the batch in a few
        list operations: each share is due when it was sent, in arrival order. Links that draw
        only uniforms draw them in blocks (agents/share_fates.py)."""
        if self._arrived:
            self._batches.append(_Batch([(keys.id_from_key(sample.key), sample) for sample in self._arrived]))
            self._arrived.clear()
        me = node.id
        batches = self._batches[self._taken[me] - self._first:]
        if not batches:
            return
        self._taken[me] = self._first + len(self._batches)
        self._trim()
        clock = node.seq_clock_s()  # lockstep: the tick's time
        reject, raw = node.rejects.reject, node.raw_share_seq
        stats = node.injector.stats["share"]
        fates = self._fates.get(me)
        if fates is None:
            fates = self._fates[me] = ShareFates(node.injector, node.n)
        clean, lost_to, delay_of = fates.clean, fates.lost, fates.delay
        held = self._held[me]
        arrivals = self._arrivals[me]
        received = zero_delays = lost = 0  # the injector's counts, added once (below)
        try:
            for batch in batches:
                if batch.clock != clock:
                    batch.admit(node.intake.admit, clock)
                for key_id, key, err in batch.refused:
                    if key_id != me:  # its own: a robot's subscription is to the others' (remote only)
                        reject("share", key, err)
                rows = batch.rows
                if not rows:
                    continue
                if not batch.senders - {me} <= fates.links.keys():  # made in arrival order, as the injector does
                    for sender, _, _ in rows:
                        if sender != me:
                            fates.link(sender)
                get = raw.get
                for sender, seq in batch.max_seq.items():
                    if sender != me and seq > get(sender, -1):
                        raw[sender] = seq
                if batch.senders - {me} <= clean:
                    if me in batch.senders:
                        rows = [row for row in rows if row[0] != me]
                    held += [(msg.t_sent, arrivals + k, sender, msg, peer)
                             for k, (sender, msg, peer) in enumerate(rows, 1)]  # each due when it was sent
                    count = len(rows)
                    arrivals += count
                    received += count
                    zero_delays += count
                    continue
                kept = []
                for sender, msg, peer in rows:
                    if sender == me:
                        continue
                    received += 1
                    arrivals += 1
                    if sender in clean:
                        zero_delays += 1
                        held.append((msg.t_sent, arrivals, sender, msg, peer))
                        continue
                    if lost_to(sender):
                        lost += 1
                        continue
                    delay = delay_of(sender)
                    kept.append(delay)
                    held.append((msg.t_sent + delay, arrivals, sender, msg, peer))
                if kept:
                    stats.delays.add_all(kept)
        finally:
            stats.received += received
            stats.zero_delays += zero_delays
            stats.dropped_loss += lost
            self._arrivals[me] = arrivals

    def draws_taken(self, robot: int, sender: int) -> int:
        """The uniforms robot `robot`'s link from `sender` has taken from its blocks (its
        generator has drawn up to a block more: agents/share_fates.py)."""
        fates = self._fates.get(robot)
        return 0 if fates is None else fates.taken[sender]

    def release(self, node: RobotNode, now: float) -> None:
        """The shares the node holds that are due strictly before `now` (lockstep: never one
        sent at this very tick), in the injector's order (due time, then arrival), applied: what
        `RobotNode._apply_share` does for a node without scoped shares or sensed states (the
        board serves no other), in one loop."""
        held = self._held[node.id]
        if not held:
            return
        until = now - SAME_INSTANT_S
        due = [entry for entry in held if entry[0] <= until]
        if not due:
            return
        self._held[node.id] = [entry for entry in held if entry[0] > until] if len(due) < len(held) else []
        due.sort()  # (due, arrival): arrivals are unique, so nothing further is compared
        node.injector.stats["share"].released += len(due)
        tracker, tally, peers = node.share_seq, node.delays_ms["share"], node.peers
        last, counts, gaps = tracker.last, tracker.counts, tracker.count_gaps
        count, total, top = tally.count, tally.total, tally.max
        accepted = 0  # added to counts before any other count (the tracker's order of keys)
        try:
            for _, _, sender, msg, peer in due:
                seq = msg.seq
                prev = last.get(sender)
                if prev is not None:
                    if seq <= prev or (gaps and seq > prev + 1):
                        if accepted:
                            counts["accepted"] += accepted
                            accepted = 0
                        if seq <= prev:  # SequenceTracker.accept's
                            counts["duplicate" if seq == prev else "stale"] += 1
                            continue
                        counts["gap_messages"] += seq - prev - 1
                last[sender] = seq
                accepted += 1
                delay_ms = (now - msg.t_sent) * 1e3  # Tally.add's
                count += 1
                total += delay_ms
                if delay_ms > top:
                    top = delay_ms
                peers[sender] = peer
        finally:
            if accepted:
                counts["accepted"] += accepted
            tally.count, tally.total, tally.max = count, total, top

    def _trim(self) -> None:
        """Forget the batches every node still in the run has taken."""
        if not self._taken:
            self._first += len(self._batches)
            self._batches = []
            return
        done = min(self._taken.values()) - self._first
        if done > 0:
            del self._batches[:done]
            self._first += done


class _Batch:
    """The shares that arrived between two pumps, and what admission said of them at one clock:
    the admitted as (sender, share, its peer state), the refused as (the robot the key names,
    the key, the refusal), each in arrival order."""

    __slots__ = ("samples", "clock", "rows", "refused", "senders", "max_seq")

    def __init__(self, samples: list[tuple]) -> None:
        self.samples = samples  # (the robot its key names, the sample)
        self.clock: float | None = None
        self.rows: list[tuple] = []
        self.refused: list[tuple] = []
        self.senders: set[int] = set()
        self.max_seq: dict[int, int] = {}  # sender -> its newest seq here, in order of first arrival

    def admit(self, admit, clock: float) -> None:
        """Admission at `clock` by the process's intake (protocol/intake.py), for any receiver
        but the sender itself: a robot's own shares never reach it, so none asks about them."""
        peers = {id(row[1]): row[2] for row in self.rows}  # a share's peer state, made once
        self.clock, self.rows, self.refused = clock, [], []
        for key_id, sample in self.samples:
            try:
                sender, msg = admit(sample.key, sample.data, -1, clock)
            except Rejected as err:
                self.refused.append((key_id, sample.key, err))
                continue
            peer = peers.get(id(msg))
            self.rows.append((sender, msg, peer if peer is not None else peer_of_share(sender, msg)))
        self.senders = {row[0] for row in self.rows}
        self.max_seq = {}
        for sender, msg, _ in self.rows:
            if msg.seq > self.max_seq.get(sender, -1):
                self.max_seq[sender] = msg.seq
