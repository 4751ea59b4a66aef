"""The centralized QP (4.15)-(4.18): one problem over every robot's input, a baseline.

    min_U  1/2 sum_i ||u_i - u_des,i||^2 + lambda sum_{(i,j) in E} ||a_ij + c (u_i - u_j)||^2
    s.t.   2 (p_i - p_j)^T (u_i - u_j) >= -2||v_i - v_j||^2 - 2 gamma h_ij' - gamma^2 h_ij   all i < j   (4.18)
           walls and obstacles (3.40) for every robot,  u_i in the inscribed polytope       (4.17)

with the same u_des, prediction horizon (a_ij = predicted edge error without the inputs,
c = tau^2 / 2) and soft tolerance weights as the distributed controller, so the two are
comparable: here the coupling through u_j is exact and nobody estimates anybody. The
pattern of P and A is fixed at set-up (all pairs, all static rows, all polytopes) and
updated in place each step. Pair constraints use the true d_safe + margin, no neighbour
radius: the centre sees everything.
"""

from __future__ import annotations

import time

import numpy as np
import numpy.typing as npt
import osqp
from scipy import sparse

from hocbf_swarm.agents import hocbf
from hocbf_swarm.agents.controller import Controller
from hocbf_swarm.geometry.formation import desired_offsets, formation_slots
from hocbf_swarm.models.double_integrator import braking_input
from hocbf_swarm.spec import Scenario

Array = npt.NDArray[np.float64]


class CentralizedController:
    def __init__(self, scenario: Scenario) -> None:
        self.s = scenario
        self.n, self.d = scenario.n_robots, scenario.dim
        self.robots = [Controller(scenario, i) for i in range(self.n)]  # targets and static rows
        r0 = self.robots[0]
        self.gamma, self.d_safe = r0.gamma, r0.d_safe
        self.normals, self.offset = r0.qp.normals, r0.qp.inscribed  # a double integrator's regular polygon
        n, d = self.n, self.d
        self.pairs = np.array([(i, j) for i in range(n) for j in range(i + 1, n)], dtype=int).reshape(-1, 2)
        at_rest = np.concatenate([np.asarray(scenario.robots.start[0], float), np.zeros(d)])
        self.n_static = len(r0.static_rows(at_rest).b)
        self.edges = np.array(scenario.formation.edge_list(), dtype=int).reshape(-1, 2) \
            if scenario.formation is not None else np.zeros((0, 2), dtype=int)
        rows = []  # (row, col) pattern of A
        k = 0
        for i, j in self.pairs:
            rows += [(k, i * d + a) for a in range(d)] + [(k, j * d + a) for a in range(d)]
            k += 1
        self.static_start = k
        for i in range(n):
            for _ in range(self.n_static):
                rows += [(k, i * d + a) for a in range(d)]
                k += 1
        self.poly_start = k
        for i in range(n):
            for _ in range(len(self.normals)):
                rows += [(k, i * d + a) for a in range(d)]
                k += 1
        self.m = k
        r, c = np.array(rows).T
        order = np.lexsort((r, c))  # CSC order: by column, then row
        self.a_rows, self.a_cols = r[order], c[order]
        A = sparse.csc_matrix((np.ones(len(r)), (self.a_rows, self.a_cols)), shape=(self.m, n * d))
        A.sort_indices()
        self._dense_A = np.zeros((self.m, n * d))
        self._l = np.full(self.m, -np.inf)
        self._u = np.full(self.m, np.inf)
        self._u[self.poly_start:] = self.offset - 1e-4
        # P = I + 2 lambda c^2 (L (x) I_d): the pattern of the formation graph's Laplacian.
        p_pattern = [(q, q) for q in range(n * d)]
        for i, j in self.edges:
            a_, b_ = min(i, j), max(i, j)
            p_pattern += [(a_ * d + a, b_ * d + a) for a in range(d)]
        pr, pc = np.array(p_pattern).T
        porder = np.lexsort((pr, pc))
        self.p_rows, self.p_cols = pr[porder], pc[porder]
        P = sparse.csc_matrix((np.ones(len(pr)), (self.p_rows, self.p_cols)), shape=(n * d, n * d))
        self._solver = osqp.OSQP()
        self._solver.setup(P, np.zeros(n * d), A, self._l, self._u, verbose=False, polishing=False,
                           warm_starting=True, eps_abs=1e-5, eps_rel=1e-5, max_iter=10000, scaling=0)

    def step(self, p: Array, v: Array, u_prev: Array, now_s: float) -> tuple[Array, str, float]:
        """All inputs at once; returns (U (n, d), status, solve time s). Falls back to
        braking for every robot if the problem is infeasible."""
        start = time.perf_counter()
        n, d = self.n, self.d
        u_des = np.zeros((n, d))
        slots = formation_slots(self.s.formation, now_s, d) if self.s.formation is not None else None
        for i, ctrl in enumerate(self.robots):
            target = ctrl.goal if slots is None else ctrl.formation_law.centre_goal + slots[i]
            u_des[i] = -ctrl.kp * (p[i] - target) - ctrl.kv * v[i]
        q = -u_des.copy()
        Pd = np.eye(n * d)
        if self.s.formation is not None and len(self.edges):
            f = self.s.formation
            tau = f.horizon_s
            c = 0.5 * tau**2
            now_delta = desired_offsets(f, now_s, d)
            ahead = desired_offsets(f, now_s + tau, d)
            for k, (i, j) in enumerate(self.edges):
                w = f.weight if np.linalg.norm(p[i] - p[j] - now_delta[k]) <= f.tolerance else f.relaxed_weight
                a = (p[i] + v[i] * tau) - (p[j] + v[j] * tau) - ahead[k]
                q[i] += 2 * w * c * a
                q[j] -= 2 * w * c * a
                for ax in range(d):
                    ii, jj = i * d + ax, j * d + ax
                    Pd[ii, ii] += 2 * w * c**2
                    Pd[jj, jj] += 2 * w * c**2
                    Pd[ii, jj] -= 2 * w * c**2
                    Pd[jj, ii] -= 2 * w * c**2
        A = self._dense_A
        A[:] = 0.0
        lower = self._l
        # Pair rows (4.18), normalised.
        for k, (i, j) in enumerate(self.pairs):
            bar = hocbf.pair_barrier(p[i], v[i], p[j][None], v[j][None], self.d_safe)
            row = hocbf.hocbf_rows(bar, self.gamma)
            g = row.A[0]
            norm = float(np.linalg.norm(g)) or 1.0
            A[k, i * d:(i + 1) * d] = g / norm
            A[k, j * d:(j + 1) * d] = -g / norm
            lower[k] = row.b[0] / norm
        k = self.static_start
        for i, ctrl in enumerate(self.robots):
            rows = ctrl.static_rows(np.concatenate([p[i], v[i]]))
            for r in range(len(rows.b)):
                norm = float(np.linalg.norm(rows.A[r])) or 1.0
                A[k, i * d:(i + 1) * d] = rows.A[r] / norm
                lower[k] = rows.b[r] / norm
                k += 1
        k = self.poly_start
        for i in range(n):
            A[k:k + len(self.normals), i * d:(i + 1) * d] = self.normals
            k += len(self.normals)
        px = Pd[self.p_rows, self.p_cols]  # the upper triangle, in the set-up's CSC order
        self._solver.update(q=q.ravel(), l=lower, Ax=A[self.a_rows, self.a_cols], Px=px)
        result = self._solver.solve(raise_error=False)
        elapsed = time.perf_counter() - start
        x = np.asarray(result.x, dtype=float).reshape(n, d)
        ok = result.info.status_val in (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE)
        if ok and np.all(np.isfinite(x)) and np.all(A @ x.ravel() >= lower - 1e-3) \
                and np.all(A[self.poly_start:] @ x.ravel() <= self.offset + 1e-9):
            return x, "solved", elapsed
        brake = np.array([braking_input(v[i], self.robots[i].accel_bound, self.robots[i].dt_s,
                                        self.offset / self.robots[i].accel_bound) for i in range(n)])
        return brake, "infeasible", elapsed
