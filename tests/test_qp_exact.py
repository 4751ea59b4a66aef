"""The exact QP solver (agents/qp_exact.py) against a brute-force enumeration of active sets
and against OSQP, the reference: random, degenerate and infeasible instances, the relaxed
fallback, and the acceptance rule that sends an unaccepted answer to the fallback."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from hocbf_swarm.agents.qp import QPStatus, RelaxedQP, SafetyQP
from hocbf_swarm.agents.qp_exact import ExactQP, ExactRelaxedQP, relaxed_qp, safety_qp
from hocbf_swarm.models.double_integrator import input_polytope

TOL = 1e-4  # the QPs' feasibility_tol: the polytope the solvers see is shrunk by it


def brute_force(u_nom: np.ndarray, G: np.ndarray, h: np.ndarray) -> np.ndarray | None:
    """argmin ||u - u_nom|| over G u <= h by enumerating every candidate optimum: u_nom, its
    projection onto each face's affine hull spanned by up to dim active rows; the feasible one
    nearest u_nom, or None if none is feasible (then the set is empty)."""
    dim = len(u_nom)
    candidates = [u_nom[None, :]]
    for size in range(1, dim + 1):
        sets = np.array(list(itertools.combinations(range(len(h)), size)))
        Gs, hs = G[sets], h[sets]  # (c, size, dim), (c, size)
        # projection onto {u : Gs u = hs}: u = u_nom - Gs^T (Gs Gs^T)^-1 (Gs u_nom - hs)
        M = Gs @ Gs.transpose(0, 2, 1)
        ok = np.abs(np.linalg.det(M)) > 1e-12
        lam = np.linalg.solve(M[ok], (Gs[ok] @ u_nom - hs[ok])[..., None])
        candidates.append(u_nom - (Gs[ok].transpose(0, 2, 1) @ lam)[..., 0])
    U = np.concatenate(candidates)
    violation = (U @ G.T - h).max(axis=1)
    feasible = violation <= 1e-9
    if not feasible.any():
        return None
    d = np.linalg.norm(U[feasible] - u_nom, axis=1)
    return U[feasible][np.argmin(d)]


def reference(u_nom: np.ndarray, G: np.ndarray, h: np.ndarray) -> tuple[np.ndarray | None, bool]:
    """The brute-force optimum, and whether feasibility is in doubt (the set is empty or not
    by 1e-6, the solvers' tolerance: shrunk and grown by it, it changes its answer)."""
    best = brute_force(u_nom, G, h)
    other = brute_force(u_nom, G, h - 1e-6) if best is not None else brute_force(u_nom, G, h + 1e-6)
    return best, (best is None) != (other is None)


def instance(rng: np.random.Generator, dim: int, k_max: int = 20):
    k = int(rng.integers(1, k_max + 1))
    A = rng.normal(size=(k, dim)) * rng.uniform(0.1, 10.0, size=(k, 1))  # unnormalised, as barriers give them
    b = (rng.normal(size=k) * 0.6 - 0.8) * np.linalg.norm(A, axis=1)  # ~80 % feasible
    u_nom = rng.normal(size=dim) * 2.0
    return u_nom, A, b


def as_le(qp, A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The problem the solvers see, as G u <= h: -A_n u <= -b_n and the shrunk polytope."""
    n = np.linalg.norm(A, axis=1)
    return (np.vstack([-A / n[:, None], qp.normals]),
            np.concatenate([-b / n, qp.polytope_offset - TOL + np.zeros(len(qp.normals))]))


def test_10000_random_planar_qps_match_the_brute_force_optimum():
    rng = np.random.default_rng(1)
    qp = ExactQP(2, 20, 2.0)
    errors, ambiguous, solved = [], 0, 0
    for _ in range(10_000):
        u_nom, A, b = instance(rng, 2)
        got = qp.solve(u_nom, A, b)
        best, doubtful = reference(u_nom, *as_le(qp, A, b))
        if doubtful:  # on the edge of feasibility: either answer is right
            ambiguous += 1
            continue
        if best is None:
            assert got.status == QPStatus.INFEASIBLE, (u_nom, A, b)
        else:
            assert got.status == QPStatus.SOLVED, (u_nom, A, b, got)
            errors.append(np.abs(got.u - best).max())
            solved += 1
    assert max(errors) <= 1e-8
    assert solved > 7000 and 10_000 - solved - ambiguous > 1000  # both kinds well represented
    assert ambiguous < 50


def test_random_3d_qps_match_the_brute_force_optimum():
    rng = np.random.default_rng(2)
    qp = ExactQP(3, 10, 2.0, polygon_sides=32)
    errors = []
    for _ in range(120):
        u_nom, A, b = instance(rng, 3, k_max=10)
        got = qp.solve(u_nom, A, b)
        best, doubtful = reference(u_nom, *as_le(qp, A, b))
        if doubtful:
            continue
        assert (got.status == QPStatus.SOLVED) == (best is not None)
        if best is not None:
            errors.append(np.abs(got.u - best).max())
    assert len(errors) > 40 and max(errors) <= 1e-8


def test_the_exact_answer_agrees_with_osqp_at_tight_tolerance_and_differs_from_its_default():
    rng = np.random.default_rng(3)
    exact, default = ExactQP(2, 20, 2.0), SafetyQP(2, 20, 2.0)
    tight = SafetyQP(2, 20, 2.0, eps=1e-10, max_iter=200_000)
    agree, tight_errors, default_errors = 0, [], []
    for _ in range(1000):
        u_nom, A, b = instance(rng, 2)
        e, t, d = exact.solve(u_nom, A, b), tight.solve(u_nom, A, b), default.solve(u_nom, A, b)
        if e.status == t.status == QPStatus.SOLVED:
            tight_errors.append(np.abs(e.u - t.u).max())
            G, h = as_le(exact, A, b)
            assert (G @ e.u - h).max() <= 1e-9  # exactly feasible, where OSQP's answers are within its eps
            if d.status == QPStatus.SOLVED:
                default_errors.append(np.abs(e.u - d.u).max())
        agree += e.status == t.status
    assert agree >= 995  # disagreements only on the edge of feasibility
    assert max(tight_errors) <= 1e-6
    assert max(default_errors) > 1e-6  # what the exact solver changes: OSQP's eps 1e-5 answer


def test_degenerate_rows_parallel_rows_and_a_feasible_nominal():
    qp = ExactQP(2, 8, 2.0)
    u_nom = np.array([0.3, -0.2])
    # nominal already feasible: returned as it is (to rounding)
    got = qp.solve(u_nom, np.array([[1.0, 0.0]]), np.array([-5.0]))
    assert got.status == QPStatus.SOLVED and np.allclose(got.u, u_nom, atol=1e-12)
    # a zero row with b <= 0 is no constraint; with b > 0 nothing can meet it
    assert qp.solve(u_nom, np.zeros((1, 2)), np.array([-1.0])).status == QPStatus.SOLVED
    assert qp.solve(u_nom, np.zeros((1, 2)), np.array([1.0])).status == QPStatus.INFEASIBLE
    # the same row twice and a parallel weaker one: the projection onto the strongest
    A = np.array([[0.0, 1.0], [0.0, 2.0], [0.0, 1.0]])
    got = qp.solve(u_nom, A, np.array([0.5, 1.0, 0.1]))
    assert got.status == QPStatus.SOLVED and np.allclose(got.u, [0.3, 0.5], atol=1e-10)
    # opposite half-planes that leave no room
    assert qp.solve(u_nom, np.array([[1.0, 0.0], [-1.0, 0.0]]), np.array([0.5, 0.0])).status == QPStatus.INFEASIBLE
    # beyond the input polytope
    assert qp.solve(u_nom, np.array([[1.0, 0.0]]), np.array([2.5])).status == QPStatus.INFEASIBLE
    # fewer rows after more: the old rows are gone
    qp.solve(u_nom, np.tile([[1.0, 0.0]], (8, 1)), np.full(8, 1.0))
    got = qp.solve(u_nom, np.array([[0.0, 1.0]]), np.array([-1.0]))
    assert np.allclose(got.u, u_nom, atol=1e-12)


def test_an_answer_the_acceptance_rule_refuses_is_failed_not_solved():
    """The rule OSQP's answers pass through holds for the exact solver too: an optimum that
    misses a row by more than feasibility_tol (here forced) is `failed`, for the fallback."""
    qp = ExactQP(2, 4, 2.0)

    class Wrong:
        def update(self, **_):
            pass

        def solve(self):
            return np.array([0.0, 0.0]), 0.0, 1, {"iterations": 1}

    qp._model = Wrong()
    got = qp.solve(np.zeros(2), np.array([[1.0, 0.0]]), np.array([0.5]))
    assert got.status == QPStatus.FAILED and np.isnan(got.u).all()
    assert got.A_n is not None and got.b_n[0] == pytest.approx(0.5)


def test_the_relaxed_fallback_matches_osqp_at_tight_tolerance():
    rng = np.random.default_rng(4)
    normals, offset = input_polytope(2, 1.0, 16)
    exact, reference = ExactRelaxedQP(2, 12, normals, offset), RelaxedQP(2, 12, normals, offset)
    tight = RelaxedQP(2, 12, normals, offset, eps=1e-10, max_iter=200_000)
    errors = []

    def cost(u, u_nom, A_n, b_n, w):
        s = np.maximum(b_n - A_n @ u, 0.0)
        return 1e-4 * float((u - u_nom) @ (u - u_nom)) + float(w @ s**2)

    for _ in range(500):
        k = int(rng.integers(1, 13))
        A = rng.normal(size=(k, 2))
        A_n = A / np.linalg.norm(A, axis=1)[:, None]
        b_n = rng.normal(size=k) * 1.5  # often jointly infeasible: that is the fallback's job
        w = np.where(rng.random(k) < 0.3, 100.0, 1.0)
        u_nom = rng.normal(size=2)
        e, r, t = (qp.solve(u_nom, A_n, b_n, w) for qp in (exact, reference, tight))
        assert e is not None and np.all(normals @ e <= offset)
        if t is not None:
            errors.append(np.abs(e - t).max())
        if r is not None:  # no worse than OSQP's answer, to DAQP's and OSQP's tolerances
            assert cost(e, u_nom, A_n, b_n, w) <= cost(r, u_nom, A_n, b_n, w) * (1 + 1e-6) + 1e-9
    assert len(errors) > 400 and max(errors) <= 1e-5


def test_the_solver_is_chosen_by_name_and_checked_in_the_scenario():
    from hocbf_swarm.scenario import load
    from hocbf_swarm.spec import ScenarioError

    assert isinstance(safety_qp("exact", 2, 4, 1.0), ExactQP)
    assert isinstance(safety_qp("osqp", 2, 4, 1.0), SafetyQP)
    normals, offset = input_polytope(2, 1.0, 8)
    assert isinstance(relaxed_qp("exact", 2, 4, normals, offset), ExactRelaxedQP)
    assert load("case_study").control.solver == "exact"
    with pytest.raises(ScenarioError, match=r"control\.solver.*'gurobi'"):
        load("case_study", ["control.solver=gurobi"])


def test_the_qp_benchmark_runs_each_solver_on_the_same_problems():
    from hocbf_swarm.bench import bench_crowd, bench_qp

    exact, osqp = bench_qp(150, solver="exact"), bench_qp(150, solver="osqp")
    assert exact["status_solved"] == osqp["status_solved"] == 150
    crowd = bench_crowd(5, "braking", 60, "exact")
    assert crowd["rows"] == 11 and crowd["statuses"] == {"solved": 60}
