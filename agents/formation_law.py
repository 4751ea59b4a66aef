"""The nominal law of a robot in a formation (thesis ch. 4): what its safety output should do.

- Relative degree 2 (the double integrator, the dynamic unicycle), the distributed topology:
  the minimiser of (4.19) made to depend on u_i (`distributed`); the other topologies of
  §2.4 (agents/topology.py): a leader or root tracks its slot at the goal, a follower the
  tracking law towards its reference's shared state (`from_topology`).
- Relative degree 1 (kinematic robots): the first-order law y' = y*' - k_p (p - y*) towards
  its slot y* = g + Gamma(t) c_i(t), with the slot's velocity (`slot_tracking`).

Goals and slots are judged on the centre p (the world checks centres): an output's law runs on
the centre's error, y - (target + y - p).
"""

from __future__ import annotations

import logging

import numpy as np

from hocbf_swarm.agents.estimators import PeerState
from hocbf_swarm.agents.neighbours import NeighbourBook
from hocbf_swarm.agents.nominal import pd_nominal
from hocbf_swarm.agents.topology import TopologyView, tracking_input
from hocbf_swarm.geometry.formation import desired_offsets, formation_slots, obstacle_scale
from hocbf_swarm.geometry.obstacles import ObstacleArrays
from hocbf_swarm.models.base import Array
from hocbf_swarm.spec import Formation, Scenario

log = logging.getLogger("agent")
SLOT_VELOCITY_DT_S = 1e-3  # the slot's velocity (relative degree 1) by a central difference of this step
OFFSET_DERIVATIVE_DT_S = 0.05  # the offsets' derivatives (topologies), by central differences


class FormationLaw:
    """Robot `robot_id`'s formation nominal (module docstring)."""

    def __init__(self, scenario: Scenario, robot_id: int, book: NeighbourBook, obstacles: ObstacleArrays) -> None:
        f = scenario.formation
        assert f is not None
        self.formation: Formation = f
        self.id, self.dim = robot_id, scenario.dim
        self.kp, self.kv = scenario.control.kp, scenario.control.kv
        self.book = book
        self.obstacles = obstacles
        # Formation edges at robot i, as (neighbour j, edge index, sign of delta_ij).
        self.edges = [(b if a == robot_id else a, k, 1.0 if a == robot_id else -1.0)
                      for k, (a, b) in enumerate(f.edge_list()) if robot_id in (a, b)]
        self.centre_goal = np.asarray(f.centre_goal, dtype=float)
        # sigma(t) as this robot sees it (agents/topology.py); None: the distributed law alone.
        self.topology = (TopologyView(f, robot_id, scenario.n_robots, scenario.network.neighbour_timeout)
                         if f.topology != "distributed" else None)
        self.last_scale: float | None = None

    # -- relative degree 2 ------------------------------------------------------------------
    def from_topology(self, p: Array, v: Array, peers: list[PeerState], now_s: float) -> Array:
        """The nominal of the active topology (agents/topology.py): the distributed (4.19)
        target among the robots not failed, the goal for a leader or root, the tracking law
        towards its reference's shared state for a follower."""
        topo = self.topology
        if topo is None:
            return self.distributed(p, v, peers, now_s)
        for switch in topo.update(now_s, {q.id: q.stamp_s for q in peers}, self.book.alive, set(self.book.gone)):
            log.info("robot %d t=%.3f: topology %s -> %s (%s)", self.id, switch.t_s, switch.before, switch.after,
                     switch.reason)
        if topo.kind == "distributed":
            return self.distributed(p, v, [q for q in peers if q.id not in topo.failed], now_s)
        ref = topo.reference()
        slots = formation_slots(self.formation, now_s, self.dim)
        if ref is None:  # it leads: its own slot at the goal
            return pd_nominal(p, v, self.centre_goal + slots[self.id], self.kp, self.kv)
        peer = next((q for q in peers if q.id == ref), None)
        if peer is None:  # not heard yet: hold still
            return -self.kv * v
        e = self.book.estimate(peer, now_s, p, placed=False)  # where it most likely is, to track it
        h = OFFSET_DERIVATIVE_DT_S  # Gamma(t), beta(t) are smooth
        before, after = formation_slots(self.formation, now_s - h, self.dim), formation_slots(self.formation,
                                                                                              now_s + h, self.dim)
        delta = slots[self.id] - slots[ref]
        delta_dot = ((after[self.id] - after[ref]) - (before[self.id] - before[ref])) / (2 * h)
        delta_ddot = ((after[self.id] - after[ref]) - 2 * delta + (before[self.id] - before[ref])) / h**2
        return tracking_input(p, v, e.p, e.v, e.u_hat, delta, delta_dot, delta_ddot, self.kp, self.kv)

    def distributed(self, p: Array, v: Array, peers: list[PeerState], now_s: float) -> Array:
        """The input that minimises (4.19) made to depend on u_i.

        u_des is the PD (3.43) towards robot i's slot at the centre goal, g + Gamma(t) c_i(t).
        The formation term lambda sum_j ||p_i - p_j - delta_ij||^2 is evaluated on the
        positions predicted over the horizon tau, p + v tau + u tau^2 / 2 (j's with its last
        input), so it is a quadratic in u_i; an edge whose error exceeds epsilon (4.20) gets
        `relaxed_weight` instead of lambda (the soft form of the tolerance). Both terms are
        isotropic quadratics, so their minimiser u* has a closed form, and the safety QP (3.42)
        is solved with u_nom = u*: min ||u - u*||^2 has the same minimiser over any set.
        """
        f = self.formation
        known = {q.id: q for q in peers}
        scale = None
        if f.deformation.kind == "obstacles":
            scale = self.obstacle_scale(p, v, known)
        self.last_scale = scale
        slot = formation_slots(f, now_s, self.dim, scale)[self.id]
        u_des = pd_nominal(p, v, self.centre_goal + slot, self.kp, self.kv)
        tau = f.horizon_s
        c = 0.5 * tau**2
        delta_now = desired_offsets(f, now_s, self.dim, scale)
        delta_ahead = desired_offsets(f, now_s + tau, self.dim, scale)
        pull = np.zeros(self.dim)
        total = 0.0
        for j, k, sign in self.edges:
            q = known.get(j)
            if q is None:
                continue
            error_now = p - q.p - sign * delta_now[k]
            weight = f.weight if np.linalg.norm(error_now) <= f.tolerance else f.relaxed_weight
            a = (p + v * tau) - (q.p + q.v * tau + 0.5 * q.u * tau**2) - sign * delta_ahead[k]
            pull += weight * a
            total += weight
        return (u_des - 2.0 * c * pull) / (1.0 + 2.0 * c**2 * total)

    def obstacle_scale(self, p: Array, v: Array, known: dict[int, PeerState]) -> float:
        """The obstacle-driven scale, from the formation centre as this robot knows it (the
        mean of itself and every robot it has heard of; all of them on a complete graph)."""
        heard = [known[j] for j in sorted(known)]  # a fixed order: sums in floating point depend on it
        ps = [p] + [q.p for q in heard]
        vs = [v] + [q.v for q in heard]
        return obstacle_scale(np.mean(ps, axis=0), np.mean(vs, axis=0), self.obstacles, self.formation)

    # -- relative degree 1 ------------------------------------------------------------------
    def slot(self, now_s: float) -> tuple[Array, Array]:
        """Where robot i's slot is now, and how fast it moves."""
        def at(t: float) -> Array:
            return self.centre_goal + formation_slots(self.formation, t, self.dim)[self.id]
        h = SLOT_VELOCITY_DT_S
        before = max(0.0, now_s - h)
        return at(now_s), (at(now_s + h) - at(before)) / (now_s + h - before)
