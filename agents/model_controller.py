"""The control law (3.42) for a robot of any model (models/), pure: state in, input out.

    u_i = argmin ||G_i (u - u_nom)||^2   s.t. pair rows (3.41) and obstacle rows (3.40) on
                                          the safety output y_i, the model's own rows, and
                                          the model's input polytope A u <= b.

The double integrator keeps agents/controller.py (three barriers, derived margins); this is
the HOCBF of agents/model_rows.py for every other model, of the degree the model's safety
output really has (1 for kinematic robots at the look-ahead point, 2 for the dynamic
unicycle). What it knows of neighbour j is world-frame only (a `PeerState` whose p, v, u are
j's safety output y_j, y_j' and y_j''), so it sits in mixed swarms beside double integrators
and runs the scenario's estimator unchanged.

Choices (the thesis is silent; README "Robot models"):
- Safety distances grow by the output offsets: a pair needs ||y_i - y_j|| >= d_safe + l_i +
  l_j (the world certifies the centres, ||p_i - p_j|| >= ||y_i - y_j|| - l_i - l_j), an
  obstacle r_safe + l_i; plus `control.margin`, and an estimator's own margin.
- `control.margin = "auto"`: the distance the output can cover in one control period at its
  top speed, T max||y'||, once for an obstacle and twice for a pair (both robots hold inputs).
- Where the output gain G (y^(r) = drift + G u) is square and well conditioned the QP is
  posed in w = G u, the output's motion, and u = G^-1 w: with u = [v, omega] in raw units the
  least change is to stop rather than to turn, and unicycles freeze in front of obstacles.
  Not for the dynamic unicycle (`qp_in_output_space = False`): its G = [e, s e_perp] is
  singular at rest, and through G^-1 the QP near rest is ill-conditioned (it reported
  infeasible at standstill in case_study); its QP is in [a, omega].
- Nominal: y's first-order law y' = y*' - k_p (p - y*) (relative degree 1) or the PD (3.43)
  (degree 2), towards the goal or the robot's formation slot y* = g + Gamma(t) c_i(t) (with
  the slot's velocity), on the error of the *centre* p (the look-ahead point drives the
  centre onto the goal, not itself: goals and formations are judged on centres), scaled (not
  clipped) into the input polytope so that it keeps its direction in y.
- Infeasible QP: the model's braking input (status "infeasible", fallback "brake").
"""

from __future__ import annotations

import numpy as np

from hocbf_swarm.agents.controller import ControlOutput, NeighbourAssumption
from hocbf_swarm.agents.estimators import Estimator, NeighbourEstimate, PeerState, make_estimator, silent_neighbour
from hocbf_swarm.geometry.formation import formation_slots
from hocbf_swarm.agents.hocbf import Rows
from hocbf_swarm.agents.nominal import DeadlockBreaker
from hocbf_swarm.geometry.obstacle_kinds import kind_of
from hocbf_swarm.agents.qp import QPStatus, SafetyQP
from hocbf_swarm.models.base import Array, own_rows
from hocbf_swarm.agents.model_rows import pair_rows_for_model
from hocbf_swarm.models.config import robot_models

CONDITION_MAX = 1e3  # the output-space QP needs |det G| > ||G||_F^2 / this (about 1/cond), else raw inputs
SLOT_VELOCITY_DT_S = 1e-3  # the formation slot's velocity by a central difference of this step


def desired_output(model, x: Array, target: Array, target_vel: Array, kp: float, kv: float) -> Array:
    """The nominal's y^(r): y' = y*' - k_p (y - y*) at relative degree 1, the PD (3.43)
    y'' = -k_p (y - y*) - k_v (y' - y*') at degree 2."""
    outs = model.output(x[None, :])
    if model.relative_degree == 1:
        return target_vel - kp * (outs[0][0] - target)
    return -kp * (outs[0][0] - target) - kv * (outs[1][0] - target_vel)


def input_for(model, x: Array, desired: Array, polytope: tuple[Array, Array]) -> Array:
    """The input that gives y^(r) = desired: G^-1 (or G^+, or the model's own map where G can
    be singular), scaled (not clipped) into the input polytope so that it keeps its direction
    in y (clipping a unicycle's omega alone would turn it the wrong way round an obstacle)."""
    drift, gain = model.output_affine(x[None, :])
    G, rhs = gain[0], desired - drift[0]
    own = getattr(model, "nominal_input", None)
    if own is not None:
        u = own(x, rhs)
    elif G.shape[0] == G.shape[1]:
        u = np.linalg.solve(G, rhs)
    else:
        u = np.linalg.pinv(G) @ rhs
    A, b = polytope
    load = A @ u
    return min(1.0, float(np.min(np.where(load > 1e-12, b / np.maximum(load, 1e-12), np.inf)))) * u


def nominal_input(model, x: Array, target: Array, target_vel: Array, kp: float, kv: float,
                  polytope: tuple[Array, Array]) -> Array:
    """u_nom towards `target` moving at `target_vel` (module docstring)."""
    return input_for(model, x, desired_output(model, x, target, target_vel, kp, kv), polytope)


class OutputPoint:
    """A robot model seen as its safety output alone, a point mass: y^(r) = drift + w, the
    gain replaced by the identity (the guide of `ModelController.guided_nominal`)."""

    def __init__(self, model) -> None:
        self.model = model
        self.relative_degree = model.relative_degree

    def output(self, x: Array) -> tuple[Array, ...]:
        return self.model.output(x)

    def output_affine(self, x: Array) -> tuple[Array, Array]:
        drift, gain = self.model.output_affine(x)
        return drift, np.broadcast_to(np.eye(gain.shape[1]), (gain.shape[0], gain.shape[1], gain.shape[1]))


class ModelController:
    """Robot `robot_id` of a scenario whose model is not the double integrator."""

    def __init__(self, scenario, robot_id: int, models: list | None = None,
                 estimator: Estimator | None = None) -> None:
        models = models if models is not None else robot_models(scenario)
        self.id = robot_id
        self.model = models[robot_id]
        self.offsets = np.array([m.output_offset_m for m in models])
        self.accel_bounds = np.array([m.accel_bound for m in models])
        robots, control = scenario.robots, scenario.control
        self.goal = np.asarray(robots.goal[robot_id], dtype=float)
        self.gamma, self.kp, self.kv = control.gamma, control.kp, control.kv
        self.dt_s = 1.0 / control.rate_hz
        self.sensing_radius = robots.sensing_radius
        self.inter_robot = control.inter_robot
        n_others = scenario.n_robots - 1
        self.cap = min(control.max_neighbours, n_others) if control.max_neighbours > 0 else None
        self.estimator = estimator or make_estimator(scenario.estimator)
        self.neighbour_timeout_s = scenario.network.neighbour_timeout
        self.polytope = self.model.input_polytope()
        self.obstacles = [(kind_of(o.kind), o) for o in scenario.obstacles]
        self.walls = scenario.workspace.walls
        self.lower = np.asarray(scenario.workspace.lower, float)
        self.upper = np.asarray(scenario.workspace.upper, float)
        if control.margin == "auto":
            reach = self.dt_s * float(getattr(self.model, "speed_bound", 0.0))
            self.pair_margin, self.static_margin = 2.0 * reach, reach
        else:
            self.pair_margin = self.static_margin = float(control.margin)
        self.r_obs = robots.r_safe + self.model.output_offset_m + self.static_margin
        self.d_pair = robots.d_safe + self.model.output_offset_m + self.pair_margin  # + l_j per neighbour
        own = own_rows(self.model, np.zeros(len(self.model.state_names)), self.gamma)
        n_static = len(self.obstacles) + (4 if self.walls else 0) + (0 if own is None else len(own[1]))
        self.max_rows = n_static + (self.cap if self.cap is not None else n_others)
        self.qp = SafetyQP(len(self.model.input_names), max(1, self.max_rows), 1.0, polytope=self.polytope)
        self._raw_polytope = True
        # A model that cannot steer its output at rest gets its nominal from a point mass's
        # safe choice (`guided_nominal`), within its acceleration bound.
        self.guide = OutputPoint(self.model) if not getattr(self.model, "qp_in_output_space", True) else None
        if self.guide is not None:
            self.guide_qp = SafetyQP(2, max(1, self.max_rows), float(self.model.accel_bound), control.polygon_sides)
        self.formation = scenario.formation
        if self.formation is not None:
            self.centre_goal = np.asarray(self.formation.centre_goal, dtype=float)
        self.cap_exceeded_steps = 0
        # The deadlock breaker (control.deadlock_after_s > 0) turns the nominal's y^(r), the
        # same vector the double integrator's breaker turns (agents/nominal.py).
        bound = float(self.model.accel_bound if self.model.relative_degree == 2 else self.model.speed_bound)
        self.deadlock = DeadlockBreaker.from_control(control, robots.goal_tolerance, bound)
        self.last_output_velocity = np.zeros(2)
        self.now_s = 0.0

    # -- what the robot tells others ----------------------------------------------------------
    def shared(self, x: Array, u: Array) -> tuple[Array, Array, Array]:
        """(y, y', y'') under the input just chosen: the world-frame share of (3.41)."""
        xs, us = x[None, :], u[None, :]
        return self.model.output(xs)[0][0], self.model.output_velocity(xs, us)[0], self.model.output_accel(xs, us)[0]

    # -- the law --------------------------------------------------------------------------------
    def target(self, now_s: float) -> tuple[Array, Array]:
        """Where y should be now, and how fast that point moves."""
        if self.formation is None:
            return self.goal, np.zeros(2)
        slot = lambda t: self.centre_goal + formation_slots(self.formation, t, 2)[self.id]  # noqa: E731
        h = SLOT_VELOCITY_DT_S
        return slot(now_s), (slot(now_s + h) - slot(max(0.0, now_s - h))) / (now_s + h - max(0.0, now_s - h))

    def neighbours(self, y: Array, peers: list[PeerState]) -> tuple[list[PeerState], int]:
        """Robots within R of y, nearest first (ties by id); with a cap, the nearest cap."""
        if not peers or not self.inter_robot:
            return [], 0
        rel = np.array([q.p for q in peers]) - y
        dist = np.sqrt(np.einsum("kd,kd->k", rel, rel))
        ids = np.array([q.id for q in peers])
        order = [k for k in np.lexsort((ids, dist)) if dist[k] <= self.sensing_radius]
        if self.cap is not None and len(order) > self.cap:
            self.cap_exceeded_steps += 1
            return [peers[k] for k in order[: self.cap]], len(order)
        return [peers[k] for k in order], len(order)

    def estimate(self, peer: PeerState, now_s: float, y: Array) -> NeighbourEstimate:
        bound = float(self.accel_bounds[peer.id])
        if now_s - peer.stamp_s > self.neighbour_timeout_s:
            return silent_neighbour(peer, now_s, y, bound)
        return self.estimator.estimate(peer, now_s, y, bound)

    def rows(self, x: Array, near: list[PeerState], estimates: list[NeighbourEstimate], model=None) -> Rows:
        """Every barrier row in one call of agents/model_rows.py: neighbours (their y_j, y_j',
        y_j'' estimates, distances d_safe + l_i + l_j + margins, the estimator's share), then
        the obstacles (each through its kind's closest point) and walls (through the foot of
        the perpendicular) as static points, then the model's own rows. `model`: another view of
        the robot (`OutputPoint`, for the guide), which has no own rows."""
        g = self.gamma
        m = self.model if model is None else model
        y = m.output(x[None, :])[0][0]
        points, vel, acc, dist, share, moving = [], [], [], [], [], []
        if near:
            ids = np.array([q.id for q in near])
            points.append(np.array([e.p for e in estimates]))
            vel.append(np.array([e.v for e in estimates]))
            acc.append(np.array([e.u_hat for e in estimates]))
            dist.append(self.d_pair + self.offsets[ids] + np.array([e.margin_m for e in estimates]))
            share.append(np.array([e.share for e in estimates]))
            moving.append(np.broadcast_to(np.eye(2), (len(near), 2, 2)))
        statics, radii, masks = self.static_points(y)
        if len(statics):
            points.append(statics)
            vel.append(np.zeros_like(statics))
            acc.append(np.zeros_like(statics))
            dist.append(radii)
            share.append(np.ones(len(statics)))
            moving.append(masks)
        parts: list[Rows] = []
        if points:
            P = np.concatenate(points)
            parts.append(pair_rows_for_model(m, x, P, np.concatenate(vel), np.concatenate(acc), np.concatenate(dist),
                                             g, share=np.concatenate(share), moving=np.concatenate(moving)))
        own = own_rows(self.model, x, g) if model is None else None
        if own is not None:
            parts.append(Rows(*own))
        if not parts:
            return Rows(np.zeros((0, len(m.input_names))), np.zeros(0))
        if len(parts) == 1:
            return parts[0]
        return Rows(np.concatenate([r.A for r in parts]), np.concatenate([r.b for r in parts]))

    def static_points(self, y: Array) -> tuple[Array, Array, Array]:
        """The obstacles as points y is kept from: (points (k, 2), distances (k,), projections
        (k, 2, 2)), each obstacle's closest point as its kind defines it (geometry/obstacle_kinds.py:
        a circle's centre at radius + r, a box's closest point sliding along the unclipped axes
        (3.39), ...), then each wall's foot, moving along its normal."""
        pts, dist, proj = [], [], []
        for kind, o in self.obstacles:
            point, extra, projection = kind.closest(y, o)
            pts.append(point)
            dist.append(extra + self.r_obs)
            proj.append(projection)
        if self.walls:
            for axis in range(2):
                for wall in (self.lower[axis], self.upper[axis]):
                    point = y.copy()
                    point[axis] = wall
                    pts.append(point)
                    dist.append(self.r_obs)
                    normal = np.zeros((2, 2))
                    normal[axis, axis] = 1.0
                    proj.append(normal)
        if not pts:
            return np.zeros((0, 2)), np.zeros(0), np.zeros((0, 2, 2))
        return np.array(pts), np.array(dist), np.array(proj)

    def guided_nominal(self, x: Array, y: Array, p: Array, target: Array, target_vel: Array,
                       near: list[PeerState], estimates: list[NeighbourEstimate]) -> Array:
        """u_nom of a model whose inputs cannot steer y at rest (the dynamic unicycle): the
        output y'' a point mass would take here, the same rows' safe minimiser w* of
        ||w - w_nom||^2, tracked through the model's own map (its `nominal_input`). Without
        it the robot stops in front of an obstacle face it points at and stays (its rows do
        not involve omega at rest, so no QP over u ever turns it)."""
        w_nom = self._desired(x, y, p, target, target_vel)
        A_w, b_w = self.rows(x, near, estimates, model=self.guide)
        result = self.guide_qp.solve(w_nom, A_w, b_w) if len(b_w) else None
        self.guide_solve_s = result.solve_time_s if result is not None else 0.0
        w = result.u if result is not None and result.status is QPStatus.SOLVED else w_nom
        return input_for(self.model, x, w, self.polytope)

    def _desired(self, x: Array, y: Array, p: Array, target: Array, target_vel: Array) -> Array:
        """The nominal's y^(r) on the centre's error, turned by the deadlock breaker if on."""
        desired = desired_output(self.model, x, target + (y - p), target_vel, self.kp, self.kv)
        if self.deadlock is not None:
            m = self.model
            velocity = m.output(x[None, :])[1][0] if m.relative_degree == 2 else self.last_output_velocity
            desired = self.deadlock.nominal(self.now_s, p, velocity, desired, target)
        return desired

    def step(self, x: Array, peers: list[PeerState], now_s: float) -> ControlOutput:
        x = np.asarray(x, dtype=float)
        m = self.model
        y = m.output(x[None, :])[0][0]
        target, target_vel = self.target(now_s)
        # The centre is what should arrive (the world checks goals on centres): the output's
        # law runs on the centre's error, y - (target + y - p) = p - target.
        p = m.position(x[None, :])[0]
        near, candidates = self.neighbours(y, peers)
        estimates = [self.estimate(q, now_s, y) for q in near]
        assumptions = tuple(NeighbourAssumption(q.id, np.asarray(e.u_hat, dtype=float), now_s - q.input_stamp_s)
                            for q, e in zip(near, estimates))
        A, b = self.rows(x, near, estimates)
        self.now_s = now_s
        self.guide_solve_s = 0.0
        if self.guide is None:
            u_nom = input_for(m, x, self._desired(x, y, p, target, target_vel), self.polytope)
        else:
            u_nom = self.guided_nominal(x, y, p, target, target_vel, near, estimates)
        G = m.output_affine(x[None, :])[1][0]
        square = (getattr(m, "qp_in_output_space", True) and G.shape == (2, 2)
                  and abs(G[0, 0] * G[1, 1] - G[0, 1] * G[1, 0]) > np.sum(G * G) / CONDITION_MAX)
        A_poly, b_poly = self.polytope
        if square:
            Ginv = np.linalg.inv(G)
            self.qp.set_polytope(A_poly @ Ginv, b_poly)  # the box seen through G^-1
            self._raw_polytope = False
            # The model's own rows are in u as well; every row goes through G^-1.
            result = self.qp.solve(G @ u_nom, A @ Ginv, b)
            u = Ginv @ result.u
        else:
            if not self._raw_polytope:
                self.qp.set_polytope(A_poly, b_poly)
                self._raw_polytope = True
            result = self.qp.solve(u_nom, A, b)
            u = result.u
        solve_s = result.solve_time_s + self.guide_solve_s  # update + solve, of both QPs when guided
        if result.status is QPStatus.SOLVED:
            self.last_output_velocity = m.output_velocity(x[None, :], u[None, :])[0]
            return ControlOutput(u, u_nom, result.status, solve_s, assumptions, candidates=candidates, rows=len(b))
        u_b = m.brake(x[None, :], self.dt_s)[0]
        return ControlOutput(u_b, u_nom, result.status, solve_s, assumptions, "brake", candidates=candidates,
                             rows=len(b))
