"""Formation topologies of thesis §2.4 as one robot sees them: the switching signal sigma(t).

    distributed      every robot holds its offsets to its formation-graph neighbours (ch. 4)
    leader_follower  followers hold p_i - p_L = delta_iL(t) to the leader L; L tracks the goal
    hierarchical     robot i holds p_i - p_j = delta_ij(t) to its supervisor j = parents[i];
                     the root tracks the goal
    switched         starts leader_follower; the active structure then changes by the rules
                     of [formation]: the scheduled `switches`, and on leader failure

A follower's reference (leader or supervisor) is known only from what arrives over the
network (its shares, with the scenario's faults), and its nominal input is the tracking law

    u_nom = u_hat_j + delta''_ij - kp (p_i - p_j - delta_ij) - kv (v_i - v_j - delta'_ij)

(the thesis's p_i' = v_L + v_i of the leader-follower topology, one derivative up for the
double integrator), which then goes through the same safety QP (3.42).

Failure (switched only; the other topologies keep their structure, which is the point the
thesis makes about a single point of failure). Robot j is failed, for robot i, when

- the lockstep tick's `alive` list leaves it out: the world has stopped hearing it (its
  process exited or is held; world/clock.py), the same fact for every robot at the same tick;
- or its Zenoh liveliness token, seen before, is gone (realtime): its session closed;
- or robot i has not heard j's share for `network.neighbour_timeout` (after that long into
  the run): a signal that a partition or a burst of loss can fake.

A failed robot stays failed (no flapping). When the leader fails, every survivor computes
the successor alone: the first id of `succession` (default: every robot in id order) that it
does not hold failed, itself counting as alive; or, with `on_leader_failure = "distributed"`,
the formation falls back to the distributed law on the graph among the survivors. Robots
that see the failure differently (loss on one link only) disagree; the world reports it
(`topology_disagreement_s` in summary.json).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]
TOPOLOGIES = ("distributed", "leader_follower", "hierarchical", "switched")
FAILURE_RULES = ("succession", "distributed")
NO_LEADER = -1  # what an actuation reports under the distributed topology


@dataclass(frozen=True)
class Switch:
    """One change of sigma(t) as robot `robot` saw it."""

    t_s: float
    robot: int
    before: str
    after: str
    reason: str

    def as_dict(self) -> dict:
        return {"t_s": round(self.t_s, 6), "robot": self.robot, "from": self.before, "to": self.after,
                "reason": self.reason}


def label(kind: str, leader: int | None) -> str:
    """`leader_follower:2`, `hierarchical:0`, `distributed`."""
    return kind if leader is None or kind == "distributed" else f"{kind}:{leader}"


@dataclass
class TopologyView:
    """sigma(t) at robot `robot`: the active structure, whom it tracks, and its switches."""

    formation: object  # swarm.scenario.Formation
    robot: int
    n: int
    neighbour_timeout_s: float
    kind: str = ""
    leader: int | None = None
    failed: set[int] = field(default_factory=set)
    switches: list[Switch] = field(default_factory=list)
    _next_scheduled: int = 0

    def __post_init__(self) -> None:
        f = self.formation
        self.kind = "leader_follower" if f.topology == "switched" else f.topology
        if self.kind in ("hierarchical", "leader_follower"):
            self.leader = f.initial_leader
        self.schedule = sorted(f.switches, key=lambda s: s.at_s)

    @property
    def switching(self) -> bool:
        return self.formation.topology == "switched"

    @property
    def leader_code(self) -> int:
        """What this robot's actuation reports: the leader (root) it follows, or NO_LEADER."""
        return NO_LEADER if self.kind == "distributed" or self.leader is None else int(self.leader)

    def reference(self) -> int | None:
        """The robot this one tracks (its leader or supervisor), None if it tracks the goal
        itself (it leads) or the topology is distributed."""
        if self.kind == "leader_follower":
            return None if self.leader == self.robot else self.leader
        if self.kind == "hierarchical":
            parent = int(self.formation.parents[self.robot])
            return None if parent < 0 else parent
        return None

    def update(self, now_s: float, heard_at: dict[int, float], alive: tuple[int, ...] | None,
               gone: set[int] = frozenset()) -> list[Switch]:
        """Take in what robot i knows at now_s: when it last heard each robot's state
        (`heard_at`), the tick's alive list (lockstep; None in realtime), and the robots whose
        liveliness token went (realtime). Returns the switches made now."""
        made: list[Switch] = []
        if not self.switching:
            return made
        for j in range(self.n):
            if j == self.robot or j in self.failed:
                continue
            left = alive is not None and len(alive) > 0 and j not in alive
            silent = now_s > self.neighbour_timeout_s and now_s - heard_at.get(j, 0.0) > self.neighbour_timeout_s
            if left or j in gone or silent:
                self.failed.add(j)
                self._failure_reason = ("left the alive list" if left else "liveliness token gone" if j in gone
                                        else "silent")
        while self._next_scheduled < len(self.schedule) and self.schedule[self._next_scheduled].at_s <= now_s + 1e-9:
            s = self.schedule[self._next_scheduled]
            self._next_scheduled += 1
            leader = s.leader if s.leader is not None else self.leader
            made += self._switch(now_s, s.topology, leader, f"scheduled at {s.at_s:g} s")
        if self.kind == "leader_follower" and self.leader in self.failed:
            reason = f"leader {self.leader} {getattr(self, '_failure_reason', 'failed')}"
            if self.formation.on_leader_failure == "distributed":
                made += self._switch(now_s, "distributed", None, reason)
            else:
                made += self._switch(now_s, "leader_follower", self.successor(), reason)
        return made

    def successor(self) -> int:
        """The first robot of the succession list this one does not hold failed."""
        order = list(self.formation.succession) or list(range(self.n))
        for j in order:
            if j not in self.failed:
                return int(j)
        return self.robot  # everyone else has failed: it leads itself

    def _switch(self, now_s: float, kind: str, leader: int | None, reason: str) -> list[Switch]:
        before = label(self.kind, self.leader)
        after = label(kind, leader)
        self.kind, self.leader = kind, leader
        if after == before:
            return []
        switch = Switch(now_s, self.robot, before, after, reason)
        self.switches.append(switch)
        return [switch]


def tracking_input(p: Array, v: Array, p_ref: Array, v_ref: Array, u_ref: Array, delta: Array, delta_dot: Array,
                   delta_ddot: Array, kp: float, kv: float) -> Array:
    """u_nom of a follower holding p - p_ref = delta(t) (module docstring)."""
    return u_ref + delta_ddot - kp * (p - p_ref - delta) - kv * (v - v_ref - delta_dot)


def braked_disc(p0: Array, v0: Array, silent_for_s: float, u_max: float) -> tuple[Array, float]:
    """Where a robot the world brakes can ever be: (centre, radius).

    Its last known state (p0, v0) is `silent_for_s` old when the world's braking is certain
    to have begun (the age of the state when it was known dead, plus its last command's lease,
    Scenario.command_lease_s). Until then it may have accelerated at up to u_max: it is within
    u_max tau^2 / 2 of p0 + v0 s at every s <= tau, at speed <= |v0| + u_max tau; the world then
    brakes it at u_max along -v (models/double_integrator.brake_command) over at most
    (|v0| + u_max tau)^2 / (2 u_max). So every position from now on lies within
        r = u_max tau^2 / 2 + max(|v0| tau, (|v0| + u_max tau)^2 / (2 u_max))
    of c = p0 + v0 tau: a fixed disc, not a reachable set that grows with the silence."""
    tau = max(0.0, float(silent_for_s))
    speed = float(np.sqrt(v0 @ v0))
    centre = p0 + v0 * tau
    radius = 0.5 * u_max * tau**2 + max(speed * tau, (speed + u_max * tau) ** 2 / (2.0 * u_max))
    return centre, radius
