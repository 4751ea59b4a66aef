"""What the world sees of the formation topology (agents/topology.py): every actuation says
which leader (or root) its robot follows; the world logs each change as a switch, and
measures how long the live robots disagreed about it.

Disagreement is counted over world time between command applications: from the first
moment two live robots (not counted dead) report different leaders to the moment they agree
again. A switch that every survivor makes at the same tick (the lockstep alive list) shows
none; one that rests on silence can differ by a control period or more per robot.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hocbf_swarm.protocol.messages import Rejected
from hocbf_swarm.spec import Scenario


class TopologyMonitor:
    def __init__(self, scenario: Scenario) -> None:
        f = scenario.formation
        self.kind = "hierarchical" if f.topology == "hierarchical" else "leader_follower"
        self.configured = f.topology
        initial = f.initial_leader
        self.n = scenario.n_robots
        self.schedule = [s.at_s for s in f.switches]
        self.period_s = scenario.control_period_s
        self.belief = np.full(self.n, initial, dtype=np.int64)
        self.switches: list[dict[str, Any]] = []
        self.disagreement_s = 0.0
        self.disagreements = 0  # separate spells of disagreement
        self._since: float | None = None

    def label(self, code: int) -> str:
        return "distributed" if code < 0 else f"{self.kind}:{code}"

    def check(self, leader: int) -> None:
        """A reported leader must be -1 or a robot of the run (Rejected "unknown_robot")."""
        if not -1 <= leader < self.n:
            raise Rejected("unknown_robot", f"leader {leader} of {self.n} robots")

    def observe(self, t: float, robot: int, leader: int, dead: set[int] = frozenset()) -> None:
        if leader != self.belief[robot]:
            before = int(self.belief[robot])
            self.switches.append({"t_s": round(t, 6), "robot": robot, "from": self.label(before),
                                  "to": self.label(leader), "reason": self._reason(t, before, dead)})
            self.belief[robot] = leader

    def _reason(self, t: float, before: int, dead: set[int]) -> str:
        """Why, as the world can tell (each robot logs its own reason): a scheduled switch
        within two control periods, the old leader dead, or else silent to that robot only."""
        if any(abs(t - at) <= 2 * self.period_s for at in self.schedule):
            return "scheduled"
        if before in dead:
            return f"leader {before} dead"
        return f"leader {before} alive for the world (silent to this robot)"

    def settle(self, t: float, dead: set[int]) -> None:
        """After the commands of an instant are applied: do the live robots agree?"""
        live = [int(b) for i, b in enumerate(self.belief) if i not in dead]
        disagree = len(set(live)) > 1
        if disagree and self._since is None:
            self._since = t
            self.disagreements += 1
        elif not disagree and self._since is not None:
            self.disagreement_s += t - self._since
            self._since = None

    def summary(self, t: float, dead: set[int]) -> dict[str, Any]:
        ongoing = 0.0 if self._since is None else t - self._since
        return {
            "topology": self.configured,
            "topology_switches": self.switches,
            "topology_disagreement_s": round(self.disagreement_s + ongoing, 6),
            "topology_disagreements": self.disagreements,
            "topology_final": {str(i): self.label(int(b)) for i, b in enumerate(self.belief) if i not in dead},
        }
