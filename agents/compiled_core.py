"""The controller's step for a batch of point masses, compiled (numba): `control.core = "compiled"`.

The same stages as the Python pipeline (agents/batch.py, agents/controller.py), for double
integrators under the thesis's HOCBF (agents/barriers/hocbf.py) with a built-in estimator
(agents/estimators.py), in two calls over the whole batch (stage 1 serves kinematic robots
too, whose stage 2 is agents/compiled_kinematic.py's):

1. `neighbours_and_nominal`: per robot, the peers within R, nearest first (ties by id); their
   estimates (`last`, `zero`, `split`, `robust`, `predict`, `split_predict`); the PD nominal
   (3.43) and the keep-right sidestep (agents/nominal.keep_right_biases) on the estimates;
2. `rows_and_qp`: the rows of the walls, boxes and circles (3.40) and of the neighbours (3.41),
   at unit gradient, the input polygon, the QP (agents/compiled_qp.py), the acceptance rule of
   agents/qp.PolytopeQP.satisfies (agents/compiled_backup.backup_rows_and_qp: the same under the
   backup barrier).

Between them the caller applies the deadlock breaker (Python, per robot, stateful). A robot the
kernels cannot answer is flagged and the Python pipeline answers it (agents/compiled.py): a cap
on the neighbours in effect, a neighbour silent beyond network.neighbour_timeout (stage 1), an
infeasible or failed QP, whose fallback is the Python one (stage 2).

Equal to the Python pipeline to rounding, not to the bit (sums in another order, another QP
method): tests/test_compiled_core.py compares the two on random states, and its runs have
pinned trajectories of their own.
"""

from __future__ import annotations

import numba
import numpy as np

from hocbf_swarm.agents.compiled_qp import FAILED, INFEASIBLE, SOLVED, solve_qp, solve_relaxed

# estimator codes (agents/compiled.ESTIMATOR_CODES maps the names)
LAST, ZERO, SPLIT, ROBUST, PREDICT, SPLIT_PREDICT = range(6)
OK, CAPPED, SILENT = 0, 1, 2  # stage 1's flags
ZERO_ROW = 1e-12  # a row whose gradient is shorter than this has none (agents/qp.PolytopeQP._normalise)


@numba.njit(cache=True)
def neighbours_and_nominal(Y, V, goals, targets, seg, P, PV, PU, stamp, ids, accel_bounds, kinematic_speeds,
                           kinematic_ramps, now, radius, timeout, estimator, cap, kp, kv, keep_gain, keep_radius,
                           d_safe, order, n_near, candidates, flags, Pe, Ve, Uh, margin, share, age, bound, nominal,
                           sidestep):
    """Stage 1 (module docstring) for robots r < B. Robot r's peers are rows seg[r]:seg[r+1] of
    P, PV, PU, stamp, ids; its chosen ones go, nearest first, into order[seg[r]:seg[r] +
    n_near[r]] (row numbers) and their estimates into the same rows of Pe, Ve, Uh, margin,
    share, age, and its acceleration bound into bound. nominal[r]: the PD's y^(r) towards
    targets[r] (the goal where the output is when the centre is there; V = 0 for a kinematic
    robot: its first-order form); sidestep[r]: the keep-right sidestep towards goals[r] (zero
    without one). A neighbour j with a finite kinematic_speeds[j] (a kinematic robot,
    agents/neighbours.py) is placed where its state says it was, its estimator's margin, where
    it brings states forward, S_j a, or with a finite speed ramp kinematic_ramps[j] (rho_j),
    min(S_j, s_j + rho_j a / 2) a, s_j its shared speed (agents/margins.kinematic_error_bound)."""
    B, d = Y.shape
    dist = np.empty(P.shape[0])
    for r in range(B):
        a, b = seg[r], seg[r + 1]
        n = 0
        for k in range(a, b):
            s = 0.0
            for j in range(d):
                e = P[k, j] - Y[r, j]
                s += e * e
            dist[k] = np.sqrt(s)
            if dist[k] <= radius:  # insertion by (distance, id)
                pos = a + n
                while pos > a and (dist[order[pos - 1]] > dist[k]
                                   or (dist[order[pos - 1]] == dist[k] and ids[order[pos - 1]] > ids[k])):
                    order[pos] = order[pos - 1]
                    pos -= 1
                order[pos] = k
                n += 1
        candidates[r] = n
        n_near[r] = n
        flags[r] = OK
        if cap >= 0 and n > cap:
            flags[r] = CAPPED
        for j in range(d):  # the PD (3.43): -kp (y - goal) - kv y'
            nominal[r, j] = -kp * (Y[r, j] - targets[r, j]) - kv * V[r, j]
            sidestep[r, j] = 0.0
        for c in range(n):
            k = order[a + c]
            row = a + c
            if now[r] - stamp[k] > timeout:
                flags[r] = SILENT
            ag = max(0.0, now[r] - stamp[k])
            age[row] = ag
            u_max = accel_bounds[ids[k]]
            bound[row] = u_max
            forward = estimator == PREDICT or estimator == SPLIT_PREDICT
            kinematic = kinematic_speeds[ids[k]] < np.inf
            for j in range(d):
                Pe[row, j] = P[k, j] + PV[k, j] * ag if forward and not kinematic else P[k, j]
                Ve[row, j] = PV[k, j]
                Uh[row, j] = PU[k, j] if estimator == LAST or estimator == PREDICT else 0.0
            margin[row] = 0.0
            if forward:
                margin[row] = kinematic_speeds[ids[k]] * ag if kinematic else 0.5 * u_max * (ag * ag)
                ramp = kinematic_ramps[ids[k]]
                if kinematic and ramp < np.inf:
                    s = 0.0
                    for j in range(d):
                        s += PV[k, j] * PV[k, j]
                    margin[row] = min(kinematic_speeds[ids[k]], np.sqrt(s) + 0.5 * ramp * ag) * ag
            share[row] = 0.5 if estimator == SPLIT or estimator == SPLIT_PREDICT else 1.0
            if estimator == ROBUST:  # u_max towards robot r, from where j was
                s = 0.0
                for j in range(d):
                    s += (Y[r, j] - P[k, j]) ** 2
                norm = np.sqrt(s)
                for j in range(d):
                    Uh[row, j] = 0.0 if norm == 0.0 else u_max * (Y[r, j] - P[k, j]) / norm
        if keep_gain > 0.0 and n > 0:
            _add_sidestep(Y[r], goals[r], Pe, a, n, keep_gain, keep_radius, d_safe, sidestep[r])


@numba.njit(cache=True)
def _add_sidestep(y, goal, Pe, a, n, gain, radius, d_safe, out):
    """agents/nominal.keep_right_biases for one robot, into `out` (zero on entry)."""
    d = y.shape[0]
    reach = 0.0
    for j in range(d):
        reach += (goal[j] - y[j]) ** 2
    reach = np.sqrt(reach)
    bx, by = 0.0, 0.0
    for c in range(n):
        s, ahead = 0.0, 0.0
        for j in range(d):
            e = Pe[a + c, j] - y[j]
            s += e * e
            ahead += e * (goal[j] - y[j])
        dist = np.sqrt(s)
        if not (ahead > 0.0 and dist < reach):
            continue
        weight = min(max((radius - dist) / max(radius - d_safe, 1e-9), 0.0), 1.0)
        scale = max(dist, 1e-9)
        bx += weight * ((Pe[a + c, 1] - y[1]) / scale)
        by += weight * (-(Pe[a + c, 0] - y[0]) / scale)
    out[0] += gain * bx
    out[1] += gain * by


@numba.njit(cache=True)
def rows_and_qp(Y, V, u0, seg, n_near, Pe, Ve, Uh, margin, share, age, bound, d_safe, r_safe, gamma, auto, forward,
                period_s, speed_limit, accel_bound, brake_accel, walls, lower, upper, box_lower, box_upper,
                circle_centre, circle_radius, normals, offsets, tol, relax, skip, U, status, n_rows, relaxed, rows_A,
                rows_b):
    """Stage 2 (module docstring) for every robot r with skip[r] False: U[r], status[r]
    (compiled_qp's SOLVED / INFEASIBLE / FAILED) and its number of barrier rows. Where the QP
    has no answer and `relax` (control.fallback "relaxed"), U[r] is the least-violation input
    (walls and obstacles weigh STATIC_ROW_WEIGHT times a neighbour: agents/controller.py) and
    relaxed[r] is True; False leaves the robot to the Python fallback. `auto` (control.margin
    "auto"): each pair's D widened by the bound on its neighbour's state error at age + T
    (agents/margins.state_error_bound, `forward` for an estimator that brings it forward at its
    velocity) instead of the estimator's margin; speed_limit > 0: the row of
    agents/speed_limit.speed_rows at relative degree 2, last, weighed as a wall. rows_A, rows_b
    of a robot r: its rows A u >= b as made, before they are normalised (left alone where
    rows_A has no robot: shape (0, 0, d))."""
    B, d = Y.shape
    n_poly = normals.shape[0]
    cap = (2 * d if walls else 0) + box_lower.shape[0] + circle_centre.shape[0] + Pe.shape[0] + n_poly + 1
    A = np.empty((cap, d))
    bb = np.empty(cap)
    G = np.empty((cap, d))
    h = np.empty(cap)
    weight = np.empty(cap)
    u = np.empty(d)
    g2 = gamma * gamma
    for r in range(B):
        if skip[r]:
            continue
        y, v = Y[r], V[r]
        m = 0
        if walls:  # e = [y - lower, upper - y]: h = e|e| - r^2 (agents/hocbf.wall_barrier)
            for side in range(2):
                for axis in range(d):
                    e = y[axis] - lower[axis] if side == 0 else upper[axis] - y[axis]
                    e_dot = v[axis] if side == 0 else -v[axis]
                    ae = abs(e)
                    hv = e * ae - r_safe * r_safe
                    h_dot = 2.0 * ae * e_dot
                    drift = 2.0 * np.sign(e) * e_dot * e_dot
                    for j in range(d):
                        A[m, j] = 0.0
                    A[m, axis] = 2.0 * ae if side == 0 else -2.0 * ae
                    bb[m] = -(drift + 2.0 * gamma * h_dot + g2 * hv)
                    m += 1
        for o in range(box_lower.shape[0]):  # (3.39) through the closest point
            hv, h_dot, drift = -r_safe * r_safe, 0.0, 0.0
            for j in range(d):
                q = min(max(y[j], box_lower[o, j]), box_upper[o, j])
                e = y[j] - q
                hv += e * e
                h_dot += 2.0 * e * v[j]
                if y[j] < box_lower[o, j] or y[j] > box_upper[o, j]:
                    drift += 2.0 * v[j] * v[j]
                A[m, j] = 2.0 * e
            bb[m] = -(drift + 2.0 * gamma * h_dot + g2 * hv)
            m += 1
        for o in range(circle_centre.shape[0]):  # (3.30)
            rr = circle_radius[o] + r_safe
            hv, h_dot, drift = -rr * rr, 0.0, 0.0
            for j in range(d):
                e = y[j] - circle_centre[o, j]
                hv += e * e
                h_dot += 2.0 * e * v[j]
                drift += 2.0 * v[j] * v[j]
                A[m, j] = 2.0 * e
            bb[m] = -(drift + 2.0 * gamma * h_dot + g2 * hv)
            m += 1
        for c in range(n_near[r]):  # (3.41) with u_hat_j, D = d_safe + the estimator's margin
            row = seg[r] + c
            if auto:  # the error bound at age + T: speed a + u_max a^2 / 2 (none) or u_max a^2 / 2, and u_max a
                a = max(age[row] + period_s, 0.0)
                speed = 0.0
                for j in range(d):
                    speed += Ve[row, j] * Ve[row, j]
                pos = (0.0 if forward else np.sqrt(speed) * a) + 0.5 * bound[row] * (a * a)
                D = d_safe + pos + bound[row] * a / gamma
            else:
                D = d_safe + margin[row]
            hv, h_dot, drift, term = -D * D, 0.0, 0.0, 0.0
            for j in range(d):
                dp = y[j] - Pe[row, j]
                dv = v[j] - Ve[row, j]
                hv += dp * dp
                h_dot += 2.0 * dp * dv
                drift += 2.0 * dv * dv
                A[m, j] = 2.0 * dp
                term += 2.0 * dp * Uh[row, j]
            bb[m] = share[row] * -(drift + 2.0 * gamma * h_dot + g2 * hv) + term
            m += 1
        n_static = m - n_near[r]
        if speed_limit > 0.0:
            _speed_row(v, speed_limit, accel_bound, period_s, brake_accel, A, bb, m)
            m += 1
        n_rows[r] = m
        if rows_A.shape[0] > 0:  # the rows as made (a guided model's QP in u takes them: agents/compiled_guided.py)
            for i in range(m):
                rows_b[r, i] = bb[i]
                for j in range(d):
                    rows_A[r, i, j] = A[i, j]
        k, verdict = _normalised(A, bb, m, n_static, n_static + n_near[r], tol, G, h, weight)
        status[r] = verdict if verdict != SOLVED else _solve_rows(u0[r], G, h, k, normals, offsets, tol, u)
        relaxed[r] = False
        if status[r] != SOLVED and relax and verdict != FAILED:
            relaxed[r] = solve_relaxed(u0[r], G, h, weight, k, normals, offsets, u)
            if relaxed[r]:  # inside the true polygon, or no answer (agents/qp_exact.ExactRelaxedQP)
                for i in range(normals.shape[0]):
                    s = 0.0
                    for j in range(d):
                        s += normals[i, j] * u[j]
                    if not s <= offsets[i]:
                        relaxed[r] = False
        for j in range(d):
            U[r, j] = u[j]


@numba.njit(cache=True)
def _speed_row(v, speed_limit, accel_bound, period_s, brake_accel, A, b, m):
    """Row m of agents/speed_limit.speed_rows at relative degree 2: h = v_lim^2 - (a_max T)^2 -
    |y'|^2 over the held step, the slowing it asks for capped at what braking gives."""
    d = v.shape[0]
    speed2 = 0.0
    for j in range(d):
        speed2 += v[j] * v[j]
    hv = speed_limit * speed_limit - (accel_bound * period_s) ** 2 - speed2
    slowing = -hv / period_s
    if slowing > 0.0 and np.isfinite(brake_accel):
        slowing = min(slowing, 2.0 * np.sqrt(speed2) * brake_accel)
    for j in range(d):
        A[m, j] = -2.0 * v[j]
    b[m] = 0.0 + slowing


STATIC_ROW_WEIGHT = 100.0  # agents/controller.STATIC_ROW_WEIGHT


@numba.njit(cache=True)
def _normalised(A, b, m, n_static, n_weighed, tol, G, h, weight):
    """The m rows A u >= b at unit gradient into G, h (rows without a gradient left out), each
    with its weight in the relaxed fallback (STATIC_ROW_WEIGHT before n_static and from
    n_weighed on: walls, obstacles and limits; 1 for a neighbour); returns (how many, SOLVED), or with INFEASIBLE (a
    row without a gradient asks for more than tol: agents/qp.PolytopeQP._zero_row_infeasible)
    or FAILED (a NaN row, which nothing meets)."""
    d = A.shape[1]
    k = 0
    infeasible = False
    for i in range(m):
        s = 0.0
        for j in range(d):
            s += A[i, j] * A[i, j]
        norm = np.sqrt(s)
        if not norm == norm:
            return k, FAILED
        if norm <= ZERO_ROW:
            if b[i] > tol:
                infeasible = True
            continue
        for j in range(d):
            G[k, j] = A[i, j] / norm
        h[k] = b[i] / norm
        weight[k] = STATIC_ROW_WEIGHT if i < n_static or i >= n_weighed else 1.0
        k += 1
    return k, INFEASIBLE if infeasible else SOLVED


@numba.njit(cache=True)
def _solve_rows(u0, G, h, k, normals, offsets, tol, u):
    """The QP of the k rows G u >= h and the polygon N u <= offsets (appended to G, h after
    them), and its acceptance rule (agents/qp.PolytopeQP.satisfies)."""
    d = u0.shape[0]
    m = k
    for i in range(normals.shape[0]):  # the polygon, shrunk by the acceptance tolerance
        for j in range(d):
            G[m, j] = -normals[i, j]
        h[m] = -(offsets[i] - tol)
        m += 1
    result = solve_qp(u0, G, h, m, u)
    if result != SOLVED:
        return result
    for i in range(m):  # every row to tol; on the polygon's h - tol = -offset: the true polygon
        s = 0.0
        for j in range(d):
            s += G[i, j] * u[j]
        if not s >= h[i] - tol:
            return FAILED
    return SOLVED
