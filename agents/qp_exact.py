"""The per-robot safety QP (3.42) and its relaxed fallback, solved exactly (`control.solver =
"exact"`, the default), with DAQP, a dual active-set solver in C.

    min_u ||u - u_nom||^2   s.t.   A_n u >= b_n   (3.40), (3.41), rows of unit gradient
                                   N u <= a - tol  (the input polytope, shrunk by the acceptance tolerance)

The problem is the one `agents/qp.SafetyQP` hands OSQP (the reference solver, `control.solver =
"osqp"`): the same normalised rows, the same shrunk polytope, the same acceptance rule (a
solution counts only if it meets every row to `feasibility_tol` and lies in the true polytope;
else the QP is infeasible or failed and the caller's fallback acts). What differs is the
answer's accuracy: an active-set method ends on the exact optimum of its final working set (to
rounding), where OSQP at eps 1e-5 stops up to ~1e-3 away and, in a few instances in 10,000, at
its iteration limit. Infeasibility is DAQP's own certificate (exit flag -1).

Why DAQP: measured on this project's QPs (`swarm bench qp`), it solves a 2-input QP with
~20 neighbour rows and the 16-gon in a few microseconds from Python, against ~50-80 us for
OSQP; it is exact, has no dependency beyond numpy, and its wheel is 1.1 MB (no JIT to warm up).
A batched kernel over many robots at once is a later step (it needs the controller batched).

`RelaxedQP`'s least-violation problem, in (u, s) with s >= 0 as simple bounds,

    min w ||u - u_nom||^2 + sum_k c_k s_k^2   s.t.  A_n u + s >= b_n,  N u <= a - 1e-4,

is always feasible and strictly convex, so DAQP solves it exactly too (`ExactRelaxedQP`).
"""

from __future__ import annotations

import time

import daqp
import numpy as np

from hocbf_swarm.agents.qp import Array, PolytopeQP, QPResult, QPStatus, RelaxedQP, SafetyQP

# DAQP's infinity: a bound at or beyond it is no bound (DAQP_INF in its C source)
INF = 1e30
EXIT_OPTIMAL = (1, 2)  # optimal; optimal with soft constraints
EXIT_INFEASIBLE = -1


def solve_daqp(model: daqp.Model) -> tuple[Array, int, int]:
    """(x, exit flag, iterations) of the set-up model."""
    x, _, exitflag, info = model.solve()
    return np.asarray(x, dtype=float), int(exitflag), int(info.get("iterations", 0))


class ExactQP(PolytopeQP):
    """One robot's QP (3.42), exactly; the interface of agents/qp.SafetyQP."""

    NO_BOUND = INF

    def __init__(self, dim: int, max_rows: int, u_max: float, polygon_sides: int = 16,
                 feasibility_tol: float = 1e-4, polytope: tuple[Array, Array] | None = None) -> None:
        super().__init__(dim, max_rows, u_max, polygon_sides, feasibility_tol, polytope)
        self._model = daqp.Model()
        self._model.setup(2.0 * np.eye(dim), np.zeros(dim), self._A, self._u, self._l)
        self._bounds_changed = False

    def solve(self, u_nom: Array, A: Array, b: Array) -> QPResult:
        """Minimise ||u - u_nom||^2 subject to A u >= b and the input polytope."""
        start = time.perf_counter()
        A_n, b_n, zero = self._normalise(A, b)
        if self._bounds_changed:  # DAQP keeps what update is not given
            self._model.update(f=-2.0 * np.asarray(u_nom, dtype=float), A=self._A, bupper=self._u, blower=self._l)
            self._bounds_changed = False
        else:
            self._model.update(f=-2.0 * np.asarray(u_nom, dtype=float), A=self._A, blower=self._l)
        x, exitflag, iterations = solve_daqp(self._model)
        elapsed = time.perf_counter() - start
        A_n, b_n = A_n.copy(), b_n.copy()
        if zero is not None:
            b_n[zero] = -np.inf  # as SafetyQP reports them: no bound
        if self._zero_row_infeasible(zero, b) or exitflag == EXIT_INFEASIBLE:
            return QPResult(np.full(self.dim, np.nan), QPStatus.INFEASIBLE, elapsed, iterations, A_n, b_n)
        if exitflag not in EXIT_OPTIMAL or not self.satisfies(x):
            return QPResult(np.full(self.dim, np.nan), QPStatus.FAILED, elapsed, iterations, A_n, b_n)
        return QPResult(x, QPStatus.SOLVED, elapsed, iterations, A_n, b_n)


class ExactRelaxedQP:
    """The least-violation fallback (agents/qp.RelaxedQP's problem), exactly."""

    def __init__(self, dim: int, max_rows: int, normals: Array, offset: float | Array,
                 nominal_weight: float = 1e-4) -> None:
        self.dim, self.max_rows = dim, max_rows
        self.normals, self.offset = normals, offset
        self.nominal_weight = nominal_weight
        n_var, n_poly = dim + max_rows, len(normals)
        # rows: [A_n I] >= b_n (max_rows), [N 0] <= offset - 1e-4; simple bounds: u free, s >= 0
        self._A = np.zeros((max_rows + n_poly, n_var))
        self._A[:max_rows, dim:] = np.eye(max_rows)
        self._A[max_rows:, :dim] = normals
        self._lo = np.concatenate([np.full(dim, -INF), np.zeros(max_rows), np.full(max_rows + n_poly, -INF)])
        self._hi = np.concatenate([np.full(n_var + max_rows, INF), np.asarray(offset, dtype=float) - 1e-4
                                   + np.zeros(n_poly)])
        self._H = np.diag(np.concatenate([np.full(dim, 2.0 * nominal_weight), np.full(max_rows, 2.0)]))
        self._model = daqp.Model()
        self._model.setup(self._H, np.zeros(n_var), self._A, self._hi, self._lo)

    def solve(self, u_nom: Array, A_n: Array, b_n: Array, weights: Array | None = None) -> Array | None:
        """The least-violation input, or None if even this problem fails (then brake)."""
        k, d = len(b_n), self.dim
        diag = np.full(d + self.max_rows, 2.0)
        diag[:d] = 2.0 * self.nominal_weight
        if weights is not None:
            diag[d:d + k] = 2.0 * np.asarray(weights, dtype=float)
        np.fill_diagonal(self._H, diag)
        self._A[:k, :d] = A_n
        self._A[k:self.max_rows, :d] = 0.0
        lo = self._lo[d + self.max_rows:]
        lo[:k] = np.where(np.isfinite(b_n), b_n, -INF)
        lo[k:self.max_rows] = -INF
        f = np.zeros(d + self.max_rows)
        f[:d] = -2.0 * self.nominal_weight * np.asarray(u_nom, dtype=float)
        self._model.update(H=self._H, f=f, A=self._A, bupper=self._hi, blower=self._lo)
        x, exitflag, _ = solve_daqp(self._model)
        u = x[:d]
        if exitflag not in EXIT_OPTIMAL or not np.all(np.isfinite(u)) or np.any(self.normals @ u > self.offset):
            return None
        return u


def safety_qp(solver: str, dim: int, max_rows: int, u_max: float, polygon_sides: int = 16,
              polytope: tuple[Array, Array] | None = None) -> ExactQP | SafetyQP:
    """The QP (3.42) of `control.solver`: "exact" (DAQP) or "osqp" (the reference)."""
    cls = ExactQP if solver == "exact" else SafetyQP
    return cls(dim, max_rows, u_max, polygon_sides, polytope=polytope)


def relaxed_qp(solver: str, dim: int, max_rows: int, normals: Array,
               offset: float | Array) -> ExactRelaxedQP | RelaxedQP:
    """The least-violation fallback of `control.solver`."""
    return (ExactRelaxedQP if solver == "exact" else RelaxedQP)(dim, max_rows, normals, offset)
