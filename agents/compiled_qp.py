"""The controller's QP (3.42) for 2 or 3 inputs, compiled (numba): `control.core = "compiled"`.

    min_u ||u - u0||^2   s.t.   g_k . u >= h_k   (k < m: the barrier rows at unit gradient,
                                                   then the input polytope as -n . u >= -(a - tol))

solved exactly by the dual active-set method of Goldfarb and Idnani (1983) with the identity
Hessian: start at the unconstrained optimum u0 and add the most violated row; the step that
makes it active moves u in the projection z of its normal onto the null space of the active
normals (u - u0 = sum of lambda_j g_j stays true) and, where a multiplier would go negative
first, drops that row instead. The distance to u0 grows strictly with each added row, so no
working set repeats and it ends in at most a few steps here (at most d rows active); a row
whose normal lies in the active span and whose multipliers cannot pay for it proves the rows
infeasible. The answer is the exact optimum of its final working set, to rounding, as DAQP's is
(agents/qp_exact.py): tests/test_compiled_core.py checks the two on 10,000 random problems.

Why a kernel of its own rather than DAQP: it is called for a whole batch of robots in one call
from the compiled step (agents/compiled_core.py), without a Python object per problem.
"""

from __future__ import annotations

import numba
import numpy as np

SOLVED, INFEASIBLE, FAILED = 0, 1, 2
VIOLATION = 1e-12  # a row is added when it is violated by more than this (rows at unit gradient)
MAX_STEPS = 200  # far above what <= 3 active rows need; reaching it is FAILED, never an answer


@numba.njit(cache=True)
def _multipliers_and_step(G, active, n_active, g, r, z, M):
    """r = (N^T N)^-1 N^T g and z = g - N r for the active normals N = G[active[:n]] (n <= 3),
    by Gaussian elimination with partial pivoting on the n x n normal equations, in the
    caller's 3 x 4 workspace M (its n x (n + 1) block is written before it is read). Returns
    False where a pivot is 0: normals so nearly parallel that their Gram matrix rounds to a
    singular one (|z| above the 1e-8 test, an angle ~1e-8 apart), which the caller reports as
    FAILED rather than divide by it."""
    d = g.shape[0]
    n = n_active
    for a in range(n):
        ra = active[a]
        for b in range(n):
            rb = active[b]
            s = 0.0
            for k in range(d):
                s += G[ra, k] * G[rb, k]
            M[a, b] = s
        s = 0.0
        for k in range(d):
            s += G[ra, k] * g[k]
        M[a, n] = s
    for col in range(n):
        piv = col
        for row in range(col + 1, n):
            if abs(M[row, col]) > abs(M[piv, col]):
                piv = row
        if piv != col:
            for k in range(n + 1):
                M[col, k], M[piv, k] = M[piv, k], M[col, k]
        if M[col, col] == 0.0:
            return False
        for row in range(col + 1, n):
            f = M[row, col] / M[col, col]
            for k in range(col, n + 1):
                M[row, k] -= f * M[col, k]
    for row in range(n - 1, -1, -1):
        s = M[row, n]
        for k in range(row + 1, n):
            s -= M[row, k] * r[k]
        r[row] = s / M[row, row]
    for k in range(d):
        s = g[k]
        for a in range(n):
            s -= G[active[a], k] * r[a]
        z[k] = s
    return True


@numba.njit(cache=True)
def solve_qp(u0, G, h, m, u):
    """min ||u - u0||^2 s.t. G[:m] u >= h[:m] (module docstring), into `u`; returns SOLVED,
    INFEASIBLE or FAILED. Rows with h = -inf are no rows."""
    d = u0.shape[0]
    for k in range(d):
        u[k] = u0[k]
    active = np.empty(3, dtype=np.int64)
    lam = np.zeros(4)
    r = np.zeros(3)
    z = np.zeros(3)
    M = np.zeros((3, 4))
    n_active = 0
    for _ in range(MAX_STEPS):
        worst, p = -VIOLATION, -1
        for k in range(m):
            s = -h[k]
            for j in range(d):
                s += G[k, j] * u[j]
            if s < worst:
                worst, p = s, k
        if p < 0:
            return SOLVED
        g = G[p]
        lam_p = 0.0
        while True:
            if not _multipliers_and_step(G, active, n_active, g, r, z, M):
                return FAILED
            zz = 0.0
            for k in range(d):
                zz += z[k] * z[k]
            full = np.inf
            if zz > 1e-16:  # |z| > 1e-8 for rows of unit gradient: else in the active span
                s = h[p]
                for k in range(d):
                    s -= g[k] * u[k]
                full = s / zz
            partial, drop = np.inf, -1
            for a in range(n_active):
                if r[a] > 1e-14 and lam[a] / r[a] < partial:
                    partial, drop = lam[a] / r[a], a
            if full == np.inf and drop < 0:
                return INFEASIBLE
            t = min(full, partial)
            if full < np.inf:
                for k in range(d):
                    u[k] += t * z[k]
            for a in range(n_active):
                lam[a] -= t * r[a]
            lam_p += t
            if t == full:
                if n_active >= d:  # z was not ~0 with d rows active: only by rounding
                    return FAILED
                active[n_active] = p
                lam[n_active] = lam_p
                n_active += 1
                break
            for a in range(drop, n_active - 1):  # the blocking row leaves the working set
                active[a] = active[a + 1]
                lam[a] = lam[a + 1]
            n_active -= 1
    return FAILED


NOMINAL_WEIGHT = 1e-4  # agents/qp_exact.ExactRelaxedQP's w
POLYTOPE_SHRINK = 1e-4  # its polytope: N u <= a - this
RELAXED_STEPS = 50


@numba.njit(cache=True)
def _relaxed_value(u, u0, G, h, c, m):
    d = u0.shape[0]
    f = 0.0
    for j in range(d):
        f += NOMINAL_WEIGHT * (u[j] - u0[j]) ** 2
    for k in range(m):
        s = h[k]
        for j in range(d):
            s -= G[k, j] * u[j]
        if s > 0.0:
            f += c[k] * s * s
    return f


@numba.njit(cache=True)
def solve_relaxed(u0, G, h, c, m, normals, offsets, u):
    """The least-violation input of agents/qp_exact.ExactRelaxedQP, into `u`: with the slacks
    at their optimum s_k = max(0, h_k - g_k . u) the problem is

        min_u  w ||u - u0||^2 + sum_k c_k max(0, h_k - g_k . u)^2   s.t.  N u <= a - 1e-4,

    convex and piecewise quadratic in u. Each step takes the rows violated at u, minimises
    that piece's quadratic over the polygon (Cholesky of its Hessian, then `solve_qp` on the
    whitened variables), and moves there, halving the step while it does not lower the
    objective; it ends when the minimiser violates the same rows (then it is the optimum:
    the piece and the whole agree to first order there). Returns True with the optimum, or
    False (no answer within RELAXED_STEPS: the caller's Python fallback answers)."""
    d = u0.shape[0]
    n_poly = normals.shape[0]
    Gp = np.empty((n_poly, d))
    hp = np.empty(n_poly)
    H = np.zeros((3, 3))
    L = np.zeros((3, 3))
    q = np.zeros(3)
    z0 = np.zeros(d)
    z = np.zeros(d)
    new = np.zeros(d)
    row = np.zeros(d)
    for j in range(d):  # start inside the polygon: the origin (every offset is > 0)
        u[j] = 0.0
    for _ in range(RELAXED_STEPS):
        for a in range(d):  # the piece at u: H = w I + sum c g g^T, q = w u0 + sum c h g
            q[a] = NOMINAL_WEIGHT * u0[a]
            for b in range(d):
                H[a, b] = NOMINAL_WEIGHT if a == b else 0.0
        for k in range(m):
            s = h[k]
            for j in range(d):
                s -= G[k, j] * u[j]
            if s > 0.0:
                for a in range(d):
                    q[a] += c[k] * h[k] * G[k, a]
                    for b in range(d):
                        H[a, b] += c[k] * G[k, a] * G[k, b]
        for a in range(d):  # H = L L^T
            for b in range(a + 1):
                s = H[a, b]
                for k in range(b):
                    s -= L[a, k] * L[b, k]
                if a == b:
                    if not s > 0.0:
                        return False
                    L[a, a] = np.sqrt(s)
                else:
                    L[a, b] = s / L[b, b]
        for a in range(d):  # z0 = L^-1 q: the piece is ||z - z0||^2 + const in z = L^T u
            s = q[a]
            for k in range(a):
                s -= L[a, k] * z0[k]
            z0[a] = s / L[a, a]
        for i in range(n_poly):  # N u <= a - shrink with u = L^-T z: rows of N L^-T
            # row = L^-1 n_i, by forward substitution (each entry written before it is read): N L^-T = (L^-1 N^T)^T
            for a in range(d):
                s = normals[i, a]
                for k in range(a):
                    s -= L[a, k] * row[k]
                row[a] = s / L[a, a]
            for a in range(d):
                Gp[i, a] = -row[a]
            hp[i] = -(offsets[i] - POLYTOPE_SHRINK)
        if solve_qp(z0, Gp, hp, n_poly, z) != SOLVED:
            return False
        for a in range(d - 1, -1, -1):  # u = L^-T z
            s = z[a]
            for k in range(a + 1, d):
                s -= L[k, a] * new[k]
            new[a] = s / L[a, a]
        same = True
        for k in range(m):
            before, after = h[k], h[k]
            for j in range(d):
                before -= G[k, j] * u[j]
                after -= G[k, j] * new[j]
            if (before > 0.0) != (after > 0.0):
                same = False
                break
        if same:
            for j in range(d):
                u[j] = new[j]
            return True
        f_now = _relaxed_value(u, u0, G, h, c, m)
        t = 1.0
        for _ in range(60):  # the piece's minimiser is a descent direction of the convex whole
            for j in range(d):
                z[j] = u[j] + t * (new[j] - u[j])
            if _relaxed_value(z, u0, G, h, c, m) < f_now:
                break
            t *= 0.5
        else:
            return True  # no lower point along it: u is the optimum to rounding
        for j in range(d):
            u[j] = z[j]
    return False
