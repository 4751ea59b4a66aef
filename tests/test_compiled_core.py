"""`control.core = "compiled"` (agents/compiled*.py): its QP against DAQP and a brute-force
enumeration, its least-violation fallback against DAQP's, and its step against the Python
pipeline's on random swarms, robot by robot; the robots and steps it leaves to Python get
Python's answer to the bit."""

from __future__ import annotations

import itertools
from types import SimpleNamespace

import numpy as np
import pytest
from test_batch import random_swarm

from hocbf_swarm.agents import backup, compiled_guided, compiled_kinematic
from hocbf_swarm.agents import compiled_backup as cb
from hocbf_swarm.agents import compiled_core as core
from hocbf_swarm.agents.barriers.backup import Backup
from hocbf_swarm.agents.batch import python_step_many, step_many
from hocbf_swarm.agents.compiled import compiled_reason
from hocbf_swarm.agents.compiled_qp import FAILED, INFEASIBLE, SOLVED, solve_qp, solve_relaxed
from hocbf_swarm.agents.controller import Controller
from hocbf_swarm.agents.qp import QPStatus
from hocbf_swarm.agents.qp_exact import ExactQP, ExactRelaxedQP
from hocbf_swarm.scenario import load
from hocbf_swarm.spec.units import ScenarioError

CIRCLE_AND_BOX = ('obstacles=[{kind="circle", centre=[5.0, 5.0], radius=0.5}, '
                  '{kind="box", lower=[7.0, 4.0], upper=[8.0, 4.5]}]')
TOL = 1e-4  # the acceptance tolerance: also how far the solver sees the polygon shrunk


def polygon_rows(qp: ExactQP, A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The kernel's rows g . u >= h: A u >= b at unit gradient, then the shrunk polygon."""
    norms = np.sqrt((A * A).sum(axis=1))
    offsets = np.broadcast_to(qp.polytope_offset, (len(qp.normals),))
    return np.vstack([A / norms[:, None], -qp.normals]), np.concatenate([b / norms, -(offsets - TOL)])


def brute_force(u0: np.ndarray, G: np.ndarray, h: np.ndarray) -> np.ndarray | None:
    """The feasible point nearest u0 among u0, its projections on each row's line and the
    rows' pairwise intersections (2-D): the optimum is one of them."""
    candidates = [u0] + [u0 + (h[k] - G[k] @ u0) * G[k] for k in range(len(h))]
    for a, b in itertools.combinations(range(len(h)), 2):
        M = G[[a, b]]
        if abs(np.linalg.det(M)) > 1e-9:
            candidates.append(np.linalg.solve(M, h[[a, b]]))
    feasible = [u for u in candidates if (G @ u >= h - 1e-9).all()]
    return min(feasible, key=lambda u: float((u - u0) @ (u - u0))) if feasible else None


@pytest.mark.parametrize("dim", [2, 3])
def test_the_qp_is_daqps_optimum_on_random_problems(dim):
    rng = np.random.default_rng(dim)
    qp = ExactQP(dim, 40, 2.0, 16 if dim == 2 else 32)
    worst, solved, infeasible = 0.0, 0, 0
    for _ in range(5000):
        m = int(rng.integers(1, 40))
        A = rng.normal(size=(m, dim))
        b = rng.normal(size=m) * rng.choice([0.1, 1.0, 3.0]) - rng.uniform(0.0, 2.5)  # feasible and not
        u0 = rng.normal(size=dim) * 2.0
        reference = qp.solve(u0, A, b)
        G, h = polygon_rows(qp, A, b)
        u = np.zeros(dim)
        status = solve_qp(u0, G, h, len(h), u)
        if reference.status is QPStatus.SOLVED:
            assert status == SOLVED
            worst = max(worst, float(np.abs(u - reference.u).max()))
            solved += 1
        elif reference.status is QPStatus.INFEASIBLE:  # or a point DAQP's certificate missed by < tol
            assert status in (INFEASIBLE, FAILED) or (G @ u >= h - TOL).all()
            infeasible += 1
    assert worst <= 1e-8
    assert solved > 1000 and infeasible > 1000  # both kinds were met


def test_the_qp_is_the_brute_force_optimum_and_knows_infeasible_sets():
    rng = np.random.default_rng(11)
    qp = ExactQP(2, 12, 2.0, 8)
    checked = 0
    for _ in range(400):
        m = int(rng.integers(1, 8))
        A, b = rng.normal(size=(m, 2)), rng.normal(size=m)
        u0 = rng.normal(size=2) * 2.0
        G, h = polygon_rows(qp, A, b)
        u = np.zeros(2)
        status = solve_qp(u0, G, h, len(h), u)
        best = brute_force(u0, G, h)
        if best is None:
            assert status == INFEASIBLE
        else:
            assert status == SOLVED and np.abs(u - best).max() <= 1e-8
            checked += 1
    assert checked > 100
    # degenerate sets: a row given twice, parallel rows that leave a line, and opposite ones
    # that leave nothing
    u = np.zeros(2)
    twice = np.array([[1.0, 0.0], [1.0, 0.0], [0.0, 1.0]]), np.array([0.5, 0.5, -5.0])
    assert solve_qp(np.zeros(2), *twice, 3, u) == SOLVED and np.allclose(u, [0.5, 0.0])
    line = np.array([[1.0, 0.0], [-1.0, 0.0]]), np.array([0.5, -0.5])
    assert solve_qp(np.array([0.0, 3.0]), *line, 2, u) == SOLVED and np.allclose(u, [0.5, 3.0])
    nothing = np.array([[1.0, 0.0], [-1.0, 0.0]]), np.array([0.5, 0.0])
    assert solve_qp(np.zeros(2), *nothing, 2, u) == INFEASIBLE
    assert FAILED not in (SOLVED, INFEASIBLE)


def test_the_least_violation_fallback_is_daqps():
    rng = np.random.default_rng(5)
    qp = ExactQP(2, 30, 2.0, 16)
    relaxed = ExactRelaxedQP(2, 30, qp.normals, qp.polytope_offset)
    worst, met = 0.0, 0
    for _ in range(600):
        m = int(rng.integers(2, 30))
        A, b = rng.normal(size=(m, 2)), rng.normal(size=m) * 3.0
        u0 = rng.normal(size=2) * 2.0
        if qp.solve(u0, A, b).status is QPStatus.SOLVED:
            continue
        norms = np.sqrt((A * A).sum(axis=1))
        A_n, b_n = A / norms[:, None], b / norms
        weights = np.where(np.arange(m) < 3, 100.0, 1.0)
        reference = relaxed.solve(u0, A_n, b_n, weights)
        u = np.zeros(2)
        offsets = np.broadcast_to(qp.polytope_offset, (16,)).copy()
        assert solve_relaxed(u0, A_n, b_n, weights, m, qp.normals, offsets, u)
        worst = max(worst, float(np.abs(u - reference).max()))
        met += 1
    assert met > 200 and worst <= 1e-6


CASES = [
    ("stress/swap16", ["estimator=last"]),
    ("case_study", ["estimator=predict"]),
    ("case_study", ["estimator=robust"]),
    ("swap_circle", ["estimator=split_predict"]),
    ("swap_circle", ["estimator=zero", "control.deadlock_after_s=1"]),
    ("stress/corridor_pass", ["estimator=split"]),  # boxes
    ("stress/sphere12", ["estimator=last"]),  # 3-D
    # derived margins (each estimator's extrapolation) and the speed bound's row
    ("case_study", ["estimator=predict", "control.margin=auto"]),
    ("stress/swap16", ["estimator=last", "control.margin=auto", "control.speed_limit=1.5"]),
    ("swap_circle", ["estimator=split_predict", "control.margin=auto", "control.speed_limit=auto"]),
    # the backup barrier: the recommended configuration, each share and extrapolation, boxes, 3-D
    ("stress/swap16", ["control.barrier=backup", "estimator=split_predict", "control.margin=auto",
                       "control.speed_limit=auto", "control.deadlock_after_s=1"]),
    ("case_study", ["control.barrier=backup", "estimator=last"]),
    ("swap_circle", ["control.barrier=backup", "estimator=robust", "control.margin=auto"]),
    ("stress/corridor_pass", ["control.barrier=backup", "estimator=split"]),
    ("stress/sphere12", ["control.barrier=backup", "estimator=predict", "control.margin=auto"]),
    # kinematic robots (agents/compiled_kinematic.py): each model, both barriers, each estimator's
    # placement, fixed and derived margins, the speed limit's polygon, boxes and circles
    ("stress/swap10_unicycle", ["control.barrier=backup", "estimator=split_predict", "control.margin=auto",
                                "control.speed_limit=0.5", "control.deadlock_after_s=1"]),
    ("stress/swap10_unicycle", ["estimator=robust", "control.margin=auto"]),
    ("stress/swap10_diff_drive", ["control.barrier=hocbf", "control.margin=0.02", "estimator=last"]),
    ("stress/swap10_diff_drive", ["control.barrier=backup", "estimator=zero", "control.margin=auto"]),
    ("stress/swap10_omni", ["control.barrier=backup", "estimator=split", "control.speed_limit=0.6"]),
    ("stress/swap10_omni", ["estimator=predict", CIRCLE_AND_BOX]),
    ("stress/doorway12", ["robots.model=omni", "control.barrier=backup", "estimator=split_predict",
                          "control.margin=auto"]),
    ("robotarium_like", ["estimator=predict", "control.margin=auto"]),
    # the speed ramp: each robot's cap from its last speed, the neighbours' bounds from their shared speeds
    # (derived margins, and a forward estimator's own margin)
    ("stress/swap10_diff_drive", ["control.barrier=backup", "estimator=split_predict", "control.margin=auto",
                                  "control.speed_limit=auto", "control.speed_ramp_mps2=2",
                                  "control.deadlock_after_s=1"]),
    ("stress/swap10_unicycle", ["estimator=predict", "control.speed_ramp_mps2=1"]),
    ("stress/swap10_omni", ["control.barrier=backup", "estimator=last", "control.margin=auto",
                            "control.speed_ramp_mps2=4"]),
    # the dynamic unicycle (agents/compiled_guided.py): the guide's rows and QP in y'', the QP in u,
    # the backup barrier's braking where it has none; headings and speeds random (-0.3 to 1.2 m/s)
    ("stress/swap10_unicycle_dynamic", ["control.barrier=backup", "estimator=split_predict", "control.margin=auto",
                                        "control.speed_limit=0.6", "control.deadlock_after_s=1"]),
    ("stress/swap10_unicycle_dynamic", ["control.barrier=backup", "estimator=robust", "control.margin=auto"]),
    ("stress/swap10_unicycle_dynamic", ["control.barrier=hocbf", "control.margin=0.02", "estimator=last"]),
    ("stress/doorway12", ["robots.model=unicycle_dynamic", "control.barrier=backup", "estimator=split_predict",
                          "control.margin=auto"]),
]


@pytest.mark.parametrize("name,sets", CASES)
def test_the_compiled_step_is_the_python_step_to_rounding(name, sets):
    s = load(name, [*sets, "control.core=compiled"])
    rng = np.random.default_rng(3)
    seen = {"solved": 0, "fallback": 0}
    for _ in range(5):
        xs, peers = random_swarm(s, rng)
        if len(xs[0]) == 4:  # [p, theta, s]
            xs = [np.concatenate([x[:2], [rng.uniform(-np.pi, np.pi), rng.uniform(-0.3, 1.2)]]) for x in xs]
        compiled = [Controller(s, i) for i in range(s.n_robots)]
        assert all(c.core_reason is None for c in compiled)
        python = [Controller(s, i) for i in range(s.n_robots)]
        if s.control.speed_ramp_mps2 > 0:  # each robot's last commanded speed, the same in both
            for c, p, last in zip(compiled, python, rng.uniform(0.0, 1.0, s.n_robots)):
                c.last_speed_mps = p.last_speed_mps = float(last)
        a = step_many(compiled, xs, peers, [1.0] * s.n_robots)
        b = python_step_many(python, xs, peers, [1.0] * s.n_robots)
        for x, y in zip(a, b):
            assert x.status is y.status and x.fallback == y.fallback
            assert x.rows == y.rows and x.candidates == y.candidates
            assert [n.id for n in x.neighbours] == [n.id for n in y.neighbours]
            assert np.allclose([n.u_hat for n in x.neighbours], [n.u_hat for n in y.neighbours], atol=1e-12)
            # (a wheel speed in rad/s is ~10 times a velocity: a relative bound)
            assert np.abs(x.u_nom - y.u_nom).max() <= 1e-12 * max(1.0, np.abs(y.u_nom).max())
            assert np.abs(x.u - y.u).max() <= (1e-8 if x.fallback is None else 1e-6) * max(1.0, np.abs(y.u).max())
            seen["solved" if x.fallback is None else "fallback"] += 1
        for c, p in zip(compiled, python):  # what the deadlock breaker takes for y' at relative degree 1
            if c.model.relative_degree == 1:
                assert np.abs(c.last_output_velocity - p.last_output_velocity).max() <= 1e-8
                assert abs(c.last_speed_mps - p.last_speed_mps) <= 1e-8
    assert seen["solved"] > 0
    if "estimator=robust" in sets and "control.barrier=backup" not in sets:  # robots pressed into each other
        assert seen["fallback"] > 0  # the fallback was met too


@pytest.mark.parametrize("name,sets", [("swap_circle", []), ("stress/swap10_unicycle", ["robots.sensing_radius=10"])])
def test_the_robots_it_leaves_to_python_get_pythons_answer_to_the_bit(name, sets):
    """A cap in effect, and a neighbour silent beyond its timeout: the Python pipeline's step."""
    s = load(name, ["control.core=compiled", "control.max_neighbours=2", "network.neighbour_timeout=0.1", *sets])
    rng = np.random.default_rng(9)
    xs, peers = random_swarm(s, rng)
    a = step_many([Controller(s, i) for i in range(s.n_robots)], xs, peers, [1.0] * s.n_robots)
    b = python_step_many([Controller(s, i) for i in range(s.n_robots)], xs, peers, [1.0] * s.n_robots)
    capped = [k for k, y in enumerate(b) if y.candidates > 2]  # (others may have no silent neighbour within R)
    assert len(capped) >= s.n_robots // 2
    assert [a[k].u.tobytes() for k in capped] == [b[k].u.tobytes() for k in capped]


def test_what_the_compiled_core_does_not_cover_says_why_and_runs_in_python():
    s = load("case_study", ["control.core=compiled", "control.barrier=braking"])
    assert "braking" in Controller(s, 0).core_reason
    s = load("heterogeneous", ["control.core=compiled"])
    reasons = {Controller(s, i).core_reason for i in range(s.n_robots)}
    # a mixed swarm: each model alone is covered, together they are not (yet)
    assert any(r and "a swarm with kinematic robots" in r for r in reasons)
    assert any(r and "kinematic robots and robots that are not" in r for r in reasons)
    assert all(r is not None for r in reasons)
    # point masses beside dynamic unicycles: neighbours braking at their own models' rates
    models = '["double_integrator", "unicycle_dynamic", "double_integrator", "unicycle_dynamic", "double_integrator"]'
    s = load("case_study", ["control.core=compiled", f"robots.models={models}"])
    assert {Controller(s, i).core_reason for i in range(s.n_robots)} == {"a swarm whose robots brake differently"}
    s = load("formation_rigid", ["control.core=compiled", "robots.model=unicycle_dynamic"])
    assert "formation" in Controller(s, 0).core_reason
    s = load("case_study", ["control.core=python"])
    assert Controller(s, 0).core_reason == "control.core = 'python'"
    assert compiled_reason(Controller(s, 0)) is None  # what the compiled core would take
    with pytest.raises(ScenarioError, match="core"):
        load("case_study", ["control.core=fortran"])


def test_a_run_compiles_each_kernel_once(tmp_path):
    from hocbf_swarm.inproc import run_inproc

    s = load("case_study", ["control.core=compiled", "time.transport=inproc", "time.mode=lockstep",
                            "duration_s=0.5", "world.figures=false", "world.recording=false"])
    assert run_inproc(s, tmp_path / "r") == 0
    assert len(core.neighbours_and_nominal.signatures) == 1 and len(core.rows_and_qp.signatures) == 1
    s = load("case_study", ["control.core=compiled", "time.transport=inproc", "time.mode=lockstep", "duration_s=0.5",
                            "world.figures=false", "world.recording=false", "robots.model=unicycle"])
    assert run_inproc(s, tmp_path / "k") == 0  # a kinematic swarm: the same stage 1
    assert len(core.neighbours_and_nominal.signatures) == 1
    assert len(compiled_kinematic.first_order_rows_and_qp.signatures) == 1
    s = load("case_study", ["control.core=compiled", "time.transport=inproc", "time.mode=lockstep", "duration_s=0.5",
                            "world.figures=false", "world.recording=false", "robots.model=unicycle_dynamic",
                            "control.barrier=backup"])
    assert run_inproc(s, tmp_path / "g") == 0  # a guided swarm: the point masses' kernels with their rows kept
    assert len(core.neighbours_and_nominal.signatures) == 1
    assert len(compiled_guided.guided_qp.signatures) == 1 and len(cb.backup_rows_and_qp.signatures) == 1


def random_velocity(rng: np.random.Generator, d: int) -> np.ndarray:
    """A velocity, at rest one time in five (the braking paths' corner case)."""
    return np.zeros(d) if rng.random() < 0.2 else rng.normal(size=d) * rng.choice([0.1, 1.0, 3.0])


@pytest.mark.parametrize("d", [2, 3])
def test_the_backup_kernels_rows_are_agents_backups(d):
    """Row by row, on random states: the pair barrier along both braking paths, the walls',
    circles' and boxes' along the braking segment (h and both gradients), the derived clearance
    and the discrete-time row with its recovery rule (h < 0 included)."""
    rng = np.random.default_rng(40 + d)
    coef, gp, gv = np.empty((2, 3, d)), np.empty(d), np.empty(d)
    for _ in range(500):
        alpha = float(rng.uniform(0.5, 3.0))
        p_i, p_j = rng.normal(size=d) * 2.0, rng.normal(size=d) * 2.0
        v_i, v_j = random_velocity(rng, d), random_velocity(rng, d)
        h = cb._pair(p_i, v_i, p_j, v_j, alpha, 0.4, coef, gp, gv)
        ref = backup.pair_backup(p_i, v_i, p_j[None], v_j[None], alpha, 0.4)
        assert abs(h - ref.h[0]) <= 1e-9 and np.abs(gp - ref.grad_p[0]).max() <= 1e-9
        assert np.abs(gv - ref.grad_v[0]).max() <= 1e-9
    lower, upper = -np.full(d, 5.0), np.full(d, 5.0)
    n_box, n_circle = 3, 2
    rows = 2 * d + n_box + n_circle
    H, GP, GV = np.empty(rows), np.empty((rows, d)), np.empty((rows, d))
    work = [np.empty(d), np.empty(d), np.empty(d), np.empty(2 * d + 2)]
    for _ in range(500):
        alpha = float(rng.uniform(0.5, 3.0))
        p, v = rng.uniform(-4.0, 4.0, size=d), random_velocity(rng, d)
        corner = rng.uniform(-4.0, 3.0, size=(n_box, d))
        box_lower, box_upper = corner, corner + rng.uniform(0.2, 2.0, size=(n_box, d))
        centre, radius = rng.uniform(-4.0, 4.0, size=(n_circle, d)), rng.uniform(0.2, 1.0, size=n_circle)
        m = cb._static(p, v, alpha, True, lower, upper, box_lower, box_upper, centre, radius, 0.3, H, GP, GV, *work)
        ref = backup.static_backup(p, v, alpha, lower, upper, box_lower, box_upper, centre, radius, 0.3)
        assert m == rows
        assert np.abs(H - ref.h).max() <= 1e-9 and np.abs(GP - ref.grad_p).max() <= 1e-9
        assert np.abs(GV - ref.grad_v).max() <= 1e-9
        u_b = backup.braking_input(v, alpha, 0.02)
        h_now = H + rng.normal(size=rows) * 0.05  # some rows inside (h < 0): the recovery rule
        share, floor = float(rng.choice([0.5, 1.0])), bool(rng.random() < 0.5)
        A, b = np.empty((rows, d)), np.empty(rows)
        for i in range(rows):
            cb._row(h_now[i], H[i], GP[i], GV[i], u_b, 0.02, 5.0, share, floor, alpha, A, b, i)
        ref_rows = backup.dcbf_rows(h_now, ref, u_b, 0.02, 5.0, share, floor, alpha)
        assert np.abs(A - ref_rows.A).max() <= 1e-12 and np.abs(b - ref_rows.b).max() <= 1e-9
    for forward in (False, True):
        near = SimpleNamespace(accel_bound=np.full(50, 2.0), extrapolation=("velocity" if forward else "none",) * 50,
                               kinematic_speed_mps=None, braking_accel_mps2=None, kinematic_ramp_mps2=None)
        robot = SimpleNamespace(d_safe=0.45, alpha=1.7)
        age, speed = rng.uniform(-0.01, 0.3, size=50), rng.uniform(0.0, 3.0, size=50)
        ref = Backup._clearance(robot, near, age, speed)
        got = [cb._clearance(0.45, a, s, 2.0, forward, 1.7) for a, s in zip(age, speed)]
        assert np.abs(np.array(got) - ref).max() <= 1e-12


def test_a_degenerate_qp_is_failed_not_an_exception():
    """A dynamic unicycle all but at rest (s = 3e-9): its rows in u, A G with G = [e, s e_perp],
    are all but parallel to the a axis, and the active normals' Gram matrix rounds to a singular
    one. This was a ZeroDivisionError inside the kernel (a swap under bursts, t = 10.9 s); it is
    a FAILED solve, which the Python pipeline answers, and the batch's other robots are solved."""
    from hocbf_swarm.models.planar import heading

    x = np.array([4.6961580884144665, 5.56976511626545, -1.8543772175687772, 2.948621648578485e-09])
    rows_A = np.array([
        [0.0002, 0.0],
        [0.0, 0.0002],
        [-0.0002, 0.0],
        [0.0, -0.0002],
        [3.6043794636019556e-05, 0.00019672530307064329],
        [-0.0001442945028213542, 0.00013848861489500935],
        [9.307796632886877e-05, 0.00017702116309662518],
        [-7.779519681087295e-06, 0.00019984864040951486],
        [-0.00019417136056240487, -4.793206377097244e-05],
        [0.0001060094508478415, -0.0001695936211387064],
        [-8.674995232323881e-05, 0.00018020667515915106],
        [-4.146482334532002e-06, 0.0001999570120907227],
        [0.00019944931462518922, 1.4831415830671267e-05],
    ])
    rows_b = np.array([-0.8976404449913187, -1.0723618505213994, -1.019177209658533, -0.8444558041284523,
                       -7.492624525915323e-05, 0.0001, -0.03886716471329193, -0.04069563045511395,
                       -1.479410120721769e-11, -0.0007689539927957658, -0.06819907339227667, -0.07531364164146635,
                       -0.13469407177192314])
    X = np.array([x, [1.0, 1.0, 0.3, 0.5]])  # and a robot of the same batch that is not degenerate
    e, e_perp = heading(X[:, 2])
    gain = np.stack([e, X[:, 3:4] * e_perp], axis=-1)
    box, box_b = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]]), np.array([1.0, 4.0, 1.0, 4.0])
    U, U0, status, n_rows = np.zeros((2, 2)), np.zeros((2, 2)), np.zeros(2, np.int64), np.zeros(2, np.int64)
    compiled_guided.guided_qp(X, np.ascontiguousarray(np.stack([e, e_perp], axis=1)), gain,
                              np.array([[-0.9002615713595717, -0.21592241261976905], [0.1, 0.0]]),
                              np.stack([rows_A, rows_A]), np.stack([rows_b, -np.ones(13)]), np.array([13, 13]),
                              2.0, 1.0, 0.1, -1.0, 4.123105625617661, 0.02, 1.0, True, X[:, 3:4] * e,
                              box, box_b, 1e-4, np.zeros(2, dtype=bool), U, U0, status, n_rows)
    assert status[0] == FAILED and status[1] == SOLVED
    assert n_rows.tolist() == [14, 14]  # the barrier's 13 and the model's own
