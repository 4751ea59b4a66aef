"""The backup barrier for planar robots (agents/barriers/backup.py): every built-in model is
served; in the safe set, braking (rest for a kinematic robot, braking along the velocity for
the dynamic unicycle) meets every row, so the QP always has an answer; a mixed swarm under
delay with the recommended configuration does not collide."""

from __future__ import annotations

import numpy as np
import pytest

from hocbf_swarm.agents.barriers.backup import Backup
from hocbf_swarm.agents.controller import Controller
from hocbf_swarm.agents.estimators import PeerState
from hocbf_swarm.agents.qp import QPStatus
from hocbf_swarm.models.base import ModelBase
from hocbf_swarm.models.config import robot_models
from hocbf_swarm.scenario import load

RECOMMENDED = ["control.barrier=backup", "control.margin=auto", "estimator=split_predict", "control.deadlock_after_s=1"]


def test_the_backup_barrier_serves_every_built_in_model_and_names_why_not_for_others():
    s = load("heterogeneous", RECOMMENDED)
    assert {m.name for m in robot_models(s)} == {"double_integrator", "unicycle", "diff_drive", "omni",
                                                  "unicycle_dynamic"}
    assert all(Backup().serves(m) is None for m in robot_models(s))

    class Drifting(ModelBase):  # relative degree 2, braking not along its velocity
        name = "drifting"
        relative_degree = 2
        output_offset_m = 0.0
        braking_accel = 1.0

    why = Backup().serves(Drifting())
    assert why is not None and "brakes_along_velocity" in why and "hocbf" in why


def safe_states(s, i: int, rng, tries: int = 1000):
    """Robot i's states and neighbours closing in on it, where every barrier still holds
    along the braking paths (kinematic robots: at rest; the others: braking along their
    velocities at their models' capabilities, both robots of a pair, agents/backup.pair_backup):
    far enough from the walls and the boxes, and from each other by the controller's own
    clearance and 45 cm more (its derived margins for a state 40 ms old held for a period, and
    the neighbours' output offsets)."""
    from hocbf_swarm.agents.backup import pair_backup

    models = robot_models(s)
    model = models[i]
    probe = Controller(s, i)
    clearance = probe.d_safe + 0.45  # beyond what the derived margins and the offsets add
    lower, upper = np.asarray(s.workspace.lower), np.asarray(s.workspace.upper)
    boxes = [(np.asarray(o.lower), np.asarray(o.upper)) for o in s.obstacles]
    for _ in range(tries):
        p = rng.uniform(lower + 1.5, upper - 1.5)
        if any(np.all(p > lo - 1.2) and np.all(p < hi + 1.2) for lo, hi in boxes):
            continue
        speed = float(rng.uniform(0.0, 0.9 * model.speed_bound if np.isfinite(model.speed_bound) else 1.5))
        heading = float(rng.uniform(-np.pi, np.pi))
        v = speed * np.array([np.cos(heading), np.sin(heading)])
        x = model.state_from(p, v, np.array([heading, speed])[:len(model.extra_names)])
        y, y_dot = probe.state(x).y, probe.state(x).y_dot
        peers, safe = [], True
        for j in range(s.n_robots):
            if j == i:
                continue
            a = rng.uniform(-np.pi, np.pi)
            q = y + rng.uniform(clearance, clearance + 1.2) * np.array([np.cos(a), np.sin(a)])
            w = (y - q) / np.linalg.norm(y - q) * rng.uniform(0.0, 0.8) + rng.normal(scale=0.2, size=2)  # closing
            # j's braking path: rest where it is (kinematic), else along w at its model's capability
            alpha_j = models[j].braking_accel
            if not np.isfinite(alpha_j):
                stop, rest = q, True
            else:
                stop, rest = q + w * np.linalg.norm(w) / (2 * alpha_j), False
            if model.relative_degree == 1:  # i rests: the distance to j's braking segment
                t = 0.0 if rest else np.clip(np.dot(y - q, stop - q) / np.dot(stop - q, stop - q), 0.0, 1.0)
                safe &= bool(np.linalg.norm(y - (q + t * (stop - q))) > clearance)
            else:
                safe &= bool(pair_backup(y, y_dot, q[None, :], (0.0 * w if rest else w)[None, :], probe.alpha,
                                         clearance, np.array([probe.alpha if rest else alpha_j])).h[0] >= 0)
            peers.append(PeerState(j, 5, 2.0 - 0.04, q, w, np.zeros(2)))
        if safe:
            yield x, peers


@pytest.mark.parametrize("robot", range(5))
def test_braking_meets_every_row_in_the_safe_set_so_the_qp_always_answers(robot):
    s = load("heterogeneous", RECOMMENDED)
    rng = np.random.default_rng(robot)
    seen = 0
    for x, peers in safe_states(s, robot, rng):
        ctrl = Controller(s, robot)
        out = ctrl.step(x, peers, 2.0)
        assert out.status in (QPStatus.SOLVED, QPStatus.BACKUP), (out.status, out.fallback)
        assert out.fallback in (None, "backup")
        # the braking input itself meets every row the QP had
        A, b = ctrl.last_rows
        u_b = ctrl.barrier.on_infeasible(ctrl.setup, ctrl.state(x), ctrl.qp, QPStatus.INFEASIBLE)[0]
        if ctrl.model.inputs_are_output_accel or ctrl.model.relative_degree == 2:
            assert np.all(A @ u_b >= b - 1e-9)
        else:  # kinematic: rest
            assert not u_b.any() and np.all(b <= 1e-12)
        seen += len(out.neighbours) > 0
    assert seen >= 30  # safe configurations with neighbours in the QP


def test_a_mixed_swarm_with_the_backup_barrier_under_delay_and_loss_reaches_every_goal_untouched(tmp_path):
    from hocbf_swarm.api import run

    # 20 s of the file's 30: the last robot is at its goal at 15.6 s
    result = run("heterogeneous", [*RECOMMENDED, "network.delay=100ms", "network.loss=30%", "duration_s=20"],
                 tmp_path / "run", transport="inproc", mode="lockstep")
    assert result.completed and result.collisions == 0
    assert result.summary["goals_reached"] == 5
    assert result.summary["min_h_robot"] > 0


def test_a_unicycle_and_a_dynamic_unicycle_meeting_head_on_do_not_touch(tmp_path):
    """stress/swap10_mixed, seed 0, no network fault, the suite's recommended configuration:
    robot 9 (a dynamic unicycle) struck robot 2 (a unicycle) at 10.09 s (min h -0.050 m^2) while
    both QPs were solved. Each took the other's braking to be its own kind: robot 9 had robot 2
    glide on at robot 9's 1 m/s^2 (it stops at once), robot 2 had robot 9 stop at once (it needs
    0.44 m), and robot 9 left out robot 2's 0.1 m look-ahead offset. Now each neighbour brakes as
    its model does (agents/barriers/backup.py)."""
    from hocbf_swarm.api import run

    suite_recommended = [*RECOMMENDED, "control.speed_limit=auto"]  # the stress suite's (its speed bound)
    result = run("stress/swap10_mixed", [*suite_recommended, "duration_s=11"], tmp_path / "run", transport="inproc",
                 mode="lockstep")
    assert result.completed and result.collisions == 0 and result.summary["min_h_robot"] > 0


def test_the_distance_to_a_braking_segment_is_the_pair_barrier_with_the_other_at_rest():
    """A kinematic robot's row against a neighbour braking along its velocity uses the closest
    point of that braking path (`braking_segment_closest`); the neighbour's own barrier is the
    minimum over time of its braking path's distance to the resting robot (agents/backup.py).
    The two are one barrier."""
    from hocbf_swarm.agents.backup import pair_backup
    from hocbf_swarm.agents.barriers.backup import braking_segment_closest

    rng = np.random.default_rng(7)
    k = 2000
    p, v, y = rng.normal(size=(k, 2)) * 2, rng.normal(size=(k, 2)), rng.normal(size=(k, 2)) * 2
    alpha = rng.uniform(0.3, 3.0, size=k)
    closest = np.array([braking_segment_closest(y[m], p[m:m + 1], v[m:m + 1], alpha[m:m + 1])[0] for m in range(k)])
    along_segment = np.linalg.norm(y - closest, axis=1)
    barrier = np.array([pair_backup(p[m], v[m], y[m:m + 1], np.zeros((1, 2)), alpha[m], 0.0).h[0] for m in range(k)])
    assert np.max(np.abs(along_segment - barrier)) < 1e-9


def test_a_slow_dynamic_unicycle_is_known_to_turn_its_velocity_slowly():
    """The derived margins integrate what each neighbour can accelerate by until this step's
    input is replaced (controller._accel_bounds, models/base.accel_bound_within): a dynamic
    unicycle at rest reported 0.1 s ago can reach |s| <= a_max (0.1 + T), so its velocity turns at
    most omega_max times that; at its top speed the constant bound holds."""
    s = load("stress/swap10_unicycle_dynamic", RECOMMENDED)
    ctrl = Controller(s, 0)
    model = robot_models(s)[1]
    now, T = 2.0, s.control_period_s
    y = ctrl.state(np.array([8.5, 5.0, np.pi, 0.0])).y
    peers = [PeerState(1, 3, now - 0.1, np.array([7.0, 5.0]), np.zeros(2), np.zeros(2)),
             PeerState(2, 3, now - 0.1, np.array([7.0, 6.0]), np.array([0.0, model.s_max]), np.zeros(2))]
    near = ctrl.near(peers, [ctrl.estimate(q, now, y) for q in peers])
    at_rest = np.hypot(model.a_max, model.omega_max * model.a_max * (0.1 + T))
    assert near.accel_bound[0] == pytest.approx(at_rest, rel=1e-9)
    assert near.accel_bound[0] < 0.5 * model.accel_bound
    assert near.accel_bound[1] == pytest.approx(model.accel_bound, rel=1e-12)


@pytest.mark.parametrize("barrier", ["backup", "hocbf"])  # the two that serve the dynamic unicycle
def test_a_guided_models_rows_made_once_in_y_dd_are_its_rows_in_u_to_the_bit(barrier):
    """agents/batch.py makes a guided model's barrier rows once, with G = I (rows in y''), for
    the guide's QP, and Controller.finish maps them into u as A G with b unchanged: the rows
    the barrier makes in u, to the bit."""
    s = load("heterogeneous", [*RECOMMENDED[1:], f"control.barrier={barrier}"])
    robot = [m.name for m in robot_models(s)].index("unicycle_dynamic")
    rng = np.random.default_rng(11)
    compared = 0
    for x, peers in safe_states(s, robot, rng, tries=200):
        ctrl = Controller(s, robot)
        st = ctrl.state(x)
        point = ctrl.point_state(st)
        near, _, table = ctrl.select(st.y, st.y_dot, peers)
        pairs = []
        if near:
            nb = ctrl.near(near, ctrl.book.estimate_all(near, 2.0, st.y, table))
            pairs = [(ctrl.barrier.pair_rows(ctrl.setup, st, nb), ctrl.barrier.pair_rows(ctrl.setup, point, nb))]
        statics = [(ctrl.barrier.static_rows(ctrl.setup, st), ctrl.barrier.static_rows(ctrl.setup, point))]
        for in_u, in_y in statics + pairs:
            assert np.array_equal(in_y.A @ st.gain, in_u.A) and np.array_equal(in_y.b, in_u.b)
            compared += 1
    assert compared >= 20
