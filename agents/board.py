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
        # Shares in the order they came, in batches: each batch is what arrived between two
        # pumps, as [sample, the robot its key names, the clock it was admitted at, admission's
        # outcome (sender and share, or the refusal), the peer state it makes].
        self._batches: list[list[tuple]] = []
        self._first = 0  # the number of the batch _batches[0]
        self._taken: dict[int, int] = {}  # robot -> batches it has taken
        self._held: dict[int, list[tuple]] = {}  # robot -> (due, arrival, sender, share, peer), not yet due
        self._arrivals: dict[int, int] = {}  # robot -> shares it has taken in (ties of due time)
        self._links: dict[int, dict[int, object]] = {}  # robot -> sender -> its injector's link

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
        id aside: its own shares never reach it), so it is asked once per share and clock, for
        every receiver at that clock; a refusal is counted by each, as each counted it."""
        if self._arrived:
            self._batches.append([[sample, keys.id_from_key(sample.key), None, None, None]
                                  for sample in self._arrived])
            self._arrived.clear()
        me = node.id
        batches = self._batches[self._taken[me] - self._first:]
        if not batches:
            return
        self._taken[me] = self._first + len(self._batches)
        self._trim()
        clock = node.seq_clock_s()  # lockstep: the tick's time
        admit, reject, raw = node.intake.admit, node.rejects.reject, node.raw_share_seq
        injector = node.injector
        stats = injector.stats["share"]
        links = self._links.setdefault(me, {})
        held = self._held[me]
        arrivals = self._arrivals[me]
        received = zero_delays = lost = 0  # the injector's counts, added once (below)
        try:
            for batch in batches:
                for item in batch:
                    sample, key_id, at_clock, outcome, peer = item
                    if key_id == me:  # its own: a robot's subscription is to the others' (remote only)
                        continue
                    if at_clock != clock:
                        try:
                            outcome = admit(sample.key, sample.data, me, clock)
                        except Rejected as err:
                            outcome = err
                        item[2], item[3] = clock, outcome
                    if isinstance(outcome, Rejected):
                        reject("share", sample.key, outcome)
                        continue
                    sender, msg = outcome
                    if peer is None:
                        peer = item[4] = peer_of_share(sender, msg)
                    if msg.seq > raw.get(sender, -1):
                        raw[sender] = msg.seq
                    received += 1
                    link = links.get(sender)
                    if link is None:
                        link = links[sender] = injector.link("share", sender)
                    arrivals += 1
                    if link.clean:
                        zero_delays += 1
                        held.append((msg.t_sent, arrivals, sender, msg, peer))
                        continue
                    if link.lost():
                        lost += 1
                        continue
                    delay = link.delay()
                    stats.delays.add(delay)
                    held.append((msg.t_sent + delay, arrivals, sender, msg, peer))
        finally:
            stats.received += received
            stats.zero_delays += zero_delays
            stats.dropped_loss += lost
            self._arrivals[me] = arrivals

    def release(self, node: RobotNode, now: float) -> None:
        """The shares the node holds that are due strictly before `now` (lockstep: never one
        sent at this very tick), in the injector's order (due time, then arrival), applied."""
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
        apply_share = node._apply_share
        for _, _, sender, msg, peer in due:
            apply_share(sender, msg, now, peer)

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
