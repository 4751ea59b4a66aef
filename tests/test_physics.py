"""The exact ZOH discretisation of the double integrator."""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from hocbf_swarm.models.double_integrator import brake_command, step_double_integrator


def test_step_equals_the_matrix_exponential(rng):
    d, dt = 2, 0.013
    A = np.zeros((2 * d, 2 * d))
    A[:d, d:] = np.eye(d)
    B = np.vstack([np.zeros((d, d)), np.eye(d)])
    # Van Loan: expm([[A, B], [0, 0]] dt) = [[Ad, Bd], [0, I]].
    M = np.zeros((3 * d, 3 * d))
    M[: 2 * d, : 2 * d], M[: 2 * d, 2 * d :] = A, B
    E = expm(M * dt)
    Ad, Bd = E[: 2 * d, : 2 * d], E[: 2 * d, 2 * d :]
    p, v, u = rng.normal(size=(3, 4, d))
    p1, v1 = step_double_integrator(p, v, u, dt)
    for i in range(4):
        expected = Ad @ np.concatenate([p[i], v[i]]) + Bd @ u[i]
        np.testing.assert_allclose(np.concatenate([p1[i], v1[i]]), expected, atol=1e-12)


def test_many_small_steps_equal_one_big_step_with_constant_input(rng):
    p, v, u = rng.normal(size=(3, 5, 3))
    big = step_double_integrator(p, v, u, 1.0)
    small = (p, v)
    for _ in range(1000):
        small = step_double_integrator(*small, u, 0.001)
    np.testing.assert_allclose(small[0], big[0], atol=1e-9)
    np.testing.assert_allclose(small[1], big[1], atol=1e-9)


def test_brake_command_stops_without_reversing():
    v = np.array([[1.0, 0.0], [0.0, 0.0], [0.001, 0.0]])
    u = brake_command(v, u_max=2.0, dt_s=0.01)
    np.testing.assert_allclose(u, [[-2.0, 0.0], [0.0, 0.0], [-0.1, 0.0]])
    _, v1 = step_double_integrator(np.zeros_like(v), v, u, 0.01)
    assert np.all(v1[:, 0] >= -1e-12)
