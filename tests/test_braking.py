"""The braking-distance barrier (Wang, Ames and Egerstedt 2017): rows against finite
differences of the true dynamics, and feasibility row by row (and its limit)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from hocbf_swarm.agents import braking

ALPHA = 1.9
GAMMA = 1.0
DT = 1e-6


def _h(dist: braking.Distance, clearance: float, capability: float) -> float:
    return float(braking.braking_h(dist, clearance, capability)[0][0])


def _fd_rate(make, state: tuple, rates: tuple, clearance: float, capability: float) -> float:
    """d/dt of h along p' = v, v' = u by central differences."""
    ahead = [x + r * DT for x, r in zip(state, rates)]
    behind = [x - r * DT for x, r in zip(state, rates)]
    return (_h(make(*ahead), clearance, capability) - _h(make(*behind), clearance, capability)) / (2 * DT)


def test_pair_rows_equal_the_derivative_of_h_along_the_dynamics(rng):
    for _ in range(200):
        p_i, p_j = rng.uniform(0, 6, 2), rng.uniform(0, 6, 2)
        if np.linalg.norm(p_i - p_j) < 0.8:
            continue
        v_i, v_j, u_i, u_j = (rng.normal(0, 1.2, 2) for _ in range(4))
        A = 2 * ALPHA

        def make(pi, vi, pj, vj):
            return braking.pair_distance(pi, vi, pj[None], vj[None])

        dist = make(p_i, v_i, p_j, v_j)
        rows = braking.braking_rows(dist, 0.5, A, GAMMA, 1.0, u_j[None])
        h = _h(dist, 0.5, A)
        # A u_i - b = h' + gamma h^3 when u_hat_j is the true u_j and robot i takes it all.
        rate = _fd_rate(make, (p_i, v_i, p_j, v_j), (v_i, u_i, v_j, u_j), 0.5, A)
        assert rows.A[0] @ u_i - rows.b[0] == pytest.approx(rate + GAMMA * h**3, rel=1e-5, abs=1e-5)


@pytest.mark.parametrize("kind", ["wall", "box", "circle"])
def test_obstacle_rows_equal_the_derivative_of_h_along_the_dynamics(rng, kind):
    lower, upper = np.array([0.0, 0.0]), np.array([10.0, 10.0])
    box_lo, box_hi = np.array([[4.0, 4.0]]), np.array([[6.0, 5.0]])
    centre, radius = np.array([[7.0, 7.0]]), np.array([0.8])
    make = {
        "wall": lambda p, v: braking.wall_distance(p, v, lower, upper),
        "box": lambda p, v: braking.box_distance(p, v, box_lo, box_hi),
        "circle": lambda p, v: braking.circle_distance(p, v, centre, radius),
    }[kind]
    checked = 0
    for _ in range(300):
        p, v, u = rng.uniform(0.5, 9.5, 2), rng.normal(0, 1.2, 2), rng.normal(0, 1.0, 2)
        dist = make(p, v)
        if np.any(dist.d < 0.3):  # inside or at an obstacle (or a box's kink): not what this checks
            continue
        rows = braking.braking_rows(dist, 0.2, ALPHA, GAMMA)
        h, _ = braking.braking_h(dist, 0.2, ALPHA)
        for k in range(len(dist.d)):
            def single(p_, v_, k=k):
                d = make(p_, v_)
                return braking.Distance(d.d[k:k + 1], d.n[k:k + 1], d.d_dot[k:k + 1], d.curvature[k:k + 1])
            rate = _fd_rate(single, (p, v), (v, u), 0.2, ALPHA)
            assert rows.A[k] @ u - rows.b[k] == pytest.approx(rate + GAMMA * h[k] ** 3, rel=1e-5, abs=1e-5)
            checked += 1
    assert checked > 100


def test_each_row_alone_is_met_by_braking_along_it_whenever_h_is_nonnegative(rng):
    """WAE's feasibility argument, on random states: u = alpha n meets a split pair row (robot
    i's share alpha_i / (alpha_i + alpha_j)) and an obstacle row whenever h >= 0."""
    met = 0
    for _ in range(2000):
        p_i, p_j = rng.uniform(0, 6, 2), rng.uniform(0, 6, 2)
        v_i, v_j = rng.normal(0, 2.0, 2), rng.normal(0, 2.0, 2)
        pair = braking.pair_distance(p_i, v_i, p_j[None], v_j[None])
        h, _ = braking.braking_h(pair, 0.5, 2 * ALPHA)
        if h[0] < 0:
            continue
        rows = braking.braking_rows(pair, 0.5, 2 * ALPHA, GAMMA, 0.5, np.zeros((1, 2)))
        assert rows.A[0] @ (ALPHA * pair.n[0]) >= rows.b[0] - 1e-9
        wall = braking.wall_distance(p_i, v_i, np.zeros(2), np.full(2, 6.0))
        h_wall, _ = braking.braking_h(wall, 0.2, ALPHA)
        rows = braking.braking_rows(wall, 0.2, ALPHA, GAMMA)
        for k in np.nonzero(h_wall >= 0)[0]:
            assert rows.A[k] @ (ALPHA * wall.n[k]) >= rows.b[k] - 1e-9
        met += 1
    assert met > 500


def test_rows_together_can_be_infeasible_a_corner_taken_diagonally_at_the_braking_limit():
    """The limit that motivates the backup barrier: both walls of a corner at their braking
    limit need alpha along each normal, alpha sqrt(2) in all, more than the input allows."""
    lower, upper = np.zeros(2), np.full(2, 10.0)
    x = 1.0  # distance of each wall beyond r_safe
    speed = np.sqrt(2 * ALPHA * x)  # closing on each wall exactly at its braking limit
    p = np.array([0.2 + x, 0.2 + x])
    v = -np.array([speed, speed])
    rows = braking.braking_rows(braking.wall_distance(p, v, lower, upper), 0.2, ALPHA, GAMMA)
    grid = np.linspace(-ALPHA, ALPHA, 161)
    candidates = np.array([u for u in itertools.product(grid, grid) if np.hypot(*u) <= ALPHA])
    meets_all = np.all(candidates @ rows.A.T >= rows.b - 1e-9, axis=1)
    assert not meets_all.any()
