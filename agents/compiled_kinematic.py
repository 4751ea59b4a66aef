"""Stage 2 of the compiled step for kinematic robots (relative degree 1): `control.core = "compiled"`.

The robots whose input is a velocity of their planar safety output y, y' = drift + G(x) u
(models/planar.py: the unicycle and the differential drive at their look-ahead point, the omni
robot at its centre), under the thesis's HOCBF or the backup barrier, whose rows at relative
degree 1 are both the first-order condition h' + gamma h >= 0 (agents/barriers/hocbf.py,
agents/barriers/backup.py):

- walls, boxes, circles: A = grad h G, b = -(grad h . drift + gamma h);
- each neighbour j, h = ||y - y_j||^2 - D^2: A = grad h G, b = share (-(grad h . (drift - y_j') +
  gamma h)), D = d_safe + the position error of j's state + its velocity error / gamma + l_j
  (agents/margins.knowledge_errors; a kinematic neighbour's bound, kinematic_error_bound, as
  received). Under the backup barrier a neighbour that keeps its share of the pair stops when it
  must: its velocity and the velocity error's widening leave the row (Backup._stopping_rows);
- `control.speed_limit`: the polygon of agents/speed_limit.speed_rows at relative degree 1; with
  `control.speed_ramp_mps2`, at each robot's own cap (Controller.speed_cap_mps), and a
  neighbour's bound from the speed it shared (agents/margins.kinematic_error_bound).

The nominal input is the model's base-class map (models/base.ModelBase.input_for_output): G^-1
(or G^+ where G is not square) of desired - drift, scaled into the input box. The QP is posed as
agents/controller.Controller._solve poses it: in w = G u where G is square and well conditioned
(the rows' gradients grad h, the input box seen through G^-1), in u otherwise; the same solver and
acceptance rule as the point masses' (agents/compiled_core.py). A robot whose QP has no answer is
left to the Python pipeline (its fallback, or the backup barrier's rest), as there.

Equal to the Python pipeline to rounding (tests/test_compiled_core.py, random swarms of each model).
"""

from __future__ import annotations

import numba
import numpy as np

from hocbf_swarm.agents.compiled_core import _normalised, _solve_rows
from hocbf_swarm.agents.compiled_qp import SOLVED

CONDITION_MAX = 1e3  # agents/controller.CONDITION_MAX
UNIT = 4.0 * np.finfo(np.float64).eps  # agents/qp.unit_rows: rows this close to unit length are kept


@numba.njit(cache=True)
def _input_for_output(G, rhs, box, box_b, out):
    """models/base.ModelBase.input_for_output: u with G u = rhs (G^-1 for a square G, G^+ =
    G^T (G G^T)^-1 otherwise), scaled (not clipped) into the box A u <= b."""
    nu = G.shape[1]
    det = G[0, 0] * G[1, 1] - G[0, 1] * G[1, 0]
    if nu == 2:
        out[0] = (G[1, 1] * rhs[0] - G[0, 1] * rhs[1]) / det
        out[1] = (G[0, 0] * rhs[1] - G[1, 0] * rhs[0]) / det
    else:
        s00, s01, s11 = 0.0, 0.0, 0.0  # G G^T
        for k in range(nu):
            s00 += G[0, k] * G[0, k]
            s01 += G[0, k] * G[1, k]
            s11 += G[1, k] * G[1, k]
        dd = s00 * s11 - s01 * s01
        c0 = (s11 * rhs[0] - s01 * rhs[1]) / dd
        c1 = (s00 * rhs[1] - s01 * rhs[0]) / dd
        for k in range(nu):
            out[k] = G[0, k] * c0 + G[1, k] * c1
    scale = 1.0
    for i in range(box.shape[0]):
        load = 0.0
        for k in range(nu):
            load += box[i, k] * out[k]
        if load > 1e-12:
            scale = min(scale, box_b[i] / load)
    for k in range(nu):
        out[k] *= scale


@numba.njit(cache=True)
def first_order_rows_and_qp(Y, drift, gain, desired, seg, n_near, Pe, Ve, share, age, margin, row_speed_bound,
                            row_ramp, row_offset, d_safe, r_safe, gamma, auto, stops, period_s, speed_caps, sides,
                            output_space, walls, lower, upper, box_lower, box_upper, circle_centre, circle_radius,
                            box, box_b, tol, skip, U, U0, Yd, status, n_rows):
    """Stage 2 (module docstring) for every robot r with skip[r] False: U[r] (the input),
    U0[r] (the nominal input), Yd[r] (y' under U[r]), status[r] and its number of barrier
    rows. `stops`: the backup barrier's rows (a neighbour with share < 1 stops); `auto`:
    control.margin "auto" (the kinematic bound at age + T, with the neighbour's speed ramp
    row_ramp where finite), else each row's estimator `margin`; speed_caps[r] > 0: robot r's
    speed limit (with its speed ramp, the lower of the two: Controller.speed_cap_mps), its
    `sides` rows; `output_space`: the model's
    qp_in_output_space; box, box_b: the input set A u <= b as the model gives it."""
    B = Y.shape[0]
    nu = gain.shape[2]
    n_box = box.shape[0]
    cap = (4 if walls else 0) + box_lower.shape[0] + circle_centre.shape[0] + Pe.shape[0] + sides + n_box
    A = np.empty((cap, nu))
    bb = np.empty(cap)
    Gn = np.empty((cap, nu))
    h = np.empty(cap)
    weight = np.empty(cap)
    grad = np.empty((cap, 2))
    normals = np.empty((n_box, nu))
    offsets = np.empty(n_box)
    w0 = np.empty(nu)
    w = np.empty(nu)
    rhs = np.empty(2)
    inv = np.empty((2, 2))
    speed_cos = np.cos(np.pi / max(sides, 1))
    for r in range(B):
        if skip[r]:
            continue
        y, dr, G = Y[r], drift[r], gain[r]
        for j in range(2):
            rhs[j] = desired[r, j] - dr[j]
        _input_for_output(G, rhs, box, box_b, U0[r])
        m = 0
        if walls:  # e = [y - lower, upper - y], h = e|e| - r^2, grad = 2|e| (+-axis)
            for side in range(2):
                for axis in range(2):
                    e = y[axis] - lower[axis] if side == 0 else upper[axis] - y[axis]
                    ae = abs(e)
                    hv = e * ae - r_safe * r_safe
                    grad[m, 0] = 0.0
                    grad[m, 1] = 0.0
                    grad[m, axis] = 2.0 * ae if side == 0 else -(2.0 * ae)
                    bb[m] = -(grad[m, 0] * dr[0] + grad[m, 1] * dr[1] + gamma * hv)
                    m += 1
        for o in range(box_lower.shape[0]):  # (3.39) through the closest point
            hv = 0.0
            for j in range(2):
                e = y[j] - min(max(y[j], box_lower[o, j]), box_upper[o, j])
                hv += e * e
                grad[m, j] = 2.0 * e
            hv -= r_safe * r_safe
            bb[m] = -(grad[m, 0] * dr[0] + grad[m, 1] * dr[1] + gamma * hv)
            m += 1
        for o in range(circle_centre.shape[0]):
            hv = 0.0
            for j in range(2):
                e = y[j] - circle_centre[o, j]
                hv += e * e
                grad[m, j] = 2.0 * e
            hv -= (circle_radius[o] + r_safe) ** 2
            bb[m] = -(grad[m, 0] * dr[0] + grad[m, 1] * dr[1] + gamma * hv)
            m += 1
        n_static = m
        for c in range(n_near[r]):  # h' + gamma h >= 0 for each neighbour, D widened by its stale state
            row = seg[r] + c
            if auto:  # kinematic_error_bound at age + T, as received
                speed = np.sqrt(Ve[row, 0] * Ve[row, 0] + Ve[row, 1] * Ve[row, 1])
                ag = max(age[row] + period_s, 0.0)
                if row_ramp[row] < np.inf:
                    pos_err = min(row_speed_bound[row], speed + 0.5 * row_ramp[row] * ag) * ag
                    vel_err = speed + min(row_speed_bound[row], speed + row_ramp[row] * ag)
                else:
                    pos_err = row_speed_bound[row] * ag
                    vel_err = speed + row_speed_bound[row]
            else:
                pos_err, vel_err = margin[row], 0.0
            split = stops and share[row] < 1.0
            D = d_safe + pos_err + (0.0 if split else vel_err / gamma) + row_offset[row]
            hv, free = 0.0, 0.0
            for j in range(2):
                dp = y[j] - Pe[row, j]
                hv += dp * dp
                grad[m, j] = 2.0 * dp
                free += 2.0 * dp * (dr[j] - (0.0 if split else Ve[row, j]))
            hv -= D * D
            bb[m] = share[row] * -(free + gamma * hv)
            m += 1
        n_pairs = m - n_static
        n_speed = sides if speed_caps[r] > 0.0 else 0
        for k in range(n_speed):  # agents/speed_limit.speed_rows at relative degree 1
            a = 2.0 * np.pi * k / sides
            ca, sa = np.cos(a), np.sin(a)
            grad[m, 0] = -ca
            grad[m, 1] = -sa
            bb[m] = ca * dr[0] + sa * dr[1] - speed_caps[r] * speed_cos
            m += 1
        n_rows[r] = m
        in_w = False
        if nu == 2 and output_space:  # agents/controller.Controller._output_space
            det = G[0, 0] * G[1, 1] - G[0, 1] * G[1, 0]
            frob = G[0, 0] ** 2 + G[0, 1] ** 2 + G[1, 0] ** 2 + G[1, 1] ** 2
            in_w = abs(det) > frob / CONDITION_MAX
            if in_w:
                inv[0, 0], inv[0, 1] = G[1, 1] / det, -G[0, 1] / det
                inv[1, 0], inv[1, 1] = -G[1, 0] / det, G[0, 0] / det
        for i in range(m):  # the rows in the QP's variables: grad h in w, grad h G in u
            for k in range(nu):
                if in_w:
                    A[i, k] = grad[i, k]
                else:
                    A[i, k] = grad[i, 0] * G[0, k] + grad[i, 1] * G[1, k]
        for i in range(n_box):  # the input box in the QP's variables, at unit normals (agents/qp.unit_rows)
            s = 0.0
            for k in range(nu):
                normals[i, k] = box[i, 0] * inv[0, k] + box[i, 1] * inv[1, k] if in_w else box[i, k]
                s += normals[i, k] * normals[i, k]
            norm = np.sqrt(s)
            offsets[i] = box_b[i]
            if in_w or abs(norm - 1.0) > UNIT:
                for k in range(nu):
                    normals[i, k] /= norm
                offsets[i] = box_b[i] / norm
        for k in range(nu):
            w0[k] = U0[r, k]
        if in_w:
            for k in range(2):
                w0[k] = G[k, 0] * U0[r, 0] + G[k, 1] * U0[r, 1]
        k_rows, verdict = _normalised(A, bb, m, n_static, n_static + n_pairs, tol, Gn, h, weight)
        status[r] = verdict if verdict != SOLVED else _solve_rows(w0, Gn, h, k_rows, normals, offsets, tol, w)
        for k in range(nu):
            U[r, k] = w[k]
        if in_w:
            U[r, 0] = inv[0, 0] * w[0] + inv[0, 1] * w[1]
            U[r, 1] = inv[1, 0] * w[0] + inv[1, 1] * w[1]
        for j in range(2):
            s = dr[j]
            for k in range(nu):
                s += G[j, k] * U[r, k]
            Yd[r, j] = s
