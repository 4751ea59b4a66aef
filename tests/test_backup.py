"""Backup barriers (agents/backup.py): h against a brute-force minimum over the braking
trajectories, gradients against finite differences, the tail property that makes braking a
feasible input for every row at once, the discrete-time condition over a real step, and a
head-on pair under loss bursts that a variant of the rows let collide."""

from __future__ import annotations

import numpy as np
import pytest

from hocbf_swarm.agents import backup
from hocbf_swarm.agents.barriers.backup import Backup
from hocbf_swarm.agents.controller import Controller
from hocbf_swarm.agents.estimators import PeerState
from hocbf_swarm.scenario import from_dict

ALPHA = 1.9
EPS = 1e-6


def braking_trajectory(p, v, tau):
    speed = np.linalg.norm(v)
    if speed == 0:
        return np.repeat(p[None], len(tau), 0)
    t = np.minimum(tau, speed / ALPHA)[:, None]
    return p + v * t - 0.5 * ALPHA * (v / speed) * t**2


def brute_pair_h(p_i, v_i, p_j, v_j, clearance):
    tau = np.linspace(0.0, 6.0, 120001)
    q = braking_trajectory(p_i, v_i, tau) - braking_trajectory(p_j, v_j, tau)
    return np.sqrt((q**2).sum(1)).min() - clearance


def random_pair(rng):
    return rng.uniform(0, 5, 2), rng.normal(0, 1.5, 2), rng.uniform(0, 5, 2), rng.normal(0, 1.5, 2)


def test_pair_h_is_the_minimum_distance_along_both_braking_trajectories(rng):
    for _ in range(150):
        p_i, v_i, p_j, v_j = random_pair(rng)
        h = backup.pair_backup(p_i, v_i, p_j[None], v_j[None], ALPHA, 0.5).h[0]
        assert h == pytest.approx(brute_pair_h(p_i, v_i, p_j, v_j, 0.5), abs=2e-6)


def test_pair_gradients_match_finite_differences(rng):
    checked = 0
    for _ in range(150):
        p_i, v_i, p_j, v_j = random_pair(rng)
        bar = backup.pair_backup(p_i, v_i, p_j[None], v_j[None], ALPHA, 0.5)
        for k in range(2):
            e = np.zeros(2)
            e[k] = EPS
            def h(pi=p_i, vi=v_i):
                return backup.pair_backup(pi, vi, p_j[None], v_j[None], ALPHA, 0.5).h[0]
            fd_v = (h(vi=v_i + e) - h(vi=v_i - e)) / (2 * EPS)
            fd_p = (h(pi=p_i + e) - h(pi=p_i - e)) / (2 * EPS)
            if abs(fd_v) > 50:  # the minimiser jumped between two local minima: h has a kink here
                continue
            assert bar.grad_v[0, k] == pytest.approx(fd_v, abs=2e-4)
            assert bar.grad_p[0, k] == pytest.approx(fd_p, abs=2e-4)
            checked += 1
    assert checked > 250


def brute_static(p, v, lower, upper, box_lo, box_hi, centres, radii):
    speed = np.linalg.norm(v)
    lam = np.linspace(0, 1, 40001)[:, None]
    pts = p + lam * v * speed / (2 * ALPHA)
    walls = np.concatenate([pts - lower, upper - pts], 1).min(0)
    circles = [(np.sqrt(((pts - c) ** 2).sum(1)) - r).min() for c, r in zip(centres, radii)]
    boxes = [np.sqrt(((pts - np.clip(pts, lo, hi)) ** 2).sum(1)).min() for lo, hi in zip(box_lo, box_hi)]
    return np.concatenate([walls, circles, boxes])


def test_static_h_and_gradients_along_the_braking_segment(rng):
    lower, upper = np.zeros(2), np.full(2, 10.0)
    box_lo, box_hi = np.array([[3.0, 5.5], [5.5, 2.5]]), np.array([[5.0, 7.5], [7.5, 4.5]])
    centres, radii = np.array([[7.0, 8.0]]), np.array([0.6])

    def bar(p, v):
        return backup.static_backup(p, v, ALPHA, lower, upper, box_lo, box_hi, centres, radii, 0.2)

    kinks = 0
    for _ in range(200):
        p, v = rng.uniform(0.3, 9.7, 2), rng.normal(0, 2.0, 2)
        b = bar(p, v)
        assert b.h == pytest.approx(brute_static(p, v, lower, upper, box_lo, box_hi, centres, radii) - 0.2, abs=1e-6)
        for k in range(2):
            e = np.zeros(2)
            e[k] = EPS
            fd_v = (bar(p, v + e).h - bar(p, v - e).h) / (2 * EPS)
            fd_p = (bar(p + e, v).h - bar(p - e, v).h) / (2 * EPS)
            smooth = np.abs(fd_v - b.grad_v[:, k]) < 1e-4
            kinks += int((~smooth).sum())  # a wall whose nearest end switches from p to the stop point
            assert np.allclose(b.grad_v[smooth, k], fd_v[smooth], atol=1e-4)
            assert np.allclose(b.grad_p[:, k], fd_p, atol=1e-4)
    assert kinks < 0.01 * 200 * 2 * 7


def test_braking_never_lowers_a_pair_barrier(rng):
    """The tail property: while both brake, what remains of their braking trajectories is a
    tail of the same ones, so h cannot fall. Checked along exact braking steps."""
    for _ in range(60):
        p_i, v_i, p_j, v_j = random_pair(rng)
        h_prev = backup.pair_backup(p_i, v_i, p_j[None], v_j[None], ALPHA, 0.5).h[0]
        for _ in range(100):
            u_i = backup.braking_input(v_i, ALPHA, 0.01)
            u_j = backup.braking_input(v_j, ALPHA, 0.01)
            p_i, v_i = backup.held(p_i, v_i, u_i, 0.01)
            p_j, v_j = backup.held(p_j, v_j, u_j, 0.01)
            h = backup.pair_backup(p_i, v_i, p_j[None], v_j[None], ALPHA, 0.5).h[0]
            # sampled braking stops within a step, at most alpha T^2 / 8 past the continuous stop
            assert h >= h_prev - ALPHA * 0.01**2 / 8 - 1e-9
            h_prev = h


def crowded_scenario(n_robots: int) -> dict:
    return {
        "workspace": {"lower": [0.0, 0.0], "upper": [6.0, 6.0]},
        "robots": {"start": [[0.5 + 0.55 * i, 0.5] for i in range(n_robots)],
                   "goal": [[0.5 + 0.55 * i, 5.5] for i in range(n_robots)],
                   "d_safe": 0.5, "sensing_radius": 10.0},
        "obstacles": [{"kind": "box", "lower": [2.5, 2.5], "upper": [3.5, 3.5]},
                      {"kind": "circle", "centre": [1.0, 4.5], "radius": 0.4}],
        "control": {"barrier": "backup", "margin": "auto"},
        "estimator": "split_predict",
    }


def test_every_row_of_a_crowded_robot_is_met_by_braking(rng):
    """Joint feasibility on random crowded states: robot 0 with 9 neighbours, the walls, a box
    and a circle, every barrier >= 0: the braking input meets all rows at once, and the QP
    finds a solution (or confirms braking)."""
    s = from_dict(crowded_scenario(10))
    ctrl = Controller(s, 0)
    tested = 0
    for _ in range(400):
        p = rng.uniform(0.5, 5.5, (10, 2))
        v = rng.normal(0, 1.0, (10, 2))
        x0 = np.concatenate([p[0], v[0]])
        peers = [PeerState(j, 1, 1.0, p[j], v[j], np.zeros(2)) for j in range(1, 10)]
        static = ctrl.static_rows(x0)
        near, _ = ctrl.neighbours(p[0], v[0], peers)
        estimates = [ctrl.estimate(q, 1.0, p[0]) for q in near]
        if not near:
            continue
        nb = ctrl.near(near, estimates)
        pair = ctrl.barrier.pair_rows(ctrl.setup, ctrl.state(x0), nb)
        now_static = backup.static_backup(p[0], v[0], ctrl.alpha, ctrl.lower, ctrl.upper, ctrl.obstacles.box_lower,
                                          ctrl.obstacles.box_upper, ctrl.obstacles.circle_centre,
                                          ctrl.obstacles.circle_radius, ctrl.r_safe)
        clear = Backup._clearance(ctrl.setup, nb, np.zeros(len(near)), nb.speed_mps)
        now_pair = backup.pair_backup(p[0], v[0], np.array([e.p for e in estimates]),
                                      np.array([e.v for e in estimates]), ctrl.alpha, clear)
        if now_static.h.min() < 0 or now_pair.h.min() < 0:
            continue  # outside the safe set the argument does not apply
        u_b = backup.braking_input(v[0], ctrl.alpha, ctrl.dt_s)
        A = np.concatenate([static.A, pair.A])
        b = np.concatenate([static.b, pair.b])
        assert np.all(A @ u_b >= b - 1e-9)
        out = ctrl.step(x0, peers, 1.0)
        assert out.status.value in ("solved", "backup")
        tested += 1
    assert tested > 30


def test_a_head_on_pair_closing_fast_under_loss_bursts_keeps_apart(tmp_path):
    """Found by the five-seed stress sweep of a variant that held the derived margins at one
    level over a step (docs/crowds.md: tried, not adopted): in the blocked corridor two robots
    close head-on at ~2.2 m/s each, and a Gilbert-Elliott burst longer than that variant's
    reserve left braking too late (min h -0.062 m^2, then frozen inside). The rows as they are
    keep the growth of the margin paid as it comes: the pair stops apart, h > 0 throughout (min h
    0.0337 m^2 with the old braking-path shift bound, 0.0269 with the tight one: 0.526 m apart,
    d_safe 0.5)."""
    from hocbf_swarm.api import run
    from hocbf_swarm.suite import load_suite

    suite = load_suite("stress")  # the cell as the sweep ran it: its network and configuration
    sets = [*suite.configs["recommended"], *suite.networks["bursts"], "control.core=compiled", "seed=2",
            "duration_s=6"]
    result = run("stress/corridor_blocked", sets, tmp_path / "run", transport="inproc", mode="lockstep")
    assert result.completed and result.collisions == 0
    assert result.summary["min_h_robot"] > 0.0


def test_a_velocity_error_moves_a_braking_path_no_further_than_its_bound_which_is_attained():
    """agents/backup.braking_path_shift_m against the brute-force distance of two braking paths
    at every time: e_v (|v| + e_v / 2) / alpha for an estimate at the reported velocity (and
    exactly that when the true velocity is parallel and faster); e_v (|v| + e_v) / alpha when
    the estimate was brought forward with u_j over age a (|u_j|, the true input <= u_max,
    e_v = 2 u_max a)."""
    rng = np.random.default_rng(3)
    tau = np.linspace(0.0, 4.0, 8001)
    p = np.zeros(2)
    worst = 0.0
    for _ in range(2000):
        v = rng.normal(size=2) * rng.choice([0.0, 1.0, 1.0])
        e = float(rng.uniform(0.01, 1.5))
        turn = rng.uniform(-np.pi, np.pi)
        w = v + e * np.sqrt(rng.uniform(0.5, 1.0)) * np.array([np.cos(turn), np.sin(turn)])
        bound = float(backup.braking_path_shift_m(np.array([e]), np.array([np.linalg.norm(v)]), ALPHA, [False])[0])
        gap = float(np.max(np.linalg.norm(braking_trajectory(p, v, tau) - braking_trajectory(p, w, tau), axis=1)))
        assert gap <= bound + 1e-9
        worst = max(worst, gap / bound)
    assert worst > 0.99  # nearly attained among the random draws
    v = np.array([0.7, 0.0])
    e = 0.4
    faster = v * (1 + e / 0.7)
    parallel = float(np.max(np.linalg.norm(braking_trajectory(p, v, tau) - braking_trajectory(p, faster, tau), axis=1)))
    assert parallel == pytest.approx(float(backup.braking_path_shift_m(np.array([e]), np.array([0.7]), ALPHA,
                                                                         [False])[0]), rel=1e-6)
    u_max, age = 2.0, 0.15
    for _ in range(2000):  # brought forward with u_j: v_est = v + u_j a, the truth v + u a
        v = rng.normal(size=2)
        u_j, u = (rng.normal(size=(2, 2)) * u_max)
        u_j, u = (x * min(1.0, u_max / np.linalg.norm(x)) for x in (u_j, u))
        v_est, v_true = v + u_j * age, v + u * age
        bound = float(backup.braking_path_shift_m(np.array([2 * u_max * age]), np.array([np.linalg.norm(v)]), ALPHA,
                                                  [True])[0])
        gap = float(np.max(np.linalg.norm(braking_trajectory(p, v_est, tau) - braking_trajectory(p, v_true, tau),
                                          axis=1)))
        assert gap <= bound + 1e-9
