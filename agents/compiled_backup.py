"""Stage 2 of the compiled step under the backup barrier (`control.barrier = "backup"`), compiled.

The rows of agents/barriers/backup.py for double integrators, with the math of
agents/backup.py: each robot brakes along its velocity at alpha (the inscribed radius of its
input polygon) until at rest, and each row is the discrete-time condition

    h(x_{k+1}) >= (1 - backup_gamma T) h(x_k)

over the exact zero-order-hold step, linearised at the sampled braking input u_b
(`dcbf_rows`, with its floor on the slack and its recovery rule for h < 0). The pair barrier is
the least distance of the two braking trajectories (`pair_backup`: the quartic on each piece,
sampled and refined by Newton steps as there), the obstacle barrier the least distance of the
braking segment to each wall, circle and box (`static_backup`). Then the speed limit's row,
the rows at unit gradient and the QP, as in agents/compiled_core.rows_and_qp.

Where the QP has no answer the barrier's own answer is braking (`Backup.on_infeasible`): the
caller (agents/compiled.py) leaves such a robot to the Python pipeline, which makes it.

Equal to the Python rows to rounding (tests/test_compiled_core.py compares the two).
"""

from __future__ import annotations

import numba
import numpy as np

from hocbf_swarm.agents.backup import NEWTON_STEPS, RECOVERY_SHARE, SAMPLES, TINY_M
from hocbf_swarm.agents.compiled_core import _normalised, _solve_rows, _speed_row
from hocbf_swarm.agents.compiled_qp import SOLVED

TINY = 1e-12  # the floor on a distance a normal is divided by, and on f'' for a Newton step (agents/backup.py)


@numba.njit(cache=True)
def _braking(v, alpha, period_s, out):
    """agents/backup.braking_input for one robot, into `out`."""
    d = v.shape[0]
    s = 0.0
    for j in range(d):
        s += v[j] * v[j]
    speed = np.sqrt(s)
    scale = min(alpha, speed / period_s)
    for j in range(d):
        out[j] = 0.0 if speed == 0.0 else -scale * (v[j] / speed)


@numba.njit(cache=True)
def _quartic_piece(a, b, c, lo, hi):
    """The best tau on [lo, hi] of ||a + b tau + c tau^2||^2 (agents/backup._min_quartic, one
    piece): (tau, value)."""
    d = a.shape[0]
    A4, A3, A2, A1, A0, ac = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    for j in range(d):
        A4 += c[j] * c[j]
        A3 += b[j] * c[j]
        A2 += b[j] * b[j]
        ac += a[j] * c[j]
        A1 += a[j] * b[j]
        A0 += a[j] * a[j]
    A3, A2, A1 = 2.0 * A3, A2 + 2.0 * ac, 2.0 * A1
    width = (hi - lo) / (SAMPLES - 1)
    best, f_best = 0, np.inf
    for s in range(SAMPLES):
        t = lo + width * s
        f = (((A4 * t + A3) * t + A2) * t + A1) * t
        if f < f_best:
            best, f_best = s, f
    tau = lo + width * best
    lower, upper = max(tau - width, lo), min(tau + width, hi)
    t = tau
    for _ in range(NEWTON_STEPS):
        f1 = ((4.0 * A4 * t + 3.0 * A3) * t + 2.0 * A2) * t + A1
        f2 = (12.0 * A4 * t + 6.0 * A3) * t + 2.0 * A2
        step = f1 / f2 if f2 > TINY else 0.0
        t = min(max(t - step, lower), upper)
    f_t = (((A4 * t + A3) * t + A2) * t + A1) * t
    if f_t < f_best:
        return t, f_t + A0
    return tau, f_best + A0


@numba.njit(cache=True)
def _pair(p_i, v_i, p_j, v_j, alpha, clearance, coef, grad_p, grad_v):
    """agents/backup.pair_backup for one pair: h, with its gradients in p_i and v_i into grad_p
    and grad_v. coef: a (2, 3, d) workspace (the pieces' a, b, c)."""
    d = p_i.shape[0]
    si, sj = 0.0, 0.0
    for k in range(d):
        si += v_i[k] * v_i[k]
        sj += v_j[k] * v_j[k]
    si, sj = np.sqrt(si), np.sqrt(sj)
    ti, tj = si / alpha, sj / alpha
    i_first = ti <= tj
    for k in range(d):
        ei = v_i[k] / si if si > 0.0 else 0.0
        ej = v_j[k] / sj if sj > 0.0 else 0.0
        coef[0, 0, k] = p_i[k] - p_j[k]
        coef[0, 1, k] = v_i[k] - v_j[k]
        coef[0, 2, k] = -0.5 * alpha * (ei - ej)
        if i_first:
            coef[1, 0, k] = (p_i[k] + v_i[k] * (si / (2 * alpha))) - p_j[k]
            coef[1, 1, k] = -v_j[k]
            coef[1, 2, k] = 0.5 * alpha * ej
        else:
            coef[1, 0, k] = p_i[k] - (p_j[k] + v_j[k] * (sj / (2 * alpha)))
            coef[1, 1, k] = v_i[k]
            coef[1, 2, k] = -0.5 * alpha * ei
    t_lo, t_hi = min(ti, tj), max(ti, tj)
    tau0, f0 = _quartic_piece(coef[0, 0], coef[0, 1], coef[0, 2], 0.0, t_lo)
    tau1, f1 = _quartic_piece(coef[1, 0], coef[1, 1], coef[1, 2], t_lo, t_hi)
    piece, tau = (1, tau1) if f1 < f0 else (0, tau0)
    dist = 0.0
    for k in range(d):
        q = coef[piece, 0, k] + coef[piece, 1, k] * tau + coef[piece, 2, k] * tau ** 2
        grad_p[k] = q
        dist += q * q
    dist = np.sqrt(dist)
    e_w = 0.0
    for k in range(d):
        grad_p[k] = grad_p[k] / max(dist, TINY)
        e_w += (v_i[k] / si if si > 0.0 else 0.0) * grad_p[k]
    safe_speed = si if si > 0.0 else 1.0
    for k in range(d):  # J_i(tau*) n (agents/backup._jacobian_times)
        ei = v_i[k] / si if si > 0.0 else 0.0
        if tau < ti:
            grad_v[k] = tau * grad_p[k] - (alpha * tau ** 2 / (2.0 * safe_speed)) * (grad_p[k] - e_w * ei)
        else:
            grad_v[k] = (si / (2.0 * alpha)) * (grad_p[k] + e_w * ei)
    return dist - clearance


@numba.njit(cache=True)
def _row(h_now, h_after, grad_p, grad_v, u_b, period_s, gamma, share, floor, alpha, A, b, m):
    """agents/backup.dcbf_rows for one row, into A[m], b[m]."""
    d = u_b.shape[0]
    g_ub, g2 = 0.0, 0.0
    for k in range(d):
        A[m, k] = 0.5 * period_s ** 2 * grad_p[k] + period_s * grad_v[k]
        g_ub += A[m, k] * u_b[k]
        g2 += A[m, k] * A[m, k]
    slack = h_after - (1.0 - gamma * period_s) * h_now
    if floor and h_now >= 0.0:
        slack = max(slack, 0.0)
    need = -share * slack
    if h_now < 0.0:
        need = min(need, max(RECOVERY_SHARE * alpha * np.sqrt(g2) - g_ub, 0.0))
    b[m] = g_ub + need


@numba.njit(cache=True)
def _apart(y, p_j, u_b, alpha, A, b, m):
    """A pair's recovery row pushed straight apart (agents/backup.dcbf_rows with `away`):
    A[m] = ||G|| n, b[m] = ||G|| max(RECOVERY_SHARE alpha, n . u_b), n from j's output to y."""
    d = y.shape[0]
    gap2, size2 = 0.0, 0.0
    for k in range(d):
        gap2 += (y[k] - p_j[k]) ** 2
        size2 += A[m, k] * A[m, k]
    if gap2 <= TINY_M * TINY_M:  # no direction: the row along G stays
        return
    gap, size = np.sqrt(gap2), np.sqrt(size2)
    n_ub = 0.0
    for k in range(d):
        n_ub += (y[k] - p_j[k]) / gap * u_b[k]
    for k in range(d):
        A[m, k] = size * ((y[k] - p_j[k]) / gap)
    b[m] = size * max(RECOVERY_SHARE * alpha, n_ub)


@numba.njit(cache=True)
def _box_distance(x, lower, upper, normal):
    """Distance from x to the box, and its unit outward normal into `normal`."""
    d = x.shape[0]
    s = 0.0
    for k in range(d):
        normal[k] = x[k] - min(max(x[k], lower[k]), upper[k])
        s += normal[k] * normal[k]
    dist = np.sqrt(s)
    for k in range(d):
        normal[k] = normal[k] / max(dist, TINY)
    return dist


@numba.njit(cache=True)
def _box_lambda(p, seg, lower, upper, knots, point, normal):
    """agents/backup._closest_on_segment_to_boxes for one box: lambda* of the closest point of
    p + lambda seg (lambda in [0, 1]); knots: a (2d + 2) workspace."""
    d = p.shape[0]
    knots[0], knots[2 * d + 1] = 0.0, 1.0
    for k in range(d):
        for side in range(2):
            edge = lower[k] if side == 0 else upper[k]
            t = (edge - p[k]) / seg[k] if seg[k] != 0.0 else np.inf
            knots[1 + side * d + k] = min(max(t, 0.0), 1.0) if np.isfinite(t) else 0.0
    knots.sort()
    best_lam, best = 0.0, np.inf
    n_knots = 2 * d + 2
    for c in range(2 * n_knots - 1):  # the knots, then each piece's stationary point
        if c < n_knots:
            lam = knots[c]
        else:
            left, right = knots[c - n_knots], knots[c - n_knots + 1]
            mid = 0.5 * (left + right)
            numer, denom = 0.0, 0.0
            for k in range(d):
                x = p[k] + mid * seg[k]
                if x < lower[k] or x > upper[k]:
                    bound = lower[k] if x < lower[k] else upper[k]
                    numer -= (p[k] - bound) * seg[k]
                    denom += seg[k] * seg[k]
            lam = numer / denom if denom > 0.0 else left
            lam = min(max(lam, left), right)
        for k in range(d):
            point[k] = p[k] + lam * seg[k]
        dist = _box_distance(point, lower, upper, normal)
        if dist < best:
            best, best_lam = dist, lam
    return best_lam


@numba.njit(cache=True)
def _segment_grad_v(m, lam, v, speed, reach, grad_p, grad_v):
    """Row m's grad_v = lambda* (ds/dv)^T n along the braking segment s (n = grad_p[m]):
    lambda* reach (n + (n.e) e), e = v / ||v|| (agents/backup.static_backup)."""
    d = v.shape[0]
    e_n = 0.0
    for k in range(d):
        e_n += grad_p[m, k] * (v[k] / speed if speed > 0.0 else 0.0)
    for k in range(d):
        ek = v[k] / speed if speed > 0.0 else 0.0
        grad_v[m, k] = lam * reach * (grad_p[m, k] + e_n * ek)


@numba.njit(cache=True)
def _static(p, v, alpha, walls, lower, upper, box_lower, box_upper, circle_centre, circle_radius, r_safe,
            h, grad_p, grad_v, seg, point, normal, knots):
    """agents/backup.static_backup for one robot: its rows' h and gradients (walls, circles,
    boxes, in that order) into h, grad_p, grad_v; returns how many."""
    d = p.shape[0]
    s = 0.0
    for k in range(d):
        s += v[k] * v[k]
    speed = np.sqrt(s)
    reach = speed / (2.0 * alpha)
    m = 0
    for k in range(d):
        seg[k] = v[k] * reach  # the stop point - p
    if walls:
        for side in range(2):
            for axis in range(d):
                sign = 1.0 if side == 0 else -1.0
                start = p[axis] - lower[axis] if side == 0 else upper[axis] - p[axis]
                end = start + sign * (v[axis] * reach)
                h[m] = min(start, end) - r_safe
                for k in range(d):
                    grad_p[m, k] = 0.0
                grad_p[m, axis] = sign
                _segment_grad_v(m, 1.0 if end < start else 0.0, v, speed, reach, grad_p, grad_v)
                m += 1
    seg2 = 0.0
    for k in range(d):
        seg2 += seg[k] * seg[k]
    for o in range(circle_centre.shape[0]):
        lam = 0.0
        if seg2 > 0.0:
            t = 0.0
            for k in range(d):
                t += (circle_centre[o, k] - p[k]) * seg[k]
            lam = min(max(t / seg2, 0.0), 1.0)
        norm = 0.0
        for k in range(d):
            grad_p[m, k] = p[k] + lam * seg[k] - circle_centre[o, k]
            norm += grad_p[m, k] ** 2
        norm = np.sqrt(norm)
        for k in range(d):
            grad_p[m, k] = grad_p[m, k] / max(norm, TINY)
        h[m] = (norm - circle_radius[o]) - r_safe
        _segment_grad_v(m, lam, v, speed, reach, grad_p, grad_v)
        m += 1
    for o in range(box_lower.shape[0]):
        lam = _box_lambda(p, seg, box_lower[o], box_upper[o], knots, point, normal)
        for k in range(d):
            point[k] = p[k] + lam * seg[k]
        h[m] = _box_distance(point, box_lower[o], box_upper[o], normal) - r_safe
        for k in range(d):
            grad_p[m, k] = normal[k]
        _segment_grad_v(m, lam, v, speed, reach, grad_p, grad_v)
        m += 1
    return m


@numba.njit(cache=True)
def backup_rows_and_qp(Y, V, u0, seg, n_near, Pe, Ve, Uh, margin, share, age, bound, d_safe, r_safe, backup_gamma,
                       auto, forward, period_s, speed_limit, accel_bound, alpha, walls, lower, upper, box_lower,
                       box_upper, circle_centre, circle_radius, normals, offsets, tol, skip, U, status, n_rows, rows_A,
                       rows_b):
    """Stage 2 (module docstring) for every robot r with skip[r] False: U[r], status[r]
    (compiled_qp's SOLVED / INFEASIBLE / FAILED) and its number of rows. `auto` (control.margin
    "auto"): each pair's clearance widened by Backup._clearance now (age, |v_j|) and at the end
    of the step (age + T, |v_j| + its own bound T), `forward` for an estimator that brings j forward
    at its velocity; otherwise d_safe + the estimator's margin, both. rows_A, rows_b: each
    robot's rows as made (compiled_core.rows_and_qp)."""
    B, d = Y.shape
    n_poly = normals.shape[0]
    n_static = (2 * d if walls else 0) + box_lower.shape[0] + circle_centre.shape[0]
    cap = n_static + Pe.shape[0] + n_poly + 1
    A, bb, G, h, weight = np.empty((cap, d)), np.empty(cap), np.empty((cap, d)), np.empty(cap), np.empty(cap)
    h_now, h_after = np.empty(n_static), np.empty(n_static)
    gp_now, gv_now = np.empty((n_static, d)), np.empty((n_static, d))
    gp, gv = np.empty((n_static, d)), np.empty((n_static, d))
    coef, grad_p, grad_v, scratch = np.empty((2, 3, d)), np.empty(d), np.empty(d), np.empty(d)
    u_b, u_j, path, point, normal = np.empty(d), np.empty(d), np.empty(d), np.empty(d), np.empty(d)
    knots = np.empty(2 * d + 2)
    p1, v1, pj1, vj1 = np.empty(d), np.empty(d), np.empty(d), np.empty(d)
    u = np.empty(d)
    half_t2 = 0.5 * period_s ** 2
    for r in range(B):
        if skip[r]:
            continue
        y, v = Y[r], V[r]
        _braking(v, alpha, period_s, u_b)
        for k in range(d):  # x_{k+1} under braking (agents/backup.held)
            p1[k] = y[k] + v[k] * period_s + half_t2 * u_b[k]
            v1[k] = v[k] + u_b[k] * period_s
        m = _static(y, v, alpha, walls, lower, upper, box_lower, box_upper, circle_centre, circle_radius, r_safe,
                    h_now, gp_now, gv_now, path, point, normal, knots)
        _static(p1, v1, alpha, walls, lower, upper, box_lower, box_upper, circle_centre, circle_radius, r_safe,
                h_after, gp, gv, path, point, normal, knots)
        for i in range(m):
            _row(h_now[i], h_after[i], gp[i], gv[i], u_b, period_s, backup_gamma, 1.0, True, alpha, A, bb, i)
        for c in range(n_near[r]):
            row = seg[r] + c
            speed = 0.0
            for k in range(d):
                speed += Ve[row, k] * Ve[row, k]
            speed = np.sqrt(speed)
            if auto:
                now_c = _clearance(d_safe, age[row], speed, bound[row], forward, alpha)
                after_c = _clearance(d_safe, age[row] + period_s, speed + bound[row] * period_s, bound[row],
                                     forward, alpha)
            else:
                now_c = after_c = d_safe + margin[row]
            split = share[row] < 1.0
            if split:  # j keeps its share: it brakes over the step too, else moves with u_hat_j
                _braking(Ve[row], alpha, period_s, u_j)
            else:
                for k in range(d):
                    u_j[k] = Uh[row, k]
            for k in range(d):
                pj1[k] = Pe[row, k] + Ve[row, k] * period_s + half_t2 * u_j[k]
                vj1[k] = Ve[row, k] + u_j[k] * period_s
            h0 = _pair(y, v, Pe[row], Ve[row], alpha, now_c, coef, scratch, grad_v)
            h1 = _pair(p1, v1, pj1, vj1, alpha, after_c, coef, grad_p, grad_v)
            _row(h0, h1, grad_p, grad_v, u_b, period_s, backup_gamma, share[row] if split else 1.0, split, alpha,
                 A, bb, m)
            if h0 < 0.0:
                _apart(y, Pe[row], u_b, alpha, A, bb, m)
            m += 1
        if speed_limit > 0.0:
            _speed_row(v, speed_limit, accel_bound, period_s, alpha, A, bb, m)
            m += 1
        n_rows[r] = m
        if rows_A.shape[0] > 0:  # the rows as made (a guided model's QP in u takes them: agents/compiled_guided.py)
            for i in range(m):
                rows_b[r, i] = bb[i]
                for j in range(d):
                    rows_A[r, i, j] = A[i, j]
        n_unit, verdict = _normalised(A, bb, m, n_static, n_static + n_near[r], tol, G, h, weight)
        status[r] = verdict if verdict != SOLVED else _solve_rows(u0[r], G, h, n_unit, normals, offsets, tol, u)
        for k in range(d):
            U[r, k] = u[k]


@numba.njit(cache=True)
def _clearance(d_safe, age, speed, u_max, forward, alpha):
    """agents/barriers/backup.Backup._clearance: d_safe + the position error of j's state of
    this age + the shift of its braking path a velocity error can make."""
    a = max(age, 0.0)
    pos = (0.0 if forward else speed * a) + 0.5 * u_max * (a * a)
    vel = u_max * a
    return d_safe + pos + vel * (speed + 0.5 * vel) / alpha  # agents/backup.braking_path_shift_m
