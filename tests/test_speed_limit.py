"""control.speed_limit: the bound from the sensing radius (models/rules.py), its rows
(agents/speed_limit.py), and pairs that first see each other at R at that speed."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from hocbf_swarm.agents.controller import Controller
from hocbf_swarm.agents.speed_limit import speed_rows
from hocbf_swarm.models.rules import max_safe_speed, sensing_radius_needed, speed_limit_mps
from hocbf_swarm.scenario import ScenarioError, ScenarioWarning, from_dict, load
from hocbf_swarm.simulate import simulate


def _rule_gap(v: float, R: float, D: float, t_r: float, a: float, alpha: float, u: float) -> float:
    """Left minus right side of the inequality `max_safe_speed` solves (its docstring)."""
    brake = v * v / alpha if math.isfinite(alpha) else 0.0
    path = u * a * (v + u * a) / alpha if math.isfinite(alpha) else 0.0
    return (R - 2 * v * t_r - brake) - (D + v * a + 0.5 * u * a * a + path)


def test_the_limit_is_the_largest_speed_that_meets_the_rule(rng):
    for _ in range(300):
        R, D = rng.uniform(1.0, 10.0), rng.uniform(0.1, 1.0)
        t_r, a, u = rng.uniform(0.01, 0.3), rng.uniform(0.01, 0.4), rng.uniform(0.5, 4.0)
        alpha = float(rng.choice([rng.uniform(0.3, 4.0), math.inf]))
        v = max_safe_speed(R, D, t_r, a, alpha, u)
        if v == 0.0:
            assert _rule_gap(0.0, R, D, t_r, a, alpha, u) <= 0.0  # nothing is safe
            continue
        assert abs(_rule_gap(v, R, D, t_r, a, alpha, u)) < 1e-9 * R
        assert _rule_gap(v * 1.001, R, D, t_r, a, alpha, u) < 0.0
    assert max_safe_speed(0.5, 0.5, 0.02, 0.04, 2.0, 2.0) == 0.0


def test_a_limit_nobody_can_keep_is_refused_naming_the_numbers():
    base = ["control.speed_limit=auto", "robots.sensing_radius=0.55", "robots.d_safe=0.5"]
    with pytest.raises(ScenarioError, match=r"control.speed_limit: no speed is safe: robots first seen at R = 0.55 m"):
        load("crossing", base)
    with pytest.raises(ScenarioError, match="control.speed_limit: auto needs a bounded share delay"):
        load("crossing", ["control.speed_limit=auto", "network.jitter=10ms", "network.jitter_distribution=normal"])
    for bad in ("-1", "0", "fast", "true"):
        with pytest.raises(ScenarioError, match=r"control.speed_limit: must be a speed > 0 in m/s"):
            load("crossing", [f"control.speed_limit={bad}"])
    assert speed_limit_mps(load("crossing", ["control.speed_limit=1.5"])) == 1.5
    assert speed_limit_mps(load("crossing")) is None  # "off", the thesis


def test_the_sensing_radius_rule_holds_by_construction_under_auto():
    sets = ["robots.sensing_radius=2.0", "network.delay=100ms"]
    with pytest.warns(ScenarioWarning, match="robots.sensing_radius=2.0 m is below"):
        load("swap_circle", sets)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ScenarioWarning)
        s = load("swap_circle", [*sets, "control.speed_limit=auto"])
    needed, closing = sensing_radius_needed(s)
    assert needed <= 2.0 and closing <= 2 * speed_limit_mps(s) + 1e-12


def test_a_double_integrator_meeting_the_row_stays_below_the_limit_over_the_step(rng):
    T, u_max, limit = 0.02, 2.0, 1.5
    met = 0
    for _ in range(2000):
        v = rng.normal(0, 1.0, 2) * rng.uniform(0, 1.0)
        if v @ v > limit**2 - (u_max * T) ** 2:
            continue
        u = rng.uniform(-1, 1, 2) * u_max / math.sqrt(2)
        rows = speed_rows(limit, v, np.zeros(2), np.eye(2), T, u_max, 2, 2.0)
        if rows.A @ u >= rows.b - 1e-12:
            met += 1
            for t in np.linspace(0, T, 5):
                assert np.linalg.norm(v + t * u) <= limit + 1e-12
        brake = -u_max * 0.9 * v / max(np.linalg.norm(v), 1e-12)
        assert np.all(rows.A @ brake >= rows.b - 1e-12)  # braking meets it
    assert met > 500


def test_the_row_is_the_derivative_of_the_speed_barrier():
    """-2 y'.(drift + G u) is d/dt of -||y'||^2 (finite differences on y' + dt y'')."""
    y_dot, drift = np.array([0.7, -0.4]), np.array([0.1, 0.3])
    G, u = np.array([[1.2, 0.3], [-0.2, 0.8]]), np.array([0.5, -0.9])
    rows = speed_rows(2.0, y_dot, drift, G, 0.02, 1.0, 2)
    eps = 1e-6
    y_ddot = drift + G @ u
    fd = -(np.sum((y_dot + eps * y_ddot) ** 2) - np.sum((y_dot - eps * y_ddot) ** 2)) / (2 * eps)
    h = 2.0**2 - (1.0 * 0.02) ** 2 - y_dot @ y_dot
    assert rows.A @ u - rows.b[0] == pytest.approx(fd + h / 0.02, abs=1e-6)


def test_above_the_limit_the_row_asks_no_more_than_braking():
    v = np.array([3.0, 0.0])
    rows = speed_rows(1.0, v, np.zeros(2), np.eye(2), 0.02, 2.0, 2, brake_accel=1.9)
    assert rows.A @ np.array([-1.9, 0.0]) >= rows.b[0] - 1e-12 > 0


def test_a_kinematic_robot_s_rows_bound_its_output_speed(rng):
    drift = np.zeros(2)
    for _ in range(200):
        G = rng.normal(0, 1, (2, 2))
        rows = speed_rows(0.6, None, drift, G, 0.02, 1.0, 1)
        assert rows.A.shape == (16, 2)
        u = rng.normal(0, 2.0, 2)
        if np.all(rows.A @ u >= rows.b):
            assert np.linalg.norm(drift + G @ u) <= 0.6 + 1e-12


def test_the_controller_adds_rows_only_below_the_model_s_own_bound():
    fast = load("crossing", ["robots.model=unicycle", "control.speed_limit=5.0"])
    slow = load("crossing", ["robots.model=unicycle", "control.speed_limit=0.2"])
    assert Controller(fast, 0).speed_limit is None  # its speed_bound is below 5 m/s
    c = Controller(slow, 0)
    assert c.speed_limit == 0.2
    x = np.zeros(len(c.model.state_names))
    x[:2] = fast.starts[0]
    c.step(x, [], 0.0)
    assert len(c.last_rows.b) >= 16


def _pair(angle_deg: float, offset_m: float, R: float, delay: str, limit: str) -> tuple[float, float, float]:
    """Two double integrators from 8 m out, crossing at `angle_deg` through (about) the centre:
    (min distance, max speed, the limit)."""
    a = math.radians(angle_deg)
    L = 8.0
    s = from_dict({
        "workspace": {"lower": [-12.0, -12.0], "upper": [12.0, 12.0], "walls": False},
        "robots": {"start": [[-L, offset_m], [-L * math.cos(a), -L * math.sin(a)]],
                   "goal": [[L, offset_m], [L * math.cos(a), L * math.sin(a)]],
                   "d_safe": 0.5, "sensing_radius": R, "u_max": 2.0},
        "control": {"barrier": "backup", "margin": "auto", "speed_limit": limit},
        "estimator": "split_predict", "duration_s": 8.0, "network": {"delay": delay},
    })
    r = simulate(s, network=True)
    dist = np.linalg.norm(r.p[:, 0] - r.p[:, 1], axis=1).min()
    speed = np.linalg.norm(np.diff(r.p, axis=0), axis=2).max() / s.world.physics_dt_s
    return float(dist), float(speed), speed_limit_mps(s) or math.inf


def test_pairs_that_first_meet_at_R_at_the_limit_always_brake_in_time(rng):
    """Random crossings (angle, offset, R, delay) with the recommended configuration: at
    "auto" no pair comes within d_safe and no robot exceeds the limit; the same crossings
    with the limit off (the robots reach ~5 m/s) collide."""
    collided_without = 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ScenarioWarning)  # "off" is below the rule, on purpose
        for _ in range(5):
            angle, offset = rng.uniform(90, 180), rng.uniform(-0.3, 0.3)
            R, delay = rng.uniform(1.5, 3.0), str(rng.choice(["0ms", "50ms", "100ms"]))
            dist, speed, limit = _pair(angle, offset, R, delay, "auto")
            assert dist > 0.5 and speed <= limit + 1e-9, (angle, offset, R, delay, dist, speed, limit)
            dist_off, speed_off, _ = _pair(angle, offset, R, delay, "off")
            collided_without += dist_off <= 0.5
            assert speed_off > 2 * limit
    assert collided_without >= 1


def test_a_lockstep_run_keeps_the_bound_and_reports_it(tmp_path):
    """The real loop (nodes, codec, world) in process: the world's true speeds stay below a
    bound that binds, and summary.json names it."""
    import contextlib
    import io
    import json

    from hocbf_swarm.inproc import run_inproc
    from hocbf_swarm.world.recorder import load_trajectories

    s = load("crossing", ["control.speed_limit=0.4", "time.mode=lockstep", "time.transport=inproc",
                          "duration_s=2", "world.figures=false"])
    with contextlib.redirect_stdout(io.StringIO()):
        run_inproc(s, tmp_path)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["controller"]["speed_limit_mps"] == 0.4
    speed = np.linalg.norm(load_trajectories(tmp_path)["v"], axis=2)
    assert 0.39 < speed.max() <= 0.4 + 1e-9
