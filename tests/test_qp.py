"""The per-robot QP (3.42) against a brute-force solver, the input polytope, the fallbacks."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from hocbf_swarm.agents.qp import QPStatus, RelaxedQP, SafetyQP
from hocbf_swarm.models.double_integrator import braking_input, input_polytope


def brute_force_qp(u_nom, G, g):
    """min ||u - u_nom||^2 s.t. G u <= g in R^2, exactly: the optimum is u_nom, or a
    projection onto one constraint line, or a vertex where two lines meet."""
    candidates = [u_nom]
    for k in range(len(g)):
        n = G[k]
        candidates.append(u_nom - (n @ u_nom - g[k]) / (n @ n) * n)
    for a, b in itertools.combinations(range(len(g)), 2):
        M = G[[a, b]]
        if abs(np.linalg.det(M)) > 1e-12:
            candidates.append(np.linalg.solve(M, g[[a, b]]))
    feasible = [c for c in candidates if np.all(G @ c <= g + 1e-9)]
    if not feasible:
        return None
    return min(feasible, key=lambda c: float((c - u_nom) @ (c - u_nom)))


def test_qp_matches_brute_force_on_random_problems(rng):
    qp = SafetyQP(2, max_rows=6, u_max=2.0, polygon_sides=16)
    solved = infeasible = 0
    for _ in range(400):
        k = int(rng.integers(0, 7))
        A = rng.normal(size=(k, 2)) * rng.uniform(0.1, 10)
        b = rng.normal(size=k) * 2.0
        u_nom = rng.normal(size=2) * 3.0
        # The solver's constraint set: -A u <= -b (normalised the same way) and the polygon.
        norms = np.linalg.norm(A, axis=1)
        G = np.vstack([-A / norms[:, None], qp.normals]) if k else qp.normals
        g = np.concatenate([-b / norms, np.full(len(qp.normals), qp.polytope_offset)]) if k else \
            np.full(len(qp.normals), qp.polytope_offset)
        expected = brute_force_qp(u_nom, G, g)
        result = qp.solve(u_nom, A, b)
        if expected is None:
            assert result.status in (QPStatus.INFEASIBLE, QPStatus.FAILED)
            assert np.all(np.isnan(result.u))
            infeasible += 1
        elif result.status is QPStatus.SOLVED:
            np.testing.assert_allclose(result.u, expected, atol=2e-3)
            solved += 1
        else:
            # Only a problem whose feasible set is a sliver may be missed.
            slack = g - G @ expected
            assert np.sort(slack)[1] < 1e-3
    assert solved > 250 and infeasible > 10


def test_qp_returns_the_nominal_input_when_it_is_safe():
    qp = SafetyQP(2, max_rows=3, u_max=2.0)
    result = qp.solve(np.array([0.5, -0.3]), np.array([[1.0, 0.0]]), np.array([-5.0]))
    assert result.status is QPStatus.SOLVED
    np.testing.assert_allclose(result.u, [0.5, -0.3], atol=1e-4)


def test_a_zero_gradient_row_that_demands_input_is_infeasible():
    qp = SafetyQP(2, max_rows=3, u_max=2.0)
    result = qp.solve(np.zeros(2), np.array([[0.0, 0.0]]), np.array([1.0]))
    assert result.status is QPStatus.INFEASIBLE


def test_too_many_rows_is_an_error():
    qp = SafetyQP(2, max_rows=2, u_max=1.0)
    with pytest.raises(ValueError, match="max_rows"):
        qp.solve(np.zeros(2), np.ones((3, 2)), np.zeros(3))


@pytest.mark.parametrize("dim,sides", [(2, 3), (2, 8), (2, 16), (3, 24), (3, 48)])
def test_input_polytope_lies_inside_the_ball(rng, dim, sides):
    normals, offset = input_polytope(dim, 2.0, sides)
    directions = rng.normal(size=(20000, dim))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    # The polytope's radius along each direction: offset / max_k n_k . w.
    reach = offset / np.max(directions @ normals.T, axis=1)
    assert reach.max() <= 2.0 + 1e-9
    assert reach.min() >= 2.0 * 0.5  # and it is not needlessly small


def test_relaxed_fallback_stays_in_the_polytope_and_reduces_violation(rng):
    qp = SafetyQP(2, max_rows=4, u_max=1.0)
    relaxed = RelaxedQP(2, 4, qp.normals, qp.polytope_offset)
    A = np.array([[1.0, 0.0], [-1.0, 0.0]])
    b = np.array([2.0, 0.5])  # u_x >= 2 (beyond u_max) and u_x <= -0.5: infeasible
    res = qp.solve(np.zeros(2), A, b)
    assert res.status is QPStatus.INFEASIBLE
    u = relaxed.solve(np.zeros(2), res.A_n, res.b_n, weights=np.array([100.0, 1.0]))
    assert u is not None
    assert np.all(qp.normals @ u <= qp.polytope_offset + 1e-6)
    assert u[0] > 0.5  # the heavier row wins


def test_braking_input_opposes_velocity_and_respects_bound():
    u = braking_input(np.array([3.0, 4.0]), u_max=2.0, dt_s=0.02)
    np.testing.assert_allclose(u, [-1.2, -1.6])
    assert np.allclose(braking_input(np.array([0.001, 0.0]), 2.0, 0.02), [-0.05, 0.0])
    assert np.allclose(braking_input(np.zeros(2), 2.0, 0.02), 0.0)
