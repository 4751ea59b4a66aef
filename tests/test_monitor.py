"""The world's safety and assumption monitors, on hand-made states."""

from __future__ import annotations

import numpy as np
import pytest

from hocbf_swarm.geometry.obstacles import ObstacleArrays, obstacle_h, pair_h
from hocbf_swarm.protocol.messages import Assumed
from hocbf_swarm.scenario import Obstacle
from hocbf_swarm.world.monitor import AssumptionMonitor, SafetyMonitor


def monitor(n=2, obstacles=(), walls=True) -> SafetyMonitor:
    return SafetyMonitor(
        n=n, d_safe=0.5, r_safe=0.2, u_max=1.0, goals=np.full((n, 2), 9.0), goal_tolerance=0.1,
        obstacles=ObstacleArrays.from_obstacles(obstacles, 2), lower=np.zeros(2), upper=np.full(2, 10.0),
        walls=walls, dt_s=0.01,
    )


def test_pair_h_is_the_squared_distance_minus_d_safe_squared():
    p = np.array([[0.0, 0.0], [3.0, 4.0], [0.0, 1.0]])
    np.testing.assert_allclose(pair_h(p, 1.0), [24.0, 0.0, 17.0])  # (0,1), (0,2), (1,2)


def test_obstacle_h_uses_the_closest_point_and_scenario_order():
    obs = [Obstacle("circle", centre=(5.0, 5.0), radius=1.0), Obstacle("box", lower=(0.0, 0.0), upper=(1.0, 1.0))]
    h = obstacle_h(np.array([[3.0, 5.0], [2.0, 1.0]]), obs, 0.5)
    np.testing.assert_allclose(h, [[1.0 - 0.25, 20.0 - 0.25], [(5.0 - 1.0) ** 2 - 0.25, 1.0 - 0.25]])


def test_a_contact_episode_counts_once_even_when_it_chatters():
    m = monitor()
    for k, gap in enumerate([1.0, 0.49, 0.5001, 0.4999, 0.5002, 1.0, 0.3]):
        m.observe(k * 0.01, np.array([[2.0, 2.0], [2.0 + gap, 2.0]]), np.zeros((2, 2)))
    assert m.robot_collisions == 2  # the chatter around d_safe is one episode; 0.3 is a second
    assert m.violation_steps == 3
    assert m.violation_time_s == pytest.approx(0.03)
    assert m.min_h_robot == pytest.approx(0.3**2 - 0.25)
    assert [e["t_s"] for e in m.events] == [0.01, 0.06]


def test_obstacle_and_wall_contacts_are_collisions_too():
    m = monitor(n=1, obstacles=[Obstacle("box", lower=(4.0, 4.0), upper=(6.0, 6.0))])
    m.observe(0.0, np.array([[3.9, 5.0]]), np.zeros((1, 2)))
    m.observe(0.01, np.array([[0.1, 5.0]]), np.zeros((1, 2)))
    assert m.obstacle_collisions == 1 and m.wall_collisions == 1 and m.collisions == 2
    assert m.min_h_wall == pytest.approx(0.01 - 0.04)


def test_time_to_goal_is_the_last_entry_into_the_goal_ball():
    m = monitor(n=1)
    for k, x in enumerate([8.0, 8.95, 8.5, 8.95, 9.0]):
        m.observe(k * 1.0, np.array([[x, 9.0]]), np.zeros((1, 2)))
    assert m.goal_since[0] == 3.0


def test_a_batch_of_steps_tracks_goals_as_step_by_step(rng):
    """observe_batch's goal times (one pass over the batch) are observe's, step after step."""
    for _ in range(200):
        n, T = 3, int(rng.integers(1, 12))
        one, batch = monitor(n=n), monitor(n=n)
        before = np.where(rng.random(n) < 0.5, 0.5, np.nan)  # some robots inside since before the batch
        one.goal_since, batch.goal_since = before.copy(), before.copy()
        P = 9.0 + rng.choice([0.0, 0.05, 0.3], size=(T, n, 2))  # inside, inside, outside the 0.1 ball
        ts = 1.0 + 0.01 * np.arange(T)
        for k in range(T):
            one._goals(float(ts[k]), P[k])
        batch.observe_batch(ts, P, np.zeros((n, 2)))
        np.testing.assert_array_equal(one.goal_since, batch.goal_since)


def test_input_bound_breaches_are_counted():
    m = monitor()
    m.observe(0.0, np.array([[2.0, 2.0], [5.0, 5.0]]), np.array([[0.6, 0.8], [1.0, 0.1]]))
    assert m.input_bound_breaches == 1


def test_assumption_monitor_measures_the_error_against_what_was_applied():
    a = AssumptionMonitor()
    applied = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 2.0]])
    a.observe(0.5, 0, [Assumed(1, np.array([1.0, 0.0]), 0.02), Assumed(2, np.zeros(2), 0.04)], applied)
    s = a.summary()
    assert s["samples"] == 2 and s["max"] == pytest.approx(2.0)
    assert a.age_summary()["max"] == pytest.approx(0.04)
    assert [row[2:4] for row in a.take_rows()] == [(1, 0.0), (2, 2.0)] and a.pending == []
    a.observe(0.6, 0, [Assumed(0, np.zeros(2), 0.0), Assumed(9, np.zeros(2), 0.0)], applied)
    assert a.summary()["samples"] == 2  # itself and unknown ids are ignored


def test_assumption_quantiles_come_from_a_fixed_size_histogram_to_within_four_percent(rng):
    a = AssumptionMonitor()
    errors = rng.uniform(0.1, 1.0, 5000)
    applied = np.zeros((2, 2))
    for e in errors:
        a.observe(0.0, 0, [Assumed(1, np.array([e, 0.0]), 0.02)], applied)
        a.take_rows()
    s = a.summary()
    assert s["samples"] == 5000 and s["max"] == pytest.approx(errors.max())
    for q, key in ((0.5, "p50"), (0.95, "p95")):
        assert s[key] == pytest.approx(np.quantile(errors, q), rel=0.04)
    assert a.errors.counts.size < 1000  # the memory does not grow with the samples
