"""Robot models (models/): true dynamics against a fine reference, safety outputs against
finite differences of the true flow, input polytopes, the relative degrees they claim."""

from __future__ import annotations

import numpy as np
import pytest

from models import MODELS, model_named
from models.base import rk4
from world.physics import step_double_integrator

NAMES = ["double_integrator", "unicycle", "diff_drive", "omni", "unicycle_dynamic"]


def random_state(model, rng, n=16):
    k = len(model.state_names)
    x = rng.uniform(-2, 2, (n, k))
    if "theta" in model.state_names:
        x[:, model.state_names.index("theta")] = rng.uniform(-np.pi, np.pi, n)
    return x


def random_input(model, rng, n=16):
    A, b = model.input_polytope()
    # Box polytopes: sample inside; the double integrator's polygon: inside the inscribed disc.
    u = rng.uniform(-1, 1, (n, A.shape[1])) * (np.min(b) / np.sqrt(A.shape[1]))
    assert np.all(u @ A.T <= b + 1e-12)
    return u


@pytest.fixture(params=NAMES)
def model(request):
    return model_named(request.param)


def test_every_model_is_registered_and_unknown_names_list_the_known_ones():
    assert set(NAMES) <= set(model_named("unicycle") and MODELS)
    with pytest.raises(ValueError, match="known: .*diff_drive"):
        model_named("hovercraft")


def test_the_true_step_matches_a_fine_reference(model):
    rng = np.random.default_rng(1)
    x, u = random_state(model, rng), random_input(model, rng)
    dt = 0.02
    reference = rk4(model.derivative, x, u, dt, 2000)
    tolerance = 1e-9 if model.name != "unicycle_dynamic" else 1e-8  # exact vs RK4 at 4 substeps
    assert np.max(np.abs(model.step(x, u, dt) - reference)) < tolerance


def test_the_safety_output_derivative_is_affine_in_the_input_as_claimed(model):
    """y^(r) = drift + gain u, against central differences along the true flow."""
    rng = np.random.default_rng(2)
    x, u = random_state(model, rng), random_input(model, rng)
    eps = 1e-5
    outputs = lambda z: model.output(z)[model.relative_degree - 1]  # noqa: E731  y^(r-1)
    fd = (outputs(model.step(x, u, eps)) - outputs(model.step(x, u, -eps))) / (2 * eps)
    drift, gain = model.output_affine(x)
    assert np.max(np.abs(fd - (drift + np.einsum("nij,nj->ni", gain, u)))) < 1e-6


def test_the_relative_degree_is_where_every_input_first_acts(model):
    """The gain of y^(r) has full row rank (the inputs steer y in every direction at order r),
    at states where the model is not singular (moving, for the dynamic unicycle)."""
    rng = np.random.default_rng(3)
    x = random_state(model, rng)
    if model.name == "unicycle_dynamic":
        x[:, 3] = np.abs(x[:, 3]) + 0.1
    _, gain = model.output_affine(x)
    assert np.all(np.linalg.matrix_rank(gain) == gain.shape[1] if gain.shape[1] <= 2 else
                  np.linalg.matrix_rank(gain) == 2)


def test_the_centre_of_a_kinematic_unicycle_cannot_be_steered_at_first_order():
    """Why the look-ahead point: p' = v e(theta) does not hold omega (relative degree 1 in v,
    omega only at the second derivative; not 3 as under (3.31))."""
    m = model_named("unicycle")
    x = np.array([[0.3, -0.2, 0.7]])
    turn = np.array([[0.1, 2.0]]), np.array([[0.1, -2.0]])
    eps = 1e-6
    pdot = [(m.step(x, u, eps)[:, :2] - x[:, :2]) / eps for u in turn]
    assert np.allclose(pdot[0], pdot[1], atol=1e-5)  # omega leaves p' unchanged
    qdot = [(m.output(m.step(x, u, eps))[0] - m.output(x)[0]) / eps for u in turn]
    assert np.linalg.norm(qdot[0] - qdot[1]) > 0.1  # ... but moves the look-ahead point


def test_the_look_ahead_offset_bounds_the_centre_distance():
    m = model_named("unicycle", lookahead_m=0.05)
    rng = np.random.default_rng(4)
    x = random_state(m, rng, 200)
    q = m.output(x)[0]
    assert np.allclose(np.linalg.norm(q - x[:, :2], axis=1), m.output_offset_m)


def test_omni_forward_kinematics_inverts_the_wheel_map():
    m = model_named("omni")
    theta = np.random.default_rng(5).uniform(-np.pi, np.pi, 20)
    prod = np.einsum("nij,njk->nik", m.inverse_kinematics(theta), m.forward_kinematics(theta))
    assert np.allclose(prod, np.eye(3), atol=1e-12)


def test_diff_drive_wheel_limits_are_exact_in_v_and_omega():
    m = model_named("diff_drive", wheel_radius_m=0.016, track_m=0.105, wheel_max=12.5)
    A, b = m.input_polytope()
    corners = np.array([[12.5, 12.5], [-12.5, 12.5], [12.5, -12.5]])
    assert np.all(corners @ A.T <= b + 1e-12)
    v, omega = m.twist(None, corners)
    assert v[0] == pytest.approx(0.016 * 12.5) and omega[0] == pytest.approx(0.0, abs=1e-12)
    assert omega[1] == pytest.approx(0.016 * 25 / 0.105)  # right wheel forward: counter-clockwise


def test_the_double_integrator_model_is_the_world_s_exact_step_bit_for_bit():
    m = model_named("double_integrator")
    rng = np.random.default_rng(6)
    p, v, u = rng.normal(size=(5, 2)), rng.normal(size=(5, 2)), rng.normal(size=(5, 2))
    p1, v1 = step_double_integrator(p, v, u, 0.002)
    assert np.array_equal(m.step(np.concatenate([p, v], axis=1), u, 0.002), np.concatenate([p1, v1], axis=1))


@pytest.mark.parametrize("name", NAMES)
def test_braking_is_admissible_and_does_not_speed_up(name):
    m = model_named(name)
    rng = np.random.default_rng(7)
    x = random_state(m, rng)
    u = m.brake(x, 0.02)
    assert np.all(m.admissible(u))
    speed = lambda z: np.linalg.norm(m.derivative(z, np.zeros_like(u))[:, :2], axis=1)  # noqa: E731
    assert np.all(speed(m.step(x, u, 0.02)) <= speed(x) + 1e-12)
