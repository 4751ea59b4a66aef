"""An in-process swarm of any robot model: the end-to-end check of the model seam.

Like swarm/simulate.py's ideal mode (one thread, no network): every robot updates at
control.rate_hz on the true states, with its neighbours' world-frame output velocities and,
for relative-degree-2 models, their output accelerations of the previous update (u_hat_j of
(3.41)). Each robot solves (3.42) over its own input polytope with the rows of
models/pair_rows.py (pairs within R, boxes, walls), safety distances grown by the output
offsets (a look-ahead point l from the centre: pairs need d_safe + 2 l, obstacles r_safe + l),
so that the world's monitor, which checks the *centres*, certifies it.

Where the output gain G is square and invertible the QP is solved for the output's motion
w = G u (least change of y' or y'', then u = G^-1 w) instead of u itself: the inputs' units
differ (m/s and rad/s), and in raw inputs the least change is to stop, not to turn.

Nominal laws (go to goal), per relative degree:
- 1: y' = -k_p (y - goal), u_nom = G^+ y'_des;
- 2: y'' = -k_p (y - goal) - k_v y', u_nom = G^+ y''_des;
each scaled (not clipped) into the input polytope, so that it keeps its direction in y.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agents.qp import QPStatus, SafetyQP
from models.base import Array
from models.pair_rows import box_rows_for_model, pair_rows_for_model
from world.monitor import SafetyMonitor


@dataclass
class ModelSimResult:
    t: Array
    x: Array  # (T, N, nx) states
    p: Array  # (T, N, 2) centres
    monitor: SafetyMonitor
    not_solved: int
    inadmissible: int  # inputs outside the true input set (must stay 0)


def initial_state(model, start: Array, goal: Array) -> Array:
    """At rest at `start`, facing the goal (theta where the model has one)."""
    x = np.zeros((len(start), len(model.state_names)))
    x[:, :2] = start
    if "theta" in model.state_names:
        d = goal - start
        x[:, model.state_names.index("theta")] = np.arctan2(d[:, 1], d[:, 0])
    return x


def _nominal(model, x: Array, goal: Array, kp: float, kv: float, polytope: tuple[Array, Array]) -> Array:
    outs = model.output(x[None, :])
    drift, gain = model.output_affine(x[None, :])
    if model.relative_degree == 1:
        desired = -kp * (outs[0][0] - goal)
    else:
        desired = -kp * (outs[0][0] - goal) - kv * outs[1][0]
    u = np.linalg.pinv(gain[0]) @ (desired - drift[0])
    # Scale, do not clip: an input beyond the polytope keeps its direction in y (clipping a
    # unicycle's omega alone would turn it the wrong way round an obstacle).
    A, b = polytope  # the model's, computed once per run
    load = A @ u
    scale = min(1.0, float(np.min(np.where(load > 1e-12, b / np.maximum(load, 1e-12), np.inf))))
    return scale * u


def simulate_models(s, model, duration_s: float | None = None, gamma: float | None = None,
                    kp: float = 1.0, kv: float = 2.0) -> ModelSimResult:
    n = s.n_robots
    start, goal = np.asarray(s.starts, float), np.asarray(s.robots.goal, float)
    gamma = s.control.gamma if gamma is None else gamma
    dt = s.world.physics_dt_s
    per_control = max(1, int(round(1.0 / (s.control.rate_hz * dt))))
    steps = int(round((duration_s or s.duration_s) / dt))
    A_poly, b_poly = model.input_polytope()
    n_obs = sum(1 for o in s.obstacles)
    qp = SafetyQP(len(model.input_names), n - 1 + n_obs + 4, 1.0, polytope=(A_poly, b_poly))
    offset = model.output_offset_m
    margin = s.control.margin if isinstance(s.control.margin, float) else 0.02  # "auto" is the DI's
    d_pair = s.robots.d_safe + 2 * offset + margin
    r_obs = s.robots.r_safe + offset + margin
    lower, upper = np.asarray(s.workspace.lower, float), np.asarray(s.workspace.upper, float)
    boxes = [(np.asarray(o.lower, float), np.asarray(o.upper, float)) for o in s.obstacles if o.kind == "box"]
    circles = [(np.asarray(o.centre, float), float(o.radius)) for o in s.obstacles if o.kind == "circle"]
    monitor = SafetyMonitor.for_scenario(s)
    x = initial_state(model, start, goal)
    u = np.zeros((n, len(model.input_names)))
    top_prev = np.zeros((n, 2))  # each robot's y^(r) of its last update (u_hat as an acceleration)
    ts, xs = [], []
    not_solved = inadmissible = 0
    for k in range(steps):
        if k % per_control == 0:
            outs = model.output(x)
            y = outs[0]
            y_dot = outs[1] if model.relative_degree == 2 else None
            drift, gain = model.output_affine(x)
            if y_dot is None:  # first-order models: y' under the input they hold
                y_dot = drift + np.einsum("nij,nj->ni", gain, u)
            new_u = np.empty_like(u)
            for i in range(n):
                near = [j for j in range(n) if j != i and np.linalg.norm(y[j] - y[i]) <= s.robots.sensing_radius]
                rows_A, rows_b = [], []
                if near:
                    r = pair_rows_for_model(model, x[i], y[near], y_dot[near],
                                            top_prev[near] if model.relative_degree == 2 else None,
                                            d_pair, gamma, share=0.5)
                    rows_A.append(r.A)
                    rows_b.append(r.b)
                for centre, radius in circles:
                    zero = np.zeros((1, 2))
                    r = pair_rows_for_model(model, x[i], centre[None, :], zero, zero, radius + r_obs, gamma)
                    rows_A.append(r.A)
                    rows_b.append(r.b)
                for lo, hi in boxes:
                    r = box_rows_for_model(model, x[i], lo, hi, r_obs, gamma)
                    rows_A.append(r.A)
                    rows_b.append(r.b)
                if s.workspace.walls:
                    for axis in range(2):
                        for wall, sign in ((lower[axis], 1.0), (upper[axis], -1.0)):
                            point = y[i].copy()
                            point[axis] = wall
                            mask = np.zeros((1, 2))
                            mask[0, axis] = 1.0
                            zero = np.zeros((1, 2))
                            r = pair_rows_for_model(model, x[i], point[None, :], zero, zero, r_obs, gamma, moving=mask)
                            rows_A.append(r.A)
                            rows_b.append(r.b)
                A = np.vstack(rows_A)
                b = np.concatenate(rows_b)
                u_nom = _nominal(model, x[i], goal[i], kp, kv, (A_poly, b_poly))
                G = gain[i]
                if G.shape[0] == G.shape[1] and abs(np.linalg.det(G)) > 1e-9:
                    # Solve for w = y' (or y'') = G u: the least change of the output's motion,
                    # not of the raw inputs (whose units differ: with u = [v, omega] the QP
                    # would rather stop than turn, and unicycles freeze in front of obstacles).
                    Ginv = np.linalg.inv(G)
                    qp.set_polytope(A_poly @ Ginv, b_poly)
                    result = qp.solve(G @ u_nom, A @ Ginv, b)
                    result_u = Ginv @ result.u
                else:
                    result = qp.solve(u_nom, A, b)
                    result_u = result.u
                if result.status is QPStatus.SOLVED:
                    new_u[i] = result_u
                else:
                    not_solved += 1
                    new_u[i] = model.brake(x[i:i + 1], 1.0 / s.control.rate_hz)[0]
            u = new_u
            inadmissible += int(np.count_nonzero(~model.admissible(u)))
            drift, gain = model.output_affine(x)
            top_prev = drift + np.einsum("nij,nj->ni", gain, u)
        p = model.position(x)
        monitor.observe(k * dt, p, np.zeros_like(p))  # the input bound is the model's (admissible)
        ts.append(k * dt)
        xs.append(x.copy())
        x = model.step(x, u, dt)
    X = np.asarray(xs)
    return ModelSimResult(np.asarray(ts), X, X[:, :, :2], monitor, not_solved, inadmissible)
