"""One robot's control law, pure: state and neighbour knowledge in, input out (3.42).

    u_i = argmin ||u - u_nom||^2  s.t. walls and obstacles (3.40), neighbours (3.41),
                                        the input polytope;   u_nom from (3.43).

If the QP is infeasible or fails, the robot applies the scenario's `control.fallback` and
says so in `ControlOutput.status` (and `fallback`): "relaxed", the least-violation input of
`qp.RelaxedQP` (braking if even that fails), or "brake", `qp.braking_input`. It never
falls back to the nominal input.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from agents import hocbf
from agents.estimators import Estimator, NeighbourEstimate, PeerState, make_estimator, silent_neighbour
from agents.formation import desired_offsets, formation_slots, obstacle_scale
from agents.geometry import ObstacleArrays
from agents.nominal import keep_right_bias, pd_nominal
from agents.qp import QPStatus, RelaxedQP, SafetyQP, braking_input

Array = npt.NDArray[np.float64]
STATIC_ROW_WEIGHT = 100.0  # relaxed fallback: a wall or obstacle row outweighs a neighbour's


@dataclass(frozen=True)
class NeighbourAssumption:
    """What robot i assumed of neighbour j in (3.41), reported to the world."""

    id: int
    u_hat: Array
    age_s: float  # now - the stamp of the message the estimate came from


@dataclass(frozen=True)
class ControlOutput:
    u: Array
    u_nom: Array
    status: QPStatus
    solve_time_s: float
    neighbours: tuple[NeighbourAssumption, ...]
    fallback: str | None = None  # None when the QP was solved; else "relaxed" or "brake"


class RobotController:
    """Robot `robot_id` of a scenario: builds the HOCBF rows and solves its QP each step."""

    def __init__(self, scenario, robot_id: int, estimator: Estimator | None = None) -> None:
        if not 0 <= robot_id < scenario.n_robots:
            raise ValueError(f"robot_id must be in [0, {scenario.n_robots}). Got: {robot_id}")
        self.id = robot_id
        self.dim = scenario.dim
        robots, control = scenario.robots, scenario.control
        self.goal = np.asarray(robots.goal[robot_id], dtype=float)
        # The robots keep a margin beyond what the world certifies: the HOCBF guarantee is for
        # continuous time, while inputs are held for a control period and states are stale.
        self.d_safe = robots.d_safe + control.margin
        self.r_safe = robots.r_safe + control.margin
        self.u_max = robots.u_max
        self.sensing_radius = robots.sensing_radius
        self.gamma, self.kp, self.kv = control.gamma, control.kp, control.kv
        self.dt_s = 1.0 / control.rate_hz
        self.inter_robot = control.inter_robot
        self.max_neighbours = min(control.max_neighbours, scenario.n_robots - 1)
        self.obstacles = ObstacleArrays.from_obstacles(scenario.obstacles, self.dim)
        self.walls = scenario.workspace.walls
        self.lower = np.asarray(scenario.workspace.lower, dtype=float)
        self.upper = np.asarray(scenario.workspace.upper, dtype=float)
        n_static = len(self.obstacles) + (2 * self.dim if self.walls else 0)
        self.qp = SafetyQP(
            self.dim,
            max(1, n_static + self.max_neighbours),
            self.u_max,
            control.polygon_sides,
        )
        self.estimator = estimator or make_estimator(scenario.estimator)
        self.neighbour_timeout_s = scenario.network.neighbour_timeout
        self.formation = scenario.formation
        if self.formation is not None:
            # Formation edges at robot i, as (neighbour j, edge index, sign of delta_ij).
            self.formation_edges = [(b if a == robot_id else a, k, 1.0 if a == robot_id else -1.0)
                                    for k, (a, b) in enumerate(self.formation.edge_list()) if robot_id in (a, b)]
            self.centre_goal = np.asarray(self.formation.centre_goal, dtype=float)
        self.keep_right_gain = control.keep_right_gain
        self.keep_right_radius = control.keep_right_radius
        self.fallback = control.fallback
        self.relaxed = (RelaxedQP(self.dim, self.qp.max_rows, self.qp.normals, self.qp.polytope_offset)
                        if self.fallback == "relaxed" else None)

    def static_rows(self, p: Array, v: Array) -> hocbf.Rows:
        """Rows for walls, boxes and circles (3.40); they depend on robot i alone."""
        parts = []
        if self.walls:
            parts.append(hocbf.wall_barrier(p, v, self.lower, self.upper, self.r_safe))
        o = self.obstacles
        if len(o.box_lower):
            parts.append(hocbf.box_barrier(p, v, o.box_lower, o.box_upper, self.r_safe))
        if len(o.circle_centre):
            parts.append(hocbf.circle_barrier(p, v, o.circle_centre, o.circle_radius, self.r_safe))
        if not parts:
            return hocbf.Rows(np.zeros((0, self.dim)), np.zeros(0))
        rows = [hocbf.hocbf_rows(b, self.gamma) for b in parts]
        return hocbf.Rows(np.concatenate([r.A for r in rows]), np.concatenate([r.b for r in rows]))

    def neighbours(self, p: Array, peers: list[PeerState]) -> list[PeerState]:
        """Robots within the sensing radius R, the closest `max_neighbours` of them, nearest
        first and equidistant ones by id: the QP's rows must not depend on the order in which
        messages happened to arrive (symmetric layouts tie exactly, and a different row order
        changes the solution in its last bits, which lockstep's bit-identity would expose)."""
        if not peers or not self.inter_robot or self.max_neighbours == 0:
            return []
        rel = np.array([peer.p for peer in peers]) - p
        dist = np.sqrt(np.einsum("kd,kd->k", rel, rel))
        ids = np.array([peer.id for peer in peers])
        order = [k for k in np.lexsort((ids, dist)) if dist[k] <= self.sensing_radius]
        return [peers[k] for k in order[: self.max_neighbours]]

    def formation_target(self, p: Array, v: Array, peers: list[PeerState], now_s: float) -> Array:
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
        for j, k, sign in self.formation_edges:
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

    def estimate(self, peer: PeerState, now_s: float, p: Array) -> NeighbourEstimate:
        """The estimator's view of a neighbour, or its reachable set if it has gone silent."""
        if now_s - peer.stamp_s > self.neighbour_timeout_s:
            return silent_neighbour(peer, now_s, p, self.u_max)
        return self.estimator.estimate(peer, now_s, p, self.u_max)

    def step(self, p: Array, v: Array, peers: list[PeerState], now_s: float) -> ControlOutput:
        p = np.asarray(p, dtype=float)
        v = np.asarray(v, dtype=float)
        if self.formation is not None:
            u_nom = self.formation_target(p, v, peers, now_s)
        else:
            u_nom = pd_nominal(p, v, self.goal, self.kp, self.kv)
        static = self.static_rows(p, v)
        near = self.neighbours(p, peers)
        estimates = [self.estimate(q, now_s, p) for q in near]
        p_near = np.array([e.p for e in estimates])
        if near and self.keep_right_gain > 0:
            u_nom = u_nom + keep_right_bias(p, p_near, self.goal, self.keep_right_gain, self.keep_right_radius,
                                            self.d_safe)
        assumptions = tuple(
            NeighbourAssumption(q.id, np.asarray(e.u_hat, dtype=float), now_s - q.input_stamp_s)
            for q, e in zip(near, estimates)
        )
        if near:
            pair = hocbf.pair_rows(
                p, v,
                p_near, np.array([e.v for e in estimates]),
                np.array([e.u_hat for e in estimates]),
                self.d_safe + np.array([e.margin_m for e in estimates]), self.gamma,
                share=np.array([e.share for e in estimates]),
            )
            A = np.concatenate([static.A, pair.A])
            b = np.concatenate([static.b, pair.b])
        else:
            A, b = static
        result = self.qp.solve(u_nom, A, b)
        if result.status is QPStatus.SOLVED:
            return ControlOutput(result.u, u_nom, result.status, result.solve_time_s, assumptions)
        weights = np.ones(len(b))
        weights[: len(static.b)] = STATIC_ROW_WEIGHT
        u = self.relaxed.solve(u_nom, result.A_n, result.b_n, weights) if self.relaxed else None
        fallback = "relaxed"
        if u is None:
            u = braking_input(v, self.u_max, self.dt_s, shrink=self.qp.polytope_offset / self.u_max)
            fallback = "brake"
        return ControlOutput(u, u_nom, result.status, result.solve_time_s, assumptions, fallback)
