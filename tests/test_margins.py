"""Margins (agents/margins.py): the state-error bounds hold for any admissible input history
and are attained, and a condition met at a sample keeps the true distance over the hold."""

from __future__ import annotations

import numpy as np
import pytest

from hocbf_swarm.agents import backup, braking
from hocbf_swarm.agents.barriers import make_barrier
from hocbf_swarm.agents.controller import Controller
from hocbf_swarm.agents.estimators import PeerState
from hocbf_swarm.agents.margins import state_error_bound
from hocbf_swarm.agents.qp import QPStatus
from hocbf_swarm.scenario import from_dict

U_MAX = 2.0


def history(rng, age: float, pieces: int = 8) -> np.ndarray:
    """A piecewise-constant input history with ||u|| <= u_max, one input per piece."""
    angle = rng.uniform(0, 2 * np.pi, pieces)
    norm = U_MAX * np.sqrt(rng.uniform(0, 1, pieces))
    return norm[:, None] * np.stack([np.cos(angle), np.sin(angle)], 1)


def roll(p, v, inputs, age):
    dt = age / len(inputs)
    for u in inputs:
        p, v = p + v * dt + 0.5 * u * dt**2, v + u * dt
    return p, v


@pytest.mark.parametrize("extrapolation", ["none", "velocity", "input"])
def test_state_error_bounds_hold_for_every_input_history(rng, extrapolation):
    worst_p = worst_v = 0.0
    for _ in range(2000):
        age = rng.uniform(0.0, 0.3)
        p0, v0 = rng.normal(0, 1, 2), rng.normal(0, 1.5, 2)
        u_last = history(rng, age, 1)[0]
        p_true, v_true = roll(p0, v0, history(rng, age), age)
        if extrapolation == "none":
            p_est, v_est = p0, v0
        elif extrapolation == "velocity":
            p_est, v_est = p0 + v0 * age, v0
        else:
            p_est, v_est = p0 + v0 * age + 0.5 * u_last * age**2, v0 + u_last * age
        bound_p, bound_v = state_error_bound(age, np.linalg.norm(v0), U_MAX, extrapolation)
        assert np.linalg.norm(p_true - p_est) <= bound_p + 1e-12
        assert np.linalg.norm(v_true - v_est) <= bound_v + 1e-12
        if age > 0.05:
            worst_p = max(worst_p, np.linalg.norm(p_true - p_est) / bound_p)
            worst_v = max(worst_v, np.linalg.norm(v_true - v_est) / bound_v)
    assert worst_p > 0.5 and worst_v > 0.5  # the bounds are not loose by orders of magnitude


def test_velocity_bound_is_attained_by_a_constant_full_input():
    age = 0.2
    p, v = roll(np.zeros(2), np.zeros(2), np.array([[U_MAX, 0.0]] * 4), age)
    bound_p, bound_v = state_error_bound(age, 0.0, U_MAX, "velocity")
    assert np.linalg.norm(p) == pytest.approx(bound_p) and np.linalg.norm(v) == pytest.approx(bound_v)


def pair_scenario(barrier: str) -> dict:
    return {"workspace": {"lower": [0.0, 0.0], "upper": [20.0, 20.0]}, "dim": 2,
            "robots": {"start": [[5.0, 5.0], [15.0, 15.0]], "goal": [[15.0, 15.0], [5.0, 5.0]],
                       "d_safe": 0.5, "u_max": U_MAX, "sensing_radius": 30.0},
            "control": {"barrier": barrier, "margin": "auto", "gamma": 2.0}, "estimator": "split"}


def in_safe_set(ctrl: Controller, p: np.ndarray, v: np.ndarray) -> bool:
    """The barrier's safe set at the sample, with the robots' widened clearance: h >= 0 and,
    for the HOCBF, psi_1 >= 0 too (Theorem 3.4 keeps C_1 and C_2 invariant, not the rest)."""
    D = ctrl.d_safe
    if ctrl.barrier.name == "hocbf":
        dp, dv = p[0] - p[1], v[0] - v[1]
        h = dp @ dp - D**2
        return h >= 0 and 2 * dp @ dv + ctrl.gamma * h >= 0
    if ctrl.barrier.name == "braking":
        dist = braking.pair_distance(p[0], v[0], p[1][None], v[1][None])
        return bool(braking.braking_h(dist, D, 2 * ctrl.alpha)[0][0] >= 0)
    return bool(backup.pair_backup(p[0], v[0], p[1][None], v[1][None], ctrl.alpha, D).h[0] >= 0)


@pytest.mark.parametrize("barrier", ["hocbf", "braking", "backup"])
def test_inputs_meeting_the_rows_at_a_sample_keep_the_true_distance_over_the_hold(rng, barrier):
    """Random pairs near the boundary of the barrier's safe set (both sharing the pair
    constraint), each robot's input from its own QP at the sample with exact knowledge of the
    other, both inputs held for the control period: the true distance never drops below
    d_safe inside the interval. (A sufficient bound: random states like these kept d_safe at
    10 Hz even with control.margin = 0.)"""
    s = from_dict(pair_scenario(barrier))
    ctrl = [Controller(s, 0), Controller(s, 1)]
    T = ctrl[0].dt_s
    tau = np.linspace(0.0, T, 41)[:, None]
    held = 0
    for _ in range(3000):
        bearing = rng.uniform(0, 2 * np.pi)
        gap0 = rng.uniform(0.51, 0.9)  # near the boundary, where the hold matters
        p = np.array([[10.0, 10.0], [10.0 + gap0 * np.cos(bearing), 10.0 + gap0 * np.sin(bearing)]])
        v = rng.normal(0, 0.6, (2, 2))
        if not in_safe_set(ctrl[0], p, v):
            continue
        outs = [c.step(np.concatenate([p[i], v[i]]), [PeerState(1 - i, 1, 0.0, p[1 - i], v[1 - i], np.zeros(2))], 0.0)
                for i, c in enumerate(ctrl)]
        if any(o.status is not QPStatus.SOLVED for o in outs):
            continue
        gap = (p[0] - p[1]) + (v[0] - v[1]) * tau + 0.5 * (outs[0].u - outs[1].u) * tau**2
        assert np.sqrt((gap**2).sum(1)).min() >= s.robots.d_safe - 1e-9
        held += 1
    assert held > 500


def test_sampling_margins_are_millimetres_at_fifty_hertz():
    for barrier in ("hocbf", "braking", "backup"):
        ctrl = Controller(from_dict(pair_scenario(barrier)), 0)
        assert ctrl.dt_s == 0.02 and ctrl.alpha == pytest.approx(1.96, abs=0.01)
        pair, obstacle = ctrl.barrier.sampling_margins(ctrl.setup)
        assert 0 < obstacle < pair < 0.006
        assert ctrl.d_safe == pytest.approx(0.5 + pair)
    with pytest.raises(ValueError, match="unknown barrier 'cbf'"):
        make_barrier("cbf")


@pytest.mark.parametrize("kind", ["none", "velocity", "input"])
def test_one_neighbours_bound_is_a_batchs_to_the_bit(kind):
    """state_error_bound on one age (numpy scalars) and on many (arrays) give the same bits: an
    age squared as a**2 went through C's pow() for a scalar, 1 ulp off the product for ~1 age
    in 2,000, and estimate_many then disagreed with estimate (caught by CI, 2026-12-19)."""
    rng = np.random.default_rng(7)
    ages, bounds = rng.uniform(0.0, 6.0, 4000), rng.uniform(0.1, 5.0, 4000)
    many_pos, many_vel = state_error_bound(ages, 0.3, bounds, kind)
    one = [state_error_bound(float(a), 0.3, float(u), kind) for a, u in zip(ages, bounds)]
    assert np.array_equal(many_pos, [float(p) for p, _ in one]) and np.array_equal(many_vel, [float(v) for _, v in one])


def test_a_kinematic_neighbours_state_error_stays_within_its_bound_whatever_its_commands():
    # Its velocity jumps with each command: the acceleration bound of a held input would
    # allow 3 cm after 0.12 s where a reversal moves it 24 cm.
    from hocbf_swarm.agents.margins import kinematic_error_bound, state_error_bound
    from hocbf_swarm.models.base import model_named

    rng = np.random.default_rng(4)
    for name in ("unicycle", "diff_drive", "omni"):
        model = model_named(name)
        S, T = float(model.speed_bound), 0.02
        A, b = model.input_polytope()
        worst = {"none": 0.0, "velocity": 0.0}
        beyond_held = 0.0  # how far the held-input bound falls short
        for _ in range(300):
            x = model.state_from(rng.uniform(2, 8, 2), np.zeros(2), rng.uniform(-np.pi, np.pi, 1))
            x = x[None, :]
            u = rng.uniform(-1, 1, size=len(model.input_names)) * 50
            u = u * min(1.0, float(np.min(b / np.maximum(A @ u, 1e-12))))  # on the box's boundary
            y0, v0 = model.output(x)[0][0], model.output_velocity(x, u[None, :])[0]
            steps = int(rng.integers(1, 15))
            for k in range(steps):  # the worst: turn round at the next command, then random
                w = -u if k == 0 else rng.uniform(-1, 1, size=len(u)) * 50
                w = w * min(1.0, float(np.min(b / np.maximum(A @ w, 1e-12))))
                x = model.step(x, w[None, :], T)
            a = steps * T
            y = model.output(x)[0][0]
            speed = float(np.linalg.norm(v0))
            for kind, guess in (("none", y0), ("velocity", y0 + v0 * a)):
                err = float(np.linalg.norm(y - guess))
                bound = kinematic_error_bound(np.array([a]), np.array([speed]), np.array([S]), [kind])[0][0]
                assert err <= bound + 1e-9, (name, kind, err, bound)
                worst[kind] = max(worst[kind], err / bound)
                if kind == "velocity":
                    held = float(state_error_bound(a, 0.0, model.accel_bound, "velocity")[0])
                    beyond_held = max(beyond_held, err - held)
        assert worst["velocity"] > 0.5  # the bound is near what a reversal does
        assert beyond_held > 0.05  # ... and the held input's bound is no bound here
