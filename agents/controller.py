"""One robot's control law, pure: state and neighbour knowledge in, input out (3.42).

    u_i = argmin ||u - u_nom||^2  s.t. walls and obstacles (3.40), neighbours (3.41),
                                        the input polytope;   u_nom from (3.43).

The barrier rows are the thesis's HOCBF (`control.barrier = "hocbf"`, agents/hocbf.py) or
the braking-distance barrier of Wang, Ames and Egerstedt (`"braking"`, agents/braking.py).
Every robot within the sensing radius R enters the QP; `control.max_neighbours` > 0 caps
them by urgency (smallest braking-barrier value: near and closing fast), and the robot
counts the steps at which the cap left a candidate out. `control.margin` is a fixed widening
of the safety distances, or "auto": derived per neighbour from the hold period, u_max and
the age of what is known of it (agents/margins.py).

If the QP is infeasible or fails, the robot applies the scenario's `control.fallback` and
says so in `ControlOutput.status` (and `fallback`): "relaxed", the least-violation input of
`qp.RelaxedQP` (braking if even that fails), or "brake", `qp.braking_input`. It never
falls back to the nominal input.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from hocbf_swarm.agents import backup, braking, hocbf
from hocbf_swarm.agents.estimators import Estimator, NeighbourEstimate, PeerState, make_estimator, silent_neighbour
from hocbf_swarm.agents.margins import sampling_margin, state_error_bound
from hocbf_swarm.geometry.formation import desired_offsets, formation_slots, obstacle_scale
from hocbf_swarm.geometry.obstacles import ObstacleArrays
from hocbf_swarm.agents.nominal import DeadlockBreaker, keep_right_bias, pd_nominal
from hocbf_swarm.agents.qp import QPStatus, RelaxedQP, SafetyQP, braking_input
from hocbf_swarm.agents.topology import TopologyView, braked_disc, braked_path, tracking_input
from hocbf_swarm.models.config import robot_models

Array = npt.NDArray[np.float64]
log = logging.getLogger("agent")
STATIC_ROW_WEIGHT = 100.0  # relaxed fallback: a wall or obstacle row outweighs a neighbour's
INITIAL_PAIR_ROWS = 16  # the QP grows beyond this when more robots are within R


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
    candidates: int = 0  # robots within R this step (the cap may have left some out)
    rows: int = 0  # barrier rows in the QP


class RobotController:
    """Robot `robot_id` of a scenario: builds the HOCBF rows and solves its QP each step."""

    def __init__(self, scenario, robot_id: int, estimator: Estimator | None = None, models: list | None = None) -> None:
        if not 0 <= robot_id < scenario.n_robots:
            raise ValueError(f"robot_id must be in [0, {scenario.n_robots}). Got: {robot_id}")
        self.id = robot_id
        self.dim = scenario.dim
        robots, control = scenario.robots, scenario.control
        self.goal = np.asarray(robots.goal[robot_id], dtype=float)
        self.u_max = robots.u_max
        self.sensing_radius = robots.sensing_radius
        self.gamma, self.kp, self.kv = control.gamma, control.kp, control.kv
        self.dt_s = 1.0 / control.rate_hz
        self.inter_robot = control.inter_robot
        self.n_others = scenario.n_robots - 1
        self.cap = min(control.max_neighbours, self.n_others) if control.max_neighbours > 0 else None
        self.obstacles = ObstacleArrays.from_obstacles(scenario.obstacles, self.dim)
        self.walls = scenario.workspace.walls
        self.lower = np.asarray(scenario.workspace.lower, dtype=float)
        self.upper = np.asarray(scenario.workspace.upper, dtype=float)
        self.n_static = len(self.obstacles) + (2 * self.dim if self.walls else 0)
        self.polygon_sides = control.polygon_sides
        self.fallback = control.fallback
        self._build_qp(self.n_static + (self.cap if self.cap is not None else min(self.n_others, INITIAL_PAIR_ROWS)))
        self.barrier = control.barrier
        self.braking_gamma = control.braking_gamma
        self.backup_gamma = control.backup_gamma
        # The braking capability: the inscribed radius of the input polygon (a little inside
        # what the solver accepts), so that braking along any direction is admissible.
        self.alpha = self.qp.polytope_offset - 2.0 * self.qp.feasibility_tol
        self.auto_margin = control.margin == "auto"
        if self.auto_margin:
            # The robots keep a margin beyond what the world certifies: the guarantee is for
            # continuous time, while inputs are held for a control period and states are stale.
            pair_capability = self.alpha if self.barrier == "backup" else 2 * self.alpha
            self.d_safe = robots.d_safe + sampling_margin(self.barrier, self.u_max, self.dt_s, pair_capability)
            self.r_safe = robots.r_safe + sampling_margin(self.barrier, self.u_max, self.dt_s, self.alpha,
                                                          pair=False)
        else:
            self.d_safe = robots.d_safe + control.margin
            self.r_safe = robots.r_safe + control.margin
        self.estimator = estimator or make_estimator(scenario.estimator)
        self.neighbour_timeout_s = scenario.network.neighbour_timeout
        self.formation = scenario.formation
        if self.formation is not None:
            # Formation edges at robot i, as (neighbour j, edge index, sign of delta_ij).
            self.formation_edges = [(b if a == robot_id else a, k, 1.0 if a == robot_id else -1.0)
                                    for k, (a, b) in enumerate(self.formation.edge_list()) if robot_id in (a, b)]
            self.centre_goal = np.asarray(self.formation.centre_goal, dtype=float)
        # sigma(t) as this robot sees it (agents/topology.py); None: the distributed law alone.
        self.topology = (TopologyView(self.formation, robot_id, scenario.n_robots, self.neighbour_timeout_s)
                         if self.formation is not None and self.formation.topology != "distributed" else None)
        # Dead robots. Lockstep: the tick's list of robots the world still hears (the node sets
        # it before each step; None in realtime); realtime: robots whose liveliness token went
        # (`gone`, set by the node). The world brakes a dead robot after command_timeout_s, so
        # from then on it is on its exact braked path or within a fixed disc (`estimate`).
        self.alive: tuple[int, ...] | None = None
        self.dead_now: tuple[int, ...] = ()  # lockstep: the tick's dead list (the complement of alive)
        self.gone: dict[int, float] = {}  # realtime: robots whose liveliness token went, and when
        self.dead_since: dict[int, float] = {}
        self._left_alive: dict[int, float] = {}  # lockstep: left the alive list (for good)
        # Lockstep with nothing on the actuation channel: the world held exactly the input of
        # a dead robot's last share until its timeout, then braked it. Its path is then known
        # (agents/topology.braked_path), no disc needed, when that last share has arrived.
        self.exact_dead = scenario.time.mode == "lockstep" and scenario.network.act_faultless()
        self.command_timeout_s = scenario.world.command_timeout_s
        self.physics_dt_s = scenario.world.physics_dt_s
        self._dead_paths: dict[int, tuple] = {}
        # Otherwise the disc: braking is certain to have begun command_timeout_s after the last
        # command reached the world (at most act_delay_bound_s after it was sent), at the next
        # physics step (the world checks timeouts once per step). Unbounded delays: no disc.
        in_flight = scenario.network.act_delay_bound_s()
        self.braking_after_s = (None if in_flight is None else
                                in_flight + scenario.world.command_timeout_s + scenario.world.physics_dt_s)
        self.keep_right_gain = control.keep_right_gain
        self.keep_right_radius = control.keep_right_radius
        self.cap_exceeded_steps = 0  # steps at which the cap left a robot within R out
        self.deadlock = DeadlockBreaker.from_control(control, robots.goal_tolerance, self.u_max)
        # In a mixed swarm (models/), neighbour j's position is its safety output, up to l_j
        # from its centre: the pair distance grows by l_j (None: all double integrators).
        offsets = np.array([m.output_offset_m for m in (models or robot_models(scenario))])
        self.neighbour_offsets = offsets if offsets.any() else None

    def _build_qp(self, max_rows: int) -> None:
        self.qp = SafetyQP(self.dim, max(1, max_rows), self.u_max, self.polygon_sides)
        self.relaxed = (RelaxedQP(self.dim, self.qp.max_rows, self.qp.normals, self.qp.polytope_offset)
                        if self.fallback == "relaxed" else None)

    def _ensure_rows(self, rows: int) -> None:
        """Grow the QP (doubling its pair rows) when more robots are within R than it holds."""
        if rows > self.qp.max_rows:
            pairs = max(rows - self.n_static, 2 * (self.qp.max_rows - self.n_static))
            self._build_qp(self.n_static + min(pairs, self.n_others))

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
        if not parts and not o.others:
            return hocbf.Rows(np.zeros((0, self.dim)), np.zeros(0))
        rows = [hocbf.hocbf_rows(b, self.gamma) for b in parts]
        if o.others:
            rows.append(self.other_kind_rows(p, v))
        return hocbf.Rows(np.concatenate([r.A for r in rows]), np.concatenate([r.b for r in rows]))

    def other_kind_rows(self, p: Array, v: Array) -> hocbf.Rows:
        """(3.40) for obstacle kinds beyond boxes and circles (geometry/obstacle_kinds.py): a
        HOCBF row against each one's closest point, sliding with the robot as the kind says."""
        from hocbf_swarm.models.double_integrator import DoubleIntegrator
        from hocbf_swarm.agents.model_rows import pair_rows_for_model

        points, radii, moving = [], [], []
        for _, obstacle in self.obstacles.others:
            from hocbf_swarm.geometry.obstacle_kinds import kind_of

            point, extra, projection = kind_of(obstacle.kind).closest(p, obstacle)
            points.append(point)
            radii.append(extra + self.r_safe)
            moving.append(projection)
        points = np.array(points)
        zero = np.zeros_like(points)
        return pair_rows_for_model(DoubleIntegrator(self.u_max, self.dim), np.concatenate([p, v]), points, zero, zero,
                                   np.array(radii), self.gamma, moving=np.array(moving))

    def static_backup_rows(self, p: Array, v: Array) -> hocbf.Rows:
        """Backup-barrier rows for walls, boxes and circles along the braking path, now and
        after a step of braking (the discrete-time condition of agents/backup.py)."""
        o = self.obstacles
        lower, upper = (self.lower, self.upper) if self.walls else (None, None)

        def barrier(p_: Array, v_: Array) -> backup.Backup:
            return backup.static_backup(p_, v_, self.alpha, lower, upper, o.box_lower, o.box_upper,
                                        o.circle_centre, o.circle_radius, self.r_safe)

        u_b = backup.braking_input(v, self.alpha, self.dt_s)
        now = barrier(p, v)
        after = barrier(*backup.held(p, v, u_b, self.dt_s))
        return backup.dcbf_rows(now.h, after, u_b, self.dt_s, self.backup_gamma)

    def static_braking_rows(self, p: Array, v: Array) -> hocbf.Rows:
        """The braking-distance rows for walls, boxes and circles: an obstacle does not brake,
        so the robot's own capability alpha_i is all there is (A = alpha_i)."""
        parts = []
        if self.walls:
            parts.append(braking.wall_distance(p, v, self.lower, self.upper))
        o = self.obstacles
        if len(o.box_lower):
            parts.append(braking.box_distance(p, v, o.box_lower, o.box_upper))
        if len(o.circle_centre):
            parts.append(braking.circle_distance(p, v, o.circle_centre, o.circle_radius))
        if not parts:
            return hocbf.Rows(np.zeros((0, self.dim)), np.zeros(0))
        rows = [braking.braking_rows(d, self.r_safe, self.alpha, self.braking_gamma) for d in parts]
        return hocbf.Rows(np.concatenate([r.A for r in rows]), np.concatenate([r.b for r in rows]))

    def neighbours(self, p: Array, v: Array, peers: list[PeerState]) -> tuple[list[PeerState], int]:
        """The robots within the sensing radius R that enter the QP, and how many were within R.

        Without a cap all of them, nearest first and equidistant ones by id: the QP's rows
        must not depend on the order in which messages happened to arrive (symmetric layouts
        tie exactly, and a different row order changes the solution in its last bits, which
        lockstep's bit-identity would expose). With a cap, the most urgent: smallest
        braking-barrier value h (near and closing fast), ties by id."""
        if not peers or not self.inter_robot:
            return [], 0
        rel = np.array([peer.p for peer in peers]) - p
        dist = np.sqrt(np.einsum("kd,kd->k", rel, rel))
        ids = np.array([peer.id for peer in peers])
        within = dist <= self.sensing_radius
        candidates = int(within.sum())
        if self.cap is None or candidates <= self.cap:
            order = [k for k in np.lexsort((ids, dist)) if within[k]]
            return [peers[k] for k in order], candidates
        self.cap_exceeded_steps += 1
        vel = np.array([peer.v for peer in peers])
        urgency, _ = braking.braking_h(braking.pair_distance(p, v, p + rel, vel), self.d_safe, 2 * self.alpha)
        order = [k for k in np.lexsort((ids, urgency)) if within[k]]
        return [peers[k] for k in order[: self.cap]], candidates

    def formation_nominal(self, p: Array, v: Array, peers: list[PeerState], now_s: float) -> Array:
        """The nominal input of the active topology (agents/topology.py): the distributed
        (4.19) target among the robots not failed, the goal for a leader or root, the
        tracking law towards its reference's shared state for a follower."""
        topo = self.topology
        if topo is None:
            return self.formation_target(p, v, peers, now_s)
        for switch in topo.update(now_s, {q.id: q.stamp_s for q in peers}, self.alive, set(self.gone)):
            log.info("robot %d t=%.3f: topology %s -> %s (%s)", self.id, switch.t_s, switch.before, switch.after,
                     switch.reason)
        if topo.kind == "distributed":
            return self.formation_target(p, v, [q for q in peers if q.id not in topo.failed], now_s)
        ref = topo.reference()
        slots = formation_slots(self.formation, now_s, self.dim)
        if ref is None:  # it leads: its own slot at the goal
            return pd_nominal(p, v, self.centre_goal + slots[self.id], self.kp, self.kv)
        peer = next((q for q in peers if q.id == ref), None)
        if peer is None:  # not heard yet: hold still
            return -self.kv * v
        e = self.estimate(peer, now_s, p)
        h = 0.05  # s: the offsets' derivatives by central differences (Gamma(t), beta(t) are smooth)
        before, after = formation_slots(self.formation, now_s - h, self.dim), formation_slots(self.formation,
                                                                                              now_s + h, self.dim)
        delta = slots[self.id] - slots[ref]
        delta_dot = ((after[self.id] - after[ref]) - (before[self.id] - before[ref])) / (2 * h)
        delta_ddot = ((after[self.id] - after[ref]) - 2 * delta + (before[self.id] - before[ref])) / h**2
        return tracking_input(p, v, e.p, e.v, e.u_hat, delta, delta_dot, delta_ddot, self.kp, self.kv)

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

    def note_alive(self, now_s: float) -> None:
        """Robots that have left the tick's alive list (lockstep) or whose liveliness token
        went (realtime) are dead from then on."""
        for j in self.dead_now:
            if j != self.id and j not in self._left_alive:
                self._left_alive[j] = now_s
        # A token that comes back (a process held past its session's lease, then resumed) is a
        # robot that moves again: no longer a braked path or disc.
        self.dead_since = {**self.gone, **self._left_alive}

    def _on_braked_path(self, peer: PeerState, now_s: float) -> NeighbourEstimate:
        """Where a dead robot is now on its exact braked path, and its input there."""
        path = self._dead_paths.get(peer.id)
        if path is None or path[0] != peer.stamp_s:
            path = (peer.stamp_s, braked_path(peer.p, peer.v, np.asarray(peer.u, dtype=float), self.command_timeout_s,
                                              self.u_max, self.physics_dt_s))
            self._dead_paths[peer.id] = path
        ts, ps, vs, us = path[1]
        k = min(int(np.searchsorted(ts, now_s - peer.stamp_s - 1e-9)), len(ts) - 1)
        speed = float(np.sqrt(vs[k] @ vs[k]))
        return NeighbourEstimate(ps[k], vs[k], us[k], speed_mps=speed)

    def estimate(self, peer: PeerState, now_s: float, p: Array) -> NeighbourEstimate:
        """The estimator's view of a neighbour; if it is known dead (the world brakes it), its
        exact braked path or a fixed disc (agents/topology.py); its reachable set if it has
        gone silent."""
        dead_at = self.dead_since.get(peer.id)
        # Its last answer was to the tick two periods before it left the alive list.
        if dead_at is not None and self.exact_dead and peer.stamp_s >= dead_at - 2 * self.dt_s - 1e-9:
            return self._on_braked_path(peer, now_s)
        if dead_at is not None and self.braking_after_s is not None:
            centre, radius = braked_disc(peer.p, peer.v, dead_at - peer.stamp_s + self.braking_after_s, self.u_max)
            zero = np.zeros(self.dim)
            return NeighbourEstimate(centre, zero, zero, fixed_radius_m=radius)
        if now_s - peer.stamp_s > self.neighbour_timeout_s:
            return silent_neighbour(peer, now_s, p, self.u_max)
        return self.estimator.estimate(peer, now_s, p, self.u_max)

    def step(self, p: Array, v: Array, peers: list[PeerState], now_s: float) -> ControlOutput:
        p = np.asarray(p, dtype=float)
        v = np.asarray(v, dtype=float)
        self.note_alive(now_s)
        if self.formation is not None:
            u_nom = self.formation_nominal(p, v, peers, now_s)
        else:
            u_nom = pd_nominal(p, v, self.goal, self.kp, self.kv)
        if self.barrier == "backup":
            static = self.static_backup_rows(p, v)
        elif self.barrier == "braking":
            static = self.static_braking_rows(p, v)
        else:
            static = self.static_rows(p, v)
        near, candidates = self.neighbours(p, v, peers)
        estimates = [self.estimate(q, now_s, p) for q in near]
        p_near = np.array([e.p for e in estimates])
        if near and self.keep_right_gain > 0:
            u_nom = u_nom + keep_right_bias(p, p_near, self.goal, self.keep_right_gain, self.keep_right_radius,
                                            self.d_safe)
        if self.deadlock is not None:
            u_nom = self.deadlock.nominal(now_s, p, v, u_nom, self.goal)
        assumptions = tuple(
            NeighbourAssumption(q.id, np.asarray(e.u_hat, dtype=float), now_s - q.input_stamp_s)
            for q, e in zip(near, estimates)
        )
        if near:
            offsets = None if self.neighbour_offsets is None else self.neighbour_offsets[[q.id for q in near]]
            pair = self.pair_rows(p, v, p_near, estimates, offsets)
            A = np.concatenate([static.A, pair.A])
            b = np.concatenate([static.b, pair.b])
        else:
            A, b = static
        self._ensure_rows(len(b))
        result = self.qp.solve(u_nom, A, b)
        if result.status is QPStatus.SOLVED:
            return ControlOutput(result.u, u_nom, result.status, result.solve_time_s, assumptions,
                                 candidates=candidates, rows=len(b))
        if self.barrier == "backup":
            # Braking meets every row in the safe set (agents/backup.py): when the solver finds
            # nothing (rows met with zero slack leave a degenerate set), it is the answer; when
            # even braking breaks a row, some h < 0 already, and braking still stops the fall.
            u_b = backup.braking_input(v, self.alpha, self.dt_s)
            status = QPStatus.BACKUP if self.qp.satisfies(u_b) else result.status
            return ControlOutput(u_b, u_nom, status, result.solve_time_s, assumptions, "backup",
                                 candidates=candidates, rows=len(b))
        weights = np.ones(len(b))
        weights[: len(static.b)] = STATIC_ROW_WEIGHT
        u = self.relaxed.solve(u_nom, result.A_n, result.b_n, weights) if self.relaxed else None
        fallback = "relaxed"
        if u is None:
            u = braking_input(v, self.u_max, self.dt_s, shrink=self.qp.polytope_offset / self.u_max)
            fallback = "brake"
        return ControlOutput(u, u_nom, result.status, result.solve_time_s, assumptions, fallback,
                             candidates=candidates, rows=len(b))

    def _state_errors(self, age: Array, speed: Array, kinds: list[str]) -> tuple[Array, Array]:
        """margins.state_error_bound per neighbour, each with its estimator's extrapolation."""
        pos_err, vel_err = np.empty(len(kinds)), np.empty(len(kinds))
        for kind in set(kinds):
            mask = np.array([k == kind for k in kinds])
            pos_err[mask], vel_err[mask] = state_error_bound(age[mask], speed[mask], self.u_max, kind)
        return pos_err, vel_err

    def _backup_clearance(self, age: Array, speed: Array, kinds: list[str]) -> Array:
        """d_safe (with its sampling margin) widened by what j's stale state may hide: the
        position error, and the shift of j's braking path that a velocity error e_v can make,
        at most e_v (|v_j| + e_v) / alpha."""
        pos_err, vel_err = self._state_errors(age, speed, kinds)
        return self.d_safe + pos_err + vel_err * (speed + vel_err) / self.alpha

    def _backup_pair_rows(self, p: Array, v: Array, p_near: Array, v_near: Array, u_hat: Array, share: Array,
                          age: Array | None, speed: Array | None, kinds: list[str] | None,
                          clearance: Array | None = None, extra: Array | None = None) -> hocbf.Rows:
        """The discrete-time backup rows of the neighbours (agents/backup.py). With derived
        margins the clearance at the end of the step is the one j may force by then: its
        state a period older, its speed up by u_max T. A margin that grows with j's speed
        would otherwise lower h by an amount neither robot's row accounted for."""
        if clearance is not None:
            now_clearance = after_clearance = clearance
        else:
            now_clearance = self._backup_clearance(age, speed, kinds)
            after_clearance = self._backup_clearance(age + self.dt_s, speed + self.u_max * self.dt_s, kinds)
            if extra is not None:  # robots known braked: their discs (agents/topology.braked_disc)
                now_clearance, after_clearance = now_clearance + extra, after_clearance + extra
        u_b = backup.braking_input(v, self.alpha, self.dt_s)
        # Over the step j brakes too when it keeps its share of the pair, else it moves with
        # the estimate's u_hat_j ((3.41) on this barrier).
        split = share < 1.0
        u_j = np.where(split[:, None], backup.braking_input(v_near, self.alpha, self.dt_s), u_hat)
        # Now and at the end of the step, in one vectorised evaluation of 2k pairs.
        k = len(p_near)
        p_next, v_next = backup.held(p, v, u_b, self.dt_s)
        pj_next, vj_next = backup.held(p_near, v_near, u_j, self.dt_s)
        both = backup.pair_backup(
            np.concatenate([np.broadcast_to(p, (k, self.dim)), np.broadcast_to(p_next, (k, self.dim))]),
            np.concatenate([np.broadcast_to(v, (k, self.dim)), np.broadcast_to(v_next, (k, self.dim))]),
            np.concatenate([p_near, pj_next]), np.concatenate([v_near, vj_next]), self.alpha,
            np.concatenate([np.broadcast_to(now_clearance, (k,)), np.broadcast_to(after_clearance, (k,))]))
        after = backup.Backup(both.h[k:], both.grad_p[k:], both.grad_v[k:])
        return backup.dcbf_rows(both.h[:k], after, u_b, self.dt_s, self.backup_gamma, np.where(split, share, 1.0),
                                floor_slack=split)

    def pair_rows(self, p: Array, v: Array, p_near: Array, estimates: list[NeighbourEstimate],
                  offsets: Array | None = None) -> hocbf.Rows:
        """The rows of the neighbours in the QP: (3.41) on the chosen barrier, with each
        estimate's u_hat_j and share, and its margin (fixed, or derived: `margins`);
        `offsets`: the neighbours' output offsets l_j (robot models, HOCBF only)."""
        v_near = np.array([e.v for e in estimates])
        u_hat = np.array([e.u_hat for e in estimates])
        share = np.array([e.share for e in estimates])
        fixed = [e.fixed_radius_m for e in estimates]
        if any(fixed):  # robots known braked, each within its disc: widen their clearance by it
            return self._pair_rows(p, v, p_near, estimates, offsets, v_near, u_hat, share, np.array(fixed))
        return self._pair_rows(p, v, p_near, estimates, offsets, v_near, u_hat, share, None)

    def _pair_rows(self, p: Array, v: Array, p_near: Array, estimates: list[NeighbourEstimate],
                   offsets: Array | None, v_near: Array, u_hat: Array, share: Array,
                   fixed: Array | None) -> hocbf.Rows:
        if self.auto_margin:
            age = np.array([e.age_s for e in estimates])
            speed = np.array([e.speed_mps for e in estimates])
            kinds = [e.extrapolation for e in estimates]
            if self.barrier == "backup":
                return self._backup_pair_rows(p, v, p_near, v_near, u_hat, share, age, speed, kinds, extra=fixed)
            pos_err, vel_err = self._state_errors(age + self.dt_s, speed, kinds)  # until the next input
        else:
            pos_err = np.array([e.margin_m for e in estimates])
            vel_err = np.zeros(len(estimates))
        if fixed is not None:
            pos_err = pos_err + fixed
        if self.barrier == "backup":
            clearance = self.d_safe + pos_err
            return self._backup_pair_rows(p, v, p_near, v_near, u_hat, share, None, None, None, clearance)
        if self.barrier == "braking":
            dist = braking.worst_case(braking.pair_distance(p, v, p_near, v_near), pos_err, vel_err)
            return braking.braking_rows(dist, self.d_safe, 2 * self.alpha, self.braking_gamma, share, u_hat)
        clearance = self.d_safe + pos_err + vel_err / self.gamma
        if offsets is not None:
            clearance = clearance + offsets
        return hocbf.pair_rows(p, v, p_near, v_near, u_hat, clearance, self.gamma, share=share)
