"""control.speed_ramp_mps2: a kinematic robot's speed grows by at most rho T a step, and its
neighbours bound how far it can have moved since its share by the speed it shared
(agents/margins.kinematic_error_bound, agents/controller.Controller.keep_ramp)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hocbf_swarm.agents.controller import Controller
from hocbf_swarm.agents.margins import kinematic_error_bound
from hocbf_swarm.api import run
from hocbf_swarm.models.config import robot_models
from hocbf_swarm.scenario import ScenarioError, load

RECOMMENDED = ["control.barrier=backup", "control.margin=auto", "estimator=split_predict", "control.speed_limit=auto"]


@settings(max_examples=300, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), ramp=st.floats(0.1, 10.0), period=st.sampled_from([0.01, 0.02, 0.05]),
       top=st.floats(0.2, 2.0), steps=st.integers(1, 40), part=st.floats(0.0, 0.999))
def test_a_ramped_robot_stays_within_the_bound_its_neighbours_use(seed, ramp, period, top, steps, part):
    """Commanded velocities w_0 (the shared one), w_1, ... each held for T, any direction, with
    |w_m+1| <= min(S, |w_m| + rho T): where the robot is after an age a (as received, and
    brought forward at the shared velocity) and how far its velocity then is from the shared
    one are within the bound, whatever the speeds did (the largest growth half the time, one
    heading half the time)."""
    rng = np.random.default_rng(seed)
    speeds = [float(rng.uniform(0.0, top))]
    for _ in range(steps):
        grow = speeds[-1] + ramp * period if rng.random() < 0.5 else rng.uniform(0.0, speeds[-1] + ramp * period)
        speeds.append(min(top, float(grow)))
    # one heading throughout (the farthest it can go) or a new one each step
    angles = rng.uniform(-np.pi, np.pi, 1 if rng.random() < 0.5 else len(speeds)) * np.ones(len(speeds))
    w = np.array(speeds)[:, None] * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    age = (steps - 1 + part) * period
    held = np.full(steps, period)
    held[-1] = part * period
    moved = (w[:steps] * held[:, None]).sum(axis=0)
    now = w[min(int(age / period), steps)]
    bound, vel_bound = kinematic_error_bound(np.array([age, age]), np.array([speeds[0]] * 2), np.array([top, top]),
                                             ["none", "velocity"], np.array([ramp, ramp]))
    tol = 1e-12
    assert np.linalg.norm(moved) <= bound[0] + tol
    assert np.linalg.norm(moved - w[0] * age) <= bound[1] + tol
    assert np.linalg.norm(now - w[0]) <= vel_bound[0] + tol
    # and never looser than without the ramp
    old, old_vel = kinematic_error_bound(np.array([age, age]), np.array([speeds[0]] * 2), np.array([top, top]),
                                         ["none", "velocity"])
    assert np.all(bound <= old) and np.all(vel_bound <= old_vel)


def test_without_a_ramp_the_bound_is_the_old_one_to_the_bit():
    rng = np.random.default_rng(3)
    age, speed, top = rng.uniform(0, 0.5, 200), rng.uniform(0, 1, 200), rng.uniform(0.5, 1.5, 200)
    kinds = ["none" if k else "velocity" for k in rng.random(200) < 0.5]
    pos, vel = kinematic_error_bound(age, speed, top, kinds)
    pos_inf, vel_inf = kinematic_error_bound(age, speed, top, kinds, np.full(200, np.inf))
    as_received = np.array([k == "none" for k in kinds])
    assert np.array_equal(pos, np.where(as_received, top * age, (speed + top) * age))
    assert np.array_equal(vel, speed + top)
    assert np.array_equal(pos, pos_inf) and np.array_equal(vel, vel_inf)


def test_neighbours_use_a_ramp_only_where_the_shares_bound_the_speed():
    """Lockstep with every command applied in its own period: the ramp bounds a kinematic
    neighbour; realtime, faults on actuation (an older, faster command may still be applied)
    or sensed states: it does not (its own robot still ramps)."""
    ramp = ["control.speed_ramp_mps2=2"]
    book = Controller(load("stress/swap10_diff_drive", ramp), 0).book
    assert book.kinematic_ramps is not None and np.all(book.kinematic_ramps == 2.0)
    mixed = Controller(load("stress/swap10_mixed", ramp), 0)
    kinematic = np.array([m.relative_degree == 1 for m in robot_models(load("stress/swap10_mixed", ramp))])
    assert np.array_equal(np.isfinite(mixed.book.kinematic_ramps), kinematic)
    for other in (["time.mode=realtime"], ['network.channels=["share", "act"]', "network.delay=20ms"],
                  ["network.neighbour_states=sensed"]):
        c = Controller(load("stress/swap10_diff_drive", [*ramp, *other]), 0)
        assert c.book.kinematic_ramps is None and c.speed_ramp == 2.0
    assert Controller(load("stress/swap10_diff_drive"), 0).speed_ramp is None
    assert Controller(load("stress/swap8", ramp), 0).speed_ramp is None  # a double integrator has its own bound


def test_a_bad_ramp_names_the_key_and_the_value():
    for bad in ("-1", "inf", "nan"):
        with pytest.raises(ScenarioError, match=r"control\.speed_ramp_mps2: must be.*\(got"):
            load("stress/swap10_diff_drive", [f"control.speed_ramp_mps2={bad}"])


def test_the_ramp_is_kept_in_a_run_and_gets_the_jammed_swap_through(tmp_path):
    """Ten differential drives swapping under 100 ms + 30 % loss, the recommended configuration:
    without the ramp they jam in a ring around the centre (none of 10 goals in 20 s at this
    seed, 4 in 40 s: each takes the one ahead of it to be anywhere its top speed reaches over
    the age of its share); with it (6 in 20 s, 10 in 40 s) every commanded speed grows by at
    most rho T a period (checked on the applied wheel speeds the world recorded), no robot
    collides and more robots reach their goals."""
    ramp = 2.0
    sets = [*RECOMMENDED, f"control.speed_ramp_mps2={ramp}", "network.delay=100ms", "network.loss=30%",
            "duration_s=20"]
    result = run("stress/swap10_diff_drive", sets, tmp_path / "ramp")
    assert result.completed and result.collisions == 0
    s = load("stress/swap10_diff_drive", sets)
    model = robot_models(s)[0]
    table = result.timeseries()
    robot, t = table.column("robot").to_numpy(), table.column("t_s").to_numpy()
    u = np.stack([table.column("input_0").to_numpy(), table.column("input_1").to_numpy()], axis=1)
    period = 1.0 / s.control.rate_hz
    for i in range(s.n_robots):
        mine = np.flatnonzero(robot == i)
        mine = mine[np.argsort(t[mine], kind="stable")]
        v, omega = (u[mine] @ model.wheel_map().T).T
        speed = np.hypot(v, model.lookahead_m * omega)
        assert speed.max() > 0.5  # it did move
        periods = np.maximum(1.0, np.ceil(np.diff(t[mine]) / period - 1e-9))
        assert np.all(np.diff(speed) <= ramp * period * periods + 1e-9)
    baseline = run("stress/swap10_diff_drive", [s_ for s_ in sets if not s_.startswith("control.speed_ramp")],
                   tmp_path / "jump")
    assert baseline.collisions == 0
    assert result.goals_reached > baseline.goals_reached


def test_a_model_whose_output_drifts_is_refused_a_ramp():
    """The ramp is kept by scaling the input (y' = G u); a user's model with a drift is refused."""
    from hocbf_swarm.models.planar import Unicycle

    class Drifting(Unicycle):
        def output_affine(self, x):
            drift, gain = super().output_affine(x)
            return drift + 0.1, gain

    s = load("stress/swap10_unicycle", ["control.speed_ramp_mps2=2"])
    with pytest.raises(ValueError, match=r"speed_ramp_mps2 = 2.0: the unicycle model's safety output drifts"):
        Controller(s, 0, models=[Drifting()] * s.n_robots)
    assert Controller(s, 0).speed_ramp == 2.0
