"""The QP in u of the dynamic unicycle, compiled: `control.core = "compiled"`.

The dynamic unicycle (models/planar.DynamicUnicycle: p'' = G u, G = [e, s e_perp], singular at
rest) is a guided model (agents/controller.Controller.guided_nominal): its barrier rows are made
once in y'' (with G = I, by the point masses' stage 2: agents/compiled_core.rows_and_qp or
agents/compiled_backup.backup_rows_and_qp, which also solve the guide's QP, the safe y'' nearest
the nominal's), and then

- the nominal input is the model's map of the guide's answer w: a = e . w, omega = e_perp . w /
  max(|s|, turn_speed_floor), scaled (not clipped) into the input box
  (DynamicUnicycle.output_to_input, models/base.ModelBase.input_for_output);
- the QP in u: the rows in y'' taken to u (A G, b: y'' = G u, no drift), the model's own speed
  row (h = s_max^2 - s^2, -2 s a >= -gamma h), the speed limit's row at relative degree 2 if
  set (agents/speed_limit.speed_rows), the input box; min ||u - u_nom||^2 (agents/controller.py,
  `Controller.finish`).

A robot whose QP here has no answer is left to the Python pipeline, as the others' are.
Equal to the Python pipeline to rounding (tests/test_compiled_core.py).
"""

from __future__ import annotations

import numba
import numpy as np

from hocbf_swarm.agents.compiled_core import _normalised, _solve_rows, _speed_row
from hocbf_swarm.agents.compiled_qp import FAILED, INFEASIBLE, SOLVED

BACKUP = 3  # beside compiled_qp's SOLVED, INFEASIBLE, FAILED: braking met every row (QPStatus.BACKUP)


@numba.njit(cache=True)
def guided_qp(X, heading, gain, W, rows_A, rows_b, n_rows_w, gamma, s_max, turn_floor, speed_limit, accel_bound,
              period_s, brake_accel, backup, V, box, box_b, tol, skip, U, U0, status, n_rows):
    """The QP in u (module docstring) for every robot r with skip[r] False: U[r], U0[r] (the
    nominal input), status[r] and its number of rows. X: the states [p, theta, s]; heading[r]:
    [e, e_perp] as rows; gain[r]: G; W[r]: the guide's answer; rows_A[r, :n_rows_w[r]],
    rows_b[r]: the barrier's rows in y''; V[r]: y' = s e. `backup` (the backup barrier): where
    the QP is infeasible, braking straight (a = -sign(s) min(a_max, |s| / T), omega = 0: the
    model's `brake`) is the answer, status BACKUP where it meets every row and the box
    (Backup.on_infeasible), else the QP's status."""
    B = X.shape[0]
    cap = rows_A.shape[1] + 2 + box.shape[0]
    A = np.empty((cap, 2))
    bb = np.empty(cap)
    Gn = np.empty((cap, 2))
    h = np.empty(cap)
    weight = np.empty(cap)
    u = np.empty(2)
    for r in range(B):
        if skip[r]:
            continue
        s = X[r, 3]
        e, e_perp, G, w = heading[r, 0], heading[r, 1], gain[r], W[r]
        U0[r, 0] = e[0] * w[0] + e[1] * w[1]
        U0[r, 1] = (e_perp[0] * w[0] + e_perp[1] * w[1]) / max(abs(s), turn_floor)
        scale = 1.0
        for i in range(box.shape[0]):
            load = box[i, 0] * U0[r, 0] + box[i, 1] * U0[r, 1]
            if load > 1e-12:
                scale = min(scale, box_b[i] / max(load, 1e-12))
        U0[r, 0] *= scale
        U0[r, 1] *= scale
        m = n_rows_w[r]
        for i in range(m):  # y'' = G u
            bb[i] = rows_b[r, i]
            for k in range(2):
                A[i, k] = rows_A[r, i, 0] * G[0, k] + rows_A[r, i, 1] * G[1, k]
        n_barrier = m
        A[m, 0] = -2.0 * s  # the model's own row
        A[m, 1] = 0.0
        bb[m] = -gamma * (s_max * s_max - s * s)
        m += 1
        if speed_limit > 0.0:  # in y'', then through G
            _speed_row(V[r], speed_limit, accel_bound, period_s, brake_accel, A, bb, m)
            a0, a1 = A[m, 0], A[m, 1]
            A[m, 0] = a0 * G[0, 0] + a1 * G[1, 0]
            A[m, 1] = a0 * G[0, 1] + a1 * G[1, 1]
            m += 1
        n_rows[r] = m
        k_rows, verdict = _normalised(A, bb, m, 0, n_barrier, tol, Gn, h, weight)
        status[r] = verdict if verdict != SOLVED else _solve_rows(U0[r], Gn, h, k_rows, box, box_b, tol, u)
        if status[r] == INFEASIBLE and backup:  # (FAILED, a degenerate set: the Python pipeline's)
            u[0] = -np.sign(s) * min(brake_accel, abs(s) / period_s)
            u[1] = 0.0
            met = verdict != FAILED  # a NaN row meets nothing
            for i in range(k_rows):  # agents/qp.PolytopeQP.satisfies: the rows at unit gradient to tol
                if not Gn[i, 0] * u[0] + Gn[i, 1] * u[1] >= h[i] - tol:
                    met = False
            for i in range(box.shape[0]):  # and the true box
                if not box[i, 0] * u[0] + box[i, 1] * u[1] <= box_b[i]:
                    met = False
            if met:
                status[r] = BACKUP
        U[r, 0] = u[0]
        U[r, 1] = u[1]
