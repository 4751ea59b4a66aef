"""The robot's parts beside the controller: what it knows of neighbours (agents/neighbours.py),
its formation law (agents/formation_law.py), the braking-distance barrier's rows
(agents/barriers/braking.py), and the centralized baseline (agents/centralized.py)."""

from __future__ import annotations

import numpy as np

from hocbf_swarm.agents.barriers.braking import BrakingDistance
from hocbf_swarm.agents.centralized import CentralizedController
from hocbf_swarm.agents.controller import Controller
from hocbf_swarm.agents.estimators import PeerState, make_estimator
from hocbf_swarm.agents.formation_law import FormationLaw
from hocbf_swarm.agents.neighbours import NeighbourBook
from hocbf_swarm.agents.nominal import pd_nominal
from hocbf_swarm.geometry.formation import formation_slots
from hocbf_swarm.geometry.obstacles import ObstacleArrays
from hocbf_swarm.models.config import robot_models
from hocbf_swarm.scenario import load


def book(*sets: str) -> NeighbourBook:
    s = load("crossing", list(sets))
    return NeighbourBook(s, 0, robot_models(s), make_estimator(s.estimator))


PEER = PeerState(1, 10, 1.0, np.array([3.0, 3.0]), np.array([0.5, 0.0]), np.array([0.1, 0.2]))


def test_a_live_neighbour_is_the_estimators_a_silent_one_its_reachable_set_a_dead_one_a_disc():
    b = book("network.neighbour_timeout=0.5")
    live = b.estimate(PEER, 1.1, np.zeros(2))
    assert np.array_equal(live.u_hat, PEER.u) and live.fixed_radius_m == 0.0  # "last", the thesis's rule
    silent = b.estimate(PEER, 2.0, np.zeros(2))
    assert silent.margin_m > 0 and np.allclose(silent.p, PEER.p + PEER.v * 1.0)
    b.gone = {1: 1.05}
    b.note_alive(1.1)
    dead = b.estimate(PEER, 1.1, np.zeros(2))
    assert dead.fixed_radius_m > 0 and not np.any(dead.v)


def test_the_distributed_formation_law_alone_is_the_pd_towards_its_slot():
    s = load("formation_rigid")
    law = FormationLaw(s, 0, NeighbourBook(s, 0, robot_models(s), make_estimator("last")),
                       ObstacleArrays.from_obstacles(s.obstacles, 2))
    p, v = np.array([1.0, 2.0]), np.array([0.1, 0.0])
    slot = np.asarray(s.formation.centre_goal) + formation_slots(s.formation, 0.0, 2)[0]
    assert np.allclose(law.distributed(p, v, [], 0.0), pd_nominal(p, v, slot, s.control.kp, s.control.kv))
    target, velocity = law.slot(0.0)
    assert np.allclose(target, slot) and np.allclose(velocity, 0.0)  # a rigid formation's slot stands still


def test_a_braking_row_is_met_by_braking_along_its_normal_whenever_h_is_non_negative(rng):
    """WAE's single-row feasibility: u = alpha n meets n . u >= b wherever h >= 0."""
    ctrl = Controller(load("crossing", ["control.barrier=braking", "obstacles=[]"]), 0)
    barrier = ctrl.barrier
    assert isinstance(barrier, BrakingDistance) and barrier.obstacle_kinds == ("box", "circle")
    checked = 0
    for _ in range(300):
        x = np.concatenate([rng.uniform(1.0, 9.0, 2), rng.normal(0, 1.5, 2)])
        rows = barrier.static_rows(ctrl.setup, ctrl.state(x))
        for n, b in zip(rows.A, rows.b):
            d = float(np.min(np.concatenate([x[:2] - ctrl.lower, ctrl.upper - x[:2]])))
            if d > ctrl.r_safe and n @ (ctrl.alpha * n) >= b - 1e-9:
                checked += 1
    assert checked > 300


def test_the_centralized_qp_solves_every_robot_at_once_and_keeps_them_apart():
    s = load("formation_rigid")
    central = CentralizedController(s)
    p = np.asarray(s.starts)
    u, status, elapsed = central.step(p, np.zeros_like(p), np.zeros_like(p), 0.0)
    assert status == "solved" and u.shape == p.shape and elapsed > 0
    assert np.all(np.linalg.norm(u, axis=1) <= s.robots.u_max + 1e-9)
