"""The in-process reference (no network): the scenarios do what their files promise."""

from __future__ import annotations

import numpy as np

from hocbf_swarm.scenario import load
from hocbf_swarm.simulate import simulate


def test_case_study_is_safe_and_converges_in_the_ideal_setting():
    s = load()
    r = simulate(s)
    m = r.monitor
    assert m.collisions == 0 and m.min_h_robot > 0 and m.min_h_obstacle > 0
    dist = np.linalg.norm(r.p[-1] - np.asarray(s.robots.goal), axis=1)
    assert np.all(dist <= s.robots.goal_tolerance)
    assert m.input_bound_breaches == 0


def test_case_study_is_safe_with_asynchronous_robots_and_shared_states():
    s = load()
    r = simulate(s, phase_steps=[0, 3, 7, 2, 9], peer_states="shared")
    assert r.monitor.collisions == 0
    assert np.all(np.linalg.norm(r.p[-1] - np.asarray(s.robots.goal), axis=1) <= s.robots.goal_tolerance)


def test_pair_constraints_are_what_keeps_the_crossing_safe():
    on = simulate(load("crossing")).monitor
    off = simulate(load("crossing", ["control.inter_robot=false"])).monitor
    assert on.robot_collisions == 0 and on.min_h_robot > 0
    assert off.robot_collisions >= 1 and off.min_h_robot < 0


def test_three_dimensional_robots_avoid_each_other_head_on():
    # R covers the workspace: a head-on pair closes at up to ~5 m/s, and a neighbour first
    # seen inside its braking distance cannot be avoided (see the 2-D twin below).
    s = load(None, [
        "robots.sensing_radius=10.0",
        "dim=3", "workspace.lower=[0.0, 0.0, 0.0]", "workspace.upper=[10.0, 10.0, 10.0]",
        "robots.start=[[2.0, 5.0, 5.0], [8.0, 5.1, 5.0]]", "robots.goal=[[8.0, 5.0, 5.2], [2.0, 5.0, 4.9]]",
        "obstacles=[]", "duration_s=10.0", "control.polygon_sides=32",
    ])
    m = simulate(s).monitor
    assert m.collisions == 0 and m.min_h_robot > 0 and m.input_bound_breaches == 0


def test_a_neighbour_seen_too_late_is_hit_and_the_world_says_so():
    """R = 3 m is shorter than the braking distance of two robots closing at ~5 m/s."""
    s = load(None, ["robots.start=[[2.0, 5.0], [8.0, 5.1]]", "robots.goal=[[8.0, 5.0], [2.0, 5.0]]",
                    "obstacles=[]", "duration_s=10.0", "robots.sensing_radius=3.0"])
    assert simulate(s).monitor.robot_collisions == 1
    safe = simulate(load(None, ["robots.start=[[2.0, 5.0], [8.0, 5.1]]", "robots.goal=[[8.0, 5.0], [2.0, 5.0]]",
                                "obstacles=[]", "duration_s=10.0", "robots.sensing_radius=10.0"]))
    assert safe.monitor.robot_collisions == 0


def test_distributed_and_centralized_formations_are_both_safe_and_close():
    s = load("formation_rigid", ["duration_s=12.0"])
    distributed = simulate(s)
    centralized = simulate(s, controller="centralized")
    assert distributed.monitor.collisions == 0 and centralized.monitor.collisions == 0
    assert centralized.not_solved == 0
    assert np.linalg.norm(distributed.p - centralized.p, axis=2).max() < 0.05  # metres, whole run


def test_the_centralized_qp_keeps_crossing_robots_apart():
    r = simulate(load("crossing"), controller="centralized")
    assert r.monitor.collisions == 0 and r.monitor.min_h_robot > 0 and r.not_solved == 0
