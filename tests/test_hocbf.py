"""HOCBF rows against finite differences of h along the double-integrator dynamics."""

from __future__ import annotations

import numpy as np
import pytest

from hocbf_swarm.agents import hocbf
from hocbf_swarm.geometry.obstacles import ObstacleArrays, obstacle_h, wall_h

GAMMA = 1.7
EPS = 1e-4


def flow(p, v, u, t):
    return p + v * t + 0.5 * u * t**2


def derivatives(h_of_t):
    """h, h', h'' at t = 0 by central differences."""
    hp, h0, hm = h_of_t(EPS), h_of_t(0.0), h_of_t(-EPS)
    return h0, (hp - hm) / (2 * EPS), (hp - 2 * h0 + hm) / EPS**2


def psi2(h, hd, hdd):
    """(3.16) with alpha_1 = alpha_2 = gamma*s."""
    return hdd + 2 * GAMMA * hd + GAMMA**2 * h


@pytest.mark.parametrize("dim", [2, 3])
def test_pair_row_matches_finite_differences(rng, dim):
    for _ in range(50):
        p_i, v_i, u_i = rng.normal(size=(3, dim))
        p_j, v_j, u_j = rng.normal(size=(3, dim))
        d_safe = 0.3

        def h(t):
            diff = flow(p_i, v_i, u_i, t) - flow(p_j, v_j, u_j, t)
            return diff @ diff - d_safe**2

        h0, hd, hdd = derivatives(h)
        bar = hocbf.pair_barrier(p_i, v_i, p_j[None], v_j[None], d_safe)
        assert bar.h[0] == pytest.approx(h0, rel=1e-9)
        assert bar.h_dot[0] == pytest.approx(hd, rel=1e-5, abs=1e-6)
        rows = hocbf.pair_rows(p_i, v_i, p_j[None], v_j[None], u_j[None], d_safe, GAMMA)
        # With u_hat_j = u_j the row is exact: A u_i - b = psi_2.
        assert rows.A[0] @ u_i - rows.b[0] == pytest.approx(psi2(h0, hd, hdd), rel=1e-4, abs=1e-4)


def test_pair_row_uses_the_estimate_not_the_truth(rng):
    p_i, v_i, p_j, v_j = rng.normal(size=(4, 2))
    u_hat = np.array([[1.0, -0.5]])
    a = hocbf.pair_rows(p_i, v_i, p_j[None], v_j[None], u_hat, 0.2, GAMMA)
    b = hocbf.pair_rows(p_i, v_i, p_j[None], v_j[None], np.zeros((1, 2)), 0.2, GAMMA)
    # -L_gj psi_1 u_hat_j = 2 (p_i - p_j) . u_hat_j moves to the right-hand side (3.41).
    assert a.b[0] - b.b[0] == pytest.approx(2 * (p_i - p_j) @ u_hat[0])
    np.testing.assert_allclose(a.A, b.A)


@pytest.mark.parametrize("dim", [2, 3])
def test_circle_row_matches_finite_differences(rng, dim):
    centre, radius, r_safe = rng.normal(size=dim), 0.5, 0.1
    obstacles = ObstacleArrays(np.zeros((0, dim)), np.zeros((0, dim)), centre[None], np.array([radius]), (0,))
    for _ in range(30):
        p, v, u = rng.normal(size=(3, dim)) * 2

        def h(t):
            e = flow(p, v, u, t) - centre
            return e @ e - (radius + r_safe) ** 2

        h0, hd, hdd = derivatives(h)
        values = hocbf.circle_barrier(p, v, obstacles.circle_centre, obstacles.circle_radius, r_safe)
        rows = hocbf.hocbf_rows(values, GAMMA)
        assert rows.A[0] @ u - rows.b[0] == pytest.approx(psi2(h0, hd, hdd), rel=1e-4, abs=1e-4)


@pytest.mark.parametrize("dim", [2, 3])
def test_box_row_matches_finite_differences_outside_the_box(rng, dim):
    lower, upper, r_safe = -np.ones(dim), np.ones(dim), 0.2
    checked = 0
    while checked < 40:
        p, v, u = rng.normal(size=dim) * 2.5, rng.normal(size=dim), rng.normal(size=dim)
        # Finite differences need p to stay in one region (face, edge, corner) over +-EPS.
        if np.any(np.abs(np.abs(p) - 1) < 0.05) or np.all(np.abs(p) < 1):
            continue

        def h(t):
            q = flow(p, v, u, t)
            e = q - np.clip(q, lower, upper)
            return e @ e - r_safe**2

        h0, hd, hdd = derivatives(h)
        bar = hocbf.box_barrier(p, v, lower[None], upper[None], r_safe)
        assert bar.h[0] == pytest.approx(h0, rel=1e-9, abs=1e-12)
        rows = hocbf.hocbf_rows(bar, GAMMA)
        assert rows.A[0] @ u - rows.b[0] == pytest.approx(psi2(h0, hd, hdd), rel=1e-4, abs=1e-4)
        checked += 1


def test_box_barrier_agrees_with_the_worlds_h(rng):
    lower, upper = np.array([[1.0, 2.0]]), np.array([[3.0, 4.0]])
    from hocbf_swarm.scenario import Obstacle

    obs = [Obstacle("box", lower=(1.0, 2.0), upper=(3.0, 4.0))]
    for _ in range(20):
        p = rng.uniform(0, 5, size=2)
        bar = hocbf.box_barrier(p, np.zeros(2), lower, upper, 0.3)
        assert bar.h[0] == pytest.approx(obstacle_h(p[None], obs, 0.3)[0, 0])


@pytest.mark.parametrize("dim", [2, 3])
def test_wall_rows_match_finite_differences_inside_the_workspace(rng, dim):
    lower, upper, r_safe = np.zeros(dim), np.full(dim, 10.0), 0.25
    for _ in range(30):
        p, v, u = rng.uniform(0.5, 9.5, size=dim), rng.normal(size=dim), rng.normal(size=dim)
        bar = hocbf.wall_barrier(p, v, lower, upper, r_safe)
        np.testing.assert_allclose(bar.h, wall_h(p[None], lower, upper, r_safe)[0])
        rows = hocbf.hocbf_rows(bar, GAMMA)
        for k in range(2 * dim):
            h0, hd, hdd = derivatives(lambda t: wall_h(flow(p, v, u, t)[None], lower, upper, r_safe)[0, k])
            assert rows.A[k] @ u - rows.b[k] == pytest.approx(psi2(h0, hd, hdd), rel=1e-4, abs=1e-3)


def test_wall_barrier_is_negative_outside_the_workspace():
    bar = hocbf.wall_barrier(np.array([-0.5, 5.0]), np.zeros(2), np.zeros(2), np.full(2, 10.0), 0.1)
    assert bar.h[0] < 0
    assert bar.grad_u[0] @ np.array([1.0, 0.0]) > 0  # pushing back inside
