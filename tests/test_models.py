"""Robot models (models/): true dynamics against a fine reference, safety outputs against
finite differences of the true flow, input polytopes, the relative degrees they claim."""

from __future__ import annotations

import numpy as np
import pytest

from hocbf_swarm.models import model_named
from hocbf_swarm.models.base import rk4
from hocbf_swarm.models.double_integrator import step_double_integrator
from hocbf_swarm.spec import registry

NAMES = ["double_integrator", "unicycle", "diff_drive", "omni", "unicycle_dynamic"]
# The Robotarium simulator's GRITSbot (rps/robotarium_abc.py), as scenarios/robotarium_like.toml
GRITSBOT = {"wheel_radius_m": 0.016, "track_m": 0.11, "wheel_max": 12.5, "lookahead_m": 0.025}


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
    assert set(NAMES) <= set(registry.names("model"))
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
    m = model_named("diff_drive", **GRITSBOT)
    A, b = m.input_polytope()
    corners = np.array([[12.5, 12.5], [-12.5, 12.5], [12.5, -12.5]])
    assert np.all(corners @ A.T <= b + 1e-12)
    v, omega = m.twist(None, corners)
    assert v[0] == pytest.approx(0.016 * 12.5) and omega[0] == pytest.approx(0.0, abs=1e-12)
    assert omega[1] == pytest.approx(0.016 * 25 / 0.11)  # right wheel forward: counter-clockwise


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


# -- pair rows for any model -----------------------------------------------------------------

from barrier_helpers import pair_rows as hocbf_pair_rows  # noqa: E402

from hocbf_swarm.agents.hocbf import pair_rows  # noqa: E402


def world_frame(model, x, u):
    """What robot j shares: y, y', and y'' under its input (for the finite-difference truth)."""
    outs = model.output(x)
    drift, gain = model.output_affine(x)
    top = drift + np.einsum("nij,nj->ni", gain, u)
    if model.relative_degree == 1:
        return outs[0], top, None
    return outs[0], outs[1], top


def test_the_generic_rows_of_a_point_mass_are_the_thesis_rows():
    """A model that is the double integrator in all but its flag goes through the generic
    transform (A = grad h G, the drift's term in b): the same rows as (3.41) to rounding."""
    import dataclasses

    m = model_named("double_integrator")

    @dataclasses.dataclass(frozen=True)
    class GenericPointMass(type(m)):
        inputs_are_output_accel = False

    rng = np.random.default_rng(8)
    p_i, v_i = rng.normal(size=2), rng.normal(size=2)
    p_j, v_j, u_j = rng.normal(size=(4, 2)), rng.normal(size=(4, 2)), rng.normal(size=(4, 2))
    ours = hocbf_pair_rows(GenericPointMass(), np.concatenate([p_i, v_i]), p_j, v_j, u_j, 0.4, 1.5, 0.5)
    thesis = pair_rows(p_i, v_i, p_j, v_j, u_j, 0.4, 1.5, 0.5)
    assert np.allclose(ours.A, thesis.A, rtol=0, atol=1e-12) and np.allclose(ours.b, thesis.b, rtol=0, atol=1e-12)
    exact = hocbf_pair_rows(m, np.concatenate([p_i, v_i]), p_j, v_j, u_j, 0.4, 1.5, 0.5)
    assert exact.A.tobytes() == thesis.A.tobytes() and exact.b.tobytes() == thesis.b.tobytes()


@pytest.mark.parametrize("name_i", NAMES)
@pytest.mark.parametrize("name_j", ["double_integrator", "unicycle", "omni"])
def test_pair_rows_hold_psi_along_the_true_flow_of_both_robots(name_i, name_j):
    """A u_i - b = psi_r (h' + gamma h, or h'' + 2 gamma h' + gamma^2 h), with the true u_j as
    the estimate, against finite differences of h along both robots' true dynamics."""
    mi, mj = model_named(name_i), model_named(name_j)
    rng = np.random.default_rng(9)
    gamma, d = 1.3, 0.3
    for _ in range(5):
        xi, ui = random_state(mi, rng, 1), random_input(mi, rng, 1)
        xj, uj = random_state(mj, rng, 1), random_input(mj, rng, 1)
        y_j, y_j_dot, y_j_top = world_frame(mj, xj, uj)
        if mi.relative_degree == 2 and y_j_top is None:  # j's y'' from its y' (a first-order model)
            eps = 1e-6
            ahead, behind = world_frame(mj, mj.step(xj, uj, eps), uj)[1], world_frame(mj, mj.step(xj, uj, -eps), uj)[1]
            y_j_top = (ahead - behind) / (2 * eps)
        rows = hocbf_pair_rows(mi, xi[0], y_j, y_j_dot, y_j_top, d, gamma)
        psi = rows.A @ ui[0] - rows.b

        def h(t):
            a, b = mi.output(mi.step(xi, ui, t))[0], mj.output(mj.step(xj, uj, t))[0]
            return float(np.sum((a - b) ** 2) - d**2)

        e = 1e-4
        h0, hp, hm = h(0.0), h(e), h(-e)
        h_dot, h_ddot = (hp - hm) / (2 * e), (hp - 2 * h0 + hm) / e**2
        truth = h_dot + gamma * h0 if mi.relative_degree == 1 else h_ddot + 2 * gamma * h_dot + gamma**2 * h0
        assert psi[0] == pytest.approx(truth, rel=1e-4, abs=1e-4)


def test_the_qp_over_a_model_polytope_matches_brute_force():
    """SafetyQP with a wheel-speed box (and after set_polytope) against a dense grid."""
    from hocbf_swarm.agents.qp import QPStatus, SafetyQP

    rng = np.random.default_rng(10)
    m = model_named("diff_drive", **GRITSBOT)
    A_poly, b_poly = m.input_polytope()
    qp = SafetyQP(2, 3, 1.0, polytope=(A_poly, b_poly))
    g = np.linspace(-m.wheel_max, m.wheel_max, 801)
    grid = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    for trial in range(20):
        if trial == 10:  # a state-dependent polytope: the box seen through a rotation
            R = np.array([[0.8, -0.6], [0.6, 0.8]])
            A_poly = A_poly @ R.T
            qp.set_polytope(A_poly, b_poly)
            grid = grid @ R.T
        A, b = rng.normal(size=(3, 2)), rng.normal(size=3) * 5
        u_nom = rng.normal(size=2) * 10
        result = qp.solve(u_nom, A, b)
        ok = np.all(grid @ A.T >= b, axis=1) & np.all(grid @ A_poly.T <= b_poly + 1e-9, axis=1)
        if not ok.any():
            continue
        best = np.min(np.sum((grid[ok] - u_nom) ** 2, axis=1))
        assert result.status is QPStatus.SOLVED
        assert np.all(A @ result.u >= b - 1e-3) and np.all(A_poly @ result.u <= b_poly + 1e-6)
        assert np.sum((result.u - u_nom) ** 2) <= best + 1e-2 * max(1.0, best) ** 0.5


def test_a_unicycle_step_traces_the_exact_arc_and_its_straight_limit():
    from hocbf_swarm.models.planar import heading, unicycle_step

    x = np.array([[1.0, 2.0, 0.3], [0.0, 0.0, -1.0]])
    v, omega, dt = np.array([0.8, 0.5]), np.array([1.2, 0.0]), 0.1
    after = unicycle_step(x, v, omega, dt)
    radius = v[0] / omega[0]  # on a circle of radius v / omega about the centre of turning
    centre = x[0, :2] + radius * heading(np.array([x[0, 2]]))[1][0]
    assert np.linalg.norm(after[0, :2] - centre) == pytest.approx(radius, rel=1e-12)
    assert after[0, 2] == pytest.approx(0.3 + 1.2 * dt)
    assert np.allclose(after[1, :2], 0.5 * dt * np.array([np.cos(-1.0), np.sin(-1.0)]))  # omega = 0: a line


@pytest.mark.parametrize("name", NAMES)
def test_the_speed_aware_acceleration_bound_holds_along_every_input_history_and_is_attained(name):
    """models/base.accel_bound_within: over a horizon t from speed s_0, ||y''|| never exceeds
    it under admissible inputs that keep the model's speed limit (the dynamic unicycle's own
    row); it is never above the constant `accel_bound`; full throttle and full turn from s_0
    reach it at the end of the horizon when that is below s_max."""
    model = model_named(name)
    if model.relative_degree != 2:
        return  # a kinematic model's output acceleration is not what its margins bound
    rng = np.random.default_rng(7)
    dt = 0.004
    for _ in range(60):
        horizon = float(rng.uniform(0.02, 0.6))
        x = random_state(model, rng, 1)
        if name == "unicycle_dynamic":
            x[0, 3] = rng.uniform(-1.0, 1.0) * model.s_max
        speed0 = float(np.linalg.norm(model.output(x)[1][0]))
        bound = float(model.accel_bound_within(np.array([speed0]), np.array([horizon]))[0])
        assert bound <= model.accel_bound + 1e-12
        for _ in range(int(round(horizon / dt))):
            u = np.clip(random_input(model, rng, 1) * 10, *_input_box(model))  # at the corners, mostly
            if name == "unicycle_dynamic" and abs(x[0, 3] + u[0, 0] * dt) > model.s_max:
                u[0, 0] = 0.0  # the speed row's answer at the limit
            assert float(np.linalg.norm(model.output_accel(x, u)[0])) <= bound + 1e-9
            x = model.step(x, u, dt)
    if name == "unicycle_dynamic":
        s0, t = 0.2, 0.3
        x = np.array([[0.0, 0.0, 0.0, s0]])
        u = np.array([[model.a_max, model.omega_max]])
        for _ in range(int(round(t / dt))):
            x = model.step(x, u, dt)
        reached = float(np.linalg.norm(model.output_accel(x, u)[0]))
        assert reached == pytest.approx(float(model.accel_bound_within(np.array([s0]), np.array([t]))[0]), rel=1e-9)
        assert reached < 0.6 * model.accel_bound  # and well below the constant bound


def _input_box(model) -> tuple[np.ndarray, np.ndarray]:
    """The model's input box (every built-in model of relative degree 2 has one, or a disc
    inside it)."""
    A, b = model.input_polytope()
    if A.shape[0] == 2 * A.shape[1] and np.allclose(np.abs(A).sum(axis=1), 1.0):
        hi = np.array([b[k] for k in range(A.shape[0]) if A[k].max() > 0])
        return -hi, hi
    r = float(np.min(b)) / np.sqrt(A.shape[1])  # a polygon round a disc: the box inside it
    return -np.full(A.shape[1], r), np.full(A.shape[1], r)
