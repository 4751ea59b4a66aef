"""The per-robot safety QP (3.42), solved with OSQP, set up once and updated in place.

    min_u ||u - u_nom||^2   s.t.   A_hocbf u >= b_hocbf   (3.40), (3.41)
                                   n_k . u <= a            (inscribed polytope of ||u|| <= u_max)

The norm bound (4.21) is a cone, so it is replaced by a polytope that lies inside the ball:
in R^2 the regular M-gon with apothem u_max cos(pi/M); in R^3 a polytope whose facet
normals are a Fibonacci sphere of M points and whose offset is u_max cos(rho), rho being
the covering radius of those normals (measured once, with a safety factor), so every
vertex has norm <= u_max.

The number of HOCBF rows is fixed at setup (`max_rows`); unused rows are zero with
l = -inf. Each row is normalised to a unit gradient before it enters the solver so that
OSQP's tolerances mean the same thing for every barrier. A solution is accepted only if it
satisfies every row to `feasibility_tol`; otherwise the QP is reported infeasible or failed
and the caller applies a fallback, never the nominal input: either `braking_input`, or
(the default) `RelaxedQP`, the least-violation input

    min_{u,s} w ||u - u_nom||^2 + sum_k c_k s_k^2   s.t.  A_n u + s >= b_n,  s >= 0,  polytope,

which is always feasible and, with w = 1e-4, spends the input authority on the constraints
first: it keeps pushing away from every barrier instead of ignoring them all. The caller
weighs rows with c_k: the controller gives walls and obstacles 100 times the weight of
neighbours, since a neighbour also avoids, a wall does not.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from enum import Enum

import numpy as np
import numpy.typing as npt

from hocbf_swarm.models.double_integrator import input_polytope

# osqp (and scipy.sparse, which it loads: ~0.25 s) is imported by the classes that use it, when
# one is made: a robot process with the default solver (control.solver = "exact") never loads it.

Array = npt.NDArray[np.float64]


class QPStatus(str, Enum):
    SOLVED = "solved"
    INFEASIBLE = "infeasible"  # OSQP certified primal infeasibility
    FAILED = "failed"  # no certificate, but no solution that satisfies the rows either
    BACKUP = "backup"  # no solution from the solver, but the backup (braking) input meets every row


@dataclass(frozen=True)
class QPResult:
    u: Array
    status: QPStatus
    solve_time_s: float
    iterations: int
    A_n: Array | None = None  # the normalised rows, for a fallback to reuse
    b_n: Array | None = None


def unit_rows(A: Array, b: Array) -> tuple[Array, Array]:
    """A polytope A u <= b with unit facet normals. Rows already of unit length (to rounding:
    the double integrator's polygon of cos/sin normals) are kept exactly as given."""
    A, b = np.asarray(A, dtype=float), np.asarray(b, dtype=float)
    scale = np.linalg.norm(A, axis=1)
    if np.all(np.abs(scale - 1.0) <= 4 * np.finfo(float).eps):
        return A, b
    return A / scale[:, None], b / scale


class PolytopeQP:
    """What every solver's QP (3.42) shares: its sizes, the input polytope below the rows (as
    the solver sees it, shrunk by the acceptance tolerance), the rows' normalisation and the
    acceptance rule. `NO_BOUND` is the solver's infinity."""

    NO_BOUND = np.inf

    def __init__(self, dim: int, max_rows: int, u_max: float, polygon_sides: int = 16,
                 feasibility_tol: float = 1e-4, polytope: tuple[Array, Array] | None = None) -> None:
        """`polytope` = (A, b): the input set A u <= b of a robot model (models/), in place
        of the polygon inscribed in ||u|| <= u_max; `dim` is then the number of inputs."""
        if max_rows < 1:
            raise ValueError(f"max_rows must be >= 1. Got: {max_rows}")
        if not u_max > 0:
            raise ValueError(f"u_max must be > 0. Got: {u_max}")
        self.dim = dim
        self.max_rows = max_rows
        self.u_max = u_max
        self.feasibility_tol = feasibility_tol
        if polytope is None:
            self.normals, self.polytope_offset = input_polytope(dim, u_max, polygon_sides)
        else:
            self.normals, self.polytope_offset = unit_rows(*polytope)
        n_poly = len(self.normals)
        self._A = np.zeros((max_rows + n_poly, dim))
        self._A[max_rows:] = self.normals
        self._l = np.full(max_rows + n_poly, -self.NO_BOUND)
        self._u = np.full(max_rows + n_poly, self.NO_BOUND)
        # The solver sees the polytope shrunk by the acceptance tolerance, so that an accepted
        # solution (rows met to feasibility_tol) is inside the true polytope and ||u|| <= u_max.
        self._u[max_rows:] = self.polytope_offset - feasibility_tol
        self._hi = np.full(max_rows + n_poly, np.inf)  # the acceptance's upper bounds: the true polytope
        self._hi[max_rows:] = self.polytope_offset
        self._rows_used = max_rows  # rows of the last QP: those past the next one's are cleared
        self._bounds_changed = True  # the solver has yet to see the upper bounds

    @property
    def inscribed(self) -> float:
        """The radius of the ball about 0 inside the input polytope (its smallest offset)."""
        return float(np.min(self.polytope_offset))

    def set_polytope(self, A: Array, b: Array) -> None:
        """Replace the input polytope A u <= b (same number of facets), e.g. a model's box
        seen through a state-dependent change of variables (hocbf_swarm/simulate_models.py)."""
        self.normals, self.polytope_offset = unit_rows(A, b)
        self._A[self.max_rows:] = self.normals
        self._u[self.max_rows:] = self.polytope_offset - self.feasibility_tol
        self._hi[self.max_rows:] = self.polytope_offset
        self._bounds_changed = True

    def _normalise(self, A: Array, b: Array) -> tuple[Array, Array, Array | None]:
        """The rows A u >= b at unit gradient, in place in the solver's arrays (views), the
        rows past them cleared; and the mask of zero rows (no gradient), None if there is none."""
        k = len(b)
        if k > self.max_rows:
            raise ValueError(f"{k} HOCBF rows exceed max_rows={self.max_rows}")
        norms = np.sqrt(np.einsum("kd,kd->k", A, A))
        A_n, b_n = self._A[:k], self._l[:k]
        zero = None
        if k == 0 or float(norms.min()) > 1e-12:
            np.divide(A, norms[:, None], out=A_n)
            np.divide(b, norms, out=b_n)
        else:
            zero = norms <= 1e-12
            active = ~zero
            A_n[:] = 0.0
            b_n[:] = -self.NO_BOUND
            A_n[active] = A[active] / norms[active, None]
            b_n[active] = b[active] / norms[active]
        if self._rows_used > k:  # the rows past k are still cleared from before
            self._A[k:self._rows_used] = 0.0
            self._l[k:self._rows_used] = -self.NO_BOUND
        self._rows_used = k
        return A_n, b_n, zero

    def _zero_row_infeasible(self, zero: Array | None, b: Array) -> bool:
        """A row with zero gradient and b > 0 (e.g. a robot inside an obstacle) is infeasible
        whatever the solver says about the rest."""
        return zero is not None and bool(np.any(zero & (b > self.feasibility_tol)))

    def satisfies(self, u: Array) -> bool:
        """Every HOCBF row met to feasibility_tol, and u inside the true polytope.

        One comparison over all rows: a row's lower bound is -NO_BOUND on the polytope's rows
        and the unused ones, its upper bound +inf on the HOCBF rows, so each row is held to
        its own test. A u that is not finite fails: the polytope is bounded, so some facet's
        r is +inf or NaN, and NaN meets no bound."""
        r = self._A @ u
        return bool(((r >= self._l - self.feasibility_tol) & (r <= self._hi)).all())


class SafetyQP(PolytopeQP):
    """One robot's QP (3.42) for OSQP, set up once; `solve` updates it in place and warm-starts."""

    def __init__(
        self,
        dim: int,
        max_rows: int,
        u_max: float,
        polygon_sides: int = 16,
        feasibility_tol: float = 1e-4,
        eps: float = 1e-5,
        max_iter: int = 4000,
        polytope: tuple[Array, Array] | None = None,
    ) -> None:
        super().__init__(dim, max_rows, u_max, polygon_sides, feasibility_tol, polytope)
        import osqp
        from scipy import sparse

        status = osqp.SolverStatus
        self._infeasible = (status.OSQP_PRIMAL_INFEASIBLE, status.OSQP_PRIMAL_INFEASIBLE_INACCURATE)
        # A dense sparsity pattern, explicit zeros kept, so that Ax can be updated in place.
        rows = np.tile(np.arange(len(self._A)), dim)
        cols = np.repeat(np.arange(dim), len(self._A))
        a_sparse = sparse.csc_matrix(
            (self._A.ravel(order="F"), (rows, cols)), shape=self._A.shape
        )
        a_sparse.data[:] = self._A.ravel(order="F")  # keep structural zeros
        p_sparse = sparse.csc_matrix(2.0 * np.eye(dim))
        self._solver = osqp.OSQP()
        self._solver.setup(
            p_sparse,
            np.zeros(dim),
            a_sparse,
            self._l,
            self._u,
            verbose=False,
            polishing=False,
            warm_starting=True,
            eps_abs=eps,
            eps_rel=eps,
            max_iter=max_iter,
            scaling=0,  # rows are normalised here; setup-time scaling of zeros is meaningless
        )
        assert a_sparse.nnz == self._A.size, "the constraint pattern must stay dense"
        self._bounds_changed = False

    def solve(self, u_nom: Array, A: Array, b: Array) -> QPResult:
        """Minimise ||u - u_nom||^2 subject to A u >= b and the input polytope."""
        start = time.perf_counter()
        A_n, b_n, zero = self._normalise(A, b)
        if self._bounds_changed:
            self._solver.update(q=-2.0 * np.asarray(u_nom, dtype=float), l=self._l, u=self._u,
                                Ax=self._A.ravel(order="F"))
            self._bounds_changed = False
        else:
            self._solver.update(q=-2.0 * np.asarray(u_nom, dtype=float), l=self._l, Ax=self._A.ravel(order="F"))
        x, status_val, iterations = self._run_solver()
        elapsed = time.perf_counter() - start
        A_n, b_n = A_n.copy(), b_n.copy()
        if self._zero_row_infeasible(zero, b) or status_val in self._infeasible:
            return QPResult(np.full(self.dim, np.nan), QPStatus.INFEASIBLE, elapsed, iterations, A_n, b_n)
        u = np.array(x, dtype=float)
        if not self.satisfies(u):
            return QPResult(np.full(self.dim, np.nan), QPStatus.FAILED, elapsed, iterations, A_n, b_n)
        return QPResult(u, QPStatus.SOLVED, elapsed, iterations, A_n, b_n)

    def _run_solver(self) -> tuple[Array, int, int]:
        # osqp's public solve() copies every info field into a new namespace on each call,
        # which costs as much as the solve itself; read the same C objects directly when the
        # installed osqp has them (1.x), through the public API otherwise.
        inner = getattr(self._solver, "_solver", None)
        if inner is not None and hasattr(inner, "solution"):
            inner.solve()
            return inner.solution.x, inner.info.status_val, inner.info.iter
        result = self._solver.solve(raise_error=False)
        return result.x, result.info.status_val, int(result.info.iter)


class RelaxedQP:
    """The least-violation fallback for an infeasible (3.42): rows may be relaxed by slacks
    s >= 0 at cost ||s||^2, the deviation from u_nom costs only `nominal_weight`."""

    def __init__(self, dim: int, max_rows: int, normals: Array, offset: float,
                 nominal_weight: float = 1e-4, eps: float = 1e-7, max_iter: int = 10000) -> None:
        import osqp
        from scipy import sparse

        self._solved = (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE)
        self.dim, self.max_rows = dim, max_rows
        self.normals, self.offset = normals, offset
        self.nominal_weight = nominal_weight
        n_var = dim + max_rows
        n_poly = len(normals)
        # Constraint rows: [A_n I] (max_rows), [0 I] (s >= 0), [N 0] (polytope).
        self._A = np.zeros((2 * max_rows + n_poly, n_var))
        self._A[:max_rows, dim:] = np.eye(max_rows)
        self._A[max_rows:2 * max_rows, dim:] = np.eye(max_rows)
        self._A[2 * max_rows:, :dim] = normals
        self._pattern = self._A != 0
        self._pattern[:max_rows, :dim] = True  # where A_n goes
        self._l = np.concatenate([np.full(max_rows, -np.inf), np.zeros(max_rows), np.full(n_poly, -np.inf)])
        self._u = np.concatenate([np.full(2 * max_rows, np.inf), np.full(n_poly, offset - 1e-4)])
        P = sparse.diags(np.concatenate([np.full(dim, 2.0 * nominal_weight), np.full(max_rows, 2.0)])).tocsc()
        rows, cols = np.nonzero(self._pattern.T)  # column-major order of the pattern
        a_sparse = sparse.csc_matrix((self._A.T[self._pattern.T], (cols, rows)), shape=self._A.shape)
        a_sparse.sort_indices()
        self._order = np.nonzero(self._pattern.T.ravel())[0]
        self._solver = osqp.OSQP()
        self._solver.setup(P, np.zeros(n_var), a_sparse, self._l, self._u, verbose=False,
                           polishing=False, warm_starting=True, eps_abs=eps, eps_rel=eps,
                           max_iter=max_iter, scaling=0)

    def solve(self, u_nom: Array, A_n: Array, b_n: Array, weights: Array | None = None) -> Array | None:
        """The least-violation input, or None if even this problem fails (then brake)."""
        k = len(b_n)
        diag = np.full(self.dim + self.max_rows, 2.0)
        diag[: self.dim] = 2.0 * self.nominal_weight
        if weights is not None:
            diag[self.dim : self.dim + k] = 2.0 * np.asarray(weights, dtype=float)
        self._A[:k, : self.dim] = A_n
        self._A[k : self.max_rows, : self.dim] = 0.0
        self._l[:k] = b_n
        self._l[k : self.max_rows] = -np.inf
        q = np.zeros(self.dim + self.max_rows)
        q[: self.dim] = -2.0 * self.nominal_weight * np.asarray(u_nom, dtype=float)
        self._solver.update(q=q, l=self._l, Ax=self._A.T.ravel()[self._order], Px=diag)
        result = self._solver.solve(raise_error=False)
        u = np.asarray(result.x[: self.dim], dtype=float)
        if result.info.status_val not in self._solved:
            return None
        if not np.all(np.isfinite(u)) or np.any(self.normals @ u > self.offset):
            return None
        return u
