"""Formation topologies (agents/topology.py): sigma(t) as one robot sees it, the follower's
tracking law, the braked-robot disc, and the scenario keys."""

from __future__ import annotations

import numpy as np
import pytest

from hocbf_swarm.agents.topology import TopologyView, braked_disc, tracking_input
from hocbf_swarm.models.double_integrator import brake_command, step_double_integrator
from hocbf_swarm.scenario import ScenarioError, load


def view(robot: int, overrides: list[str] | None = None) -> TopologyView:
    s = load("leader_failure", overrides or [])
    return TopologyView(s.formation, robot, s.n_robots, s.network.neighbour_timeout)


def heard(now: float, ids=range(4)) -> dict[int, float]:
    return {j: now - 0.02 for j in ids}


def test_a_follower_tracks_the_leader_until_the_leader_leaves_the_alive_list():
    v = view(2)
    assert (v.kind, v.leader, v.reference(), v.leader_code) == ("leader_follower", 0, 0, 0)
    assert v.update(1.0, heard(1.0), alive=(0, 1, 2, 3)) == []
    made = v.update(1.02, heard(1.02), alive=(1, 2, 3))
    assert [(s.before, s.after, s.reason) for s in made] == [
        ("leader_follower:0", "leader_follower:1", "leader 0 left the alive list")]
    assert v.reference() == 1 and v.leader_code == 1


def test_the_successor_leads_and_every_survivor_computes_the_same_one():
    views = [view(i) for i in (1, 2, 3)]
    for v in views:
        v.update(3.0, heard(3.0), alive=(1, 2, 3))
    assert {v.leader for v in views} == {1}
    assert views[0].reference() is None  # robot 1 now tracks the goal itself
    assert [v.reference() for v in views[1:]] == [1, 1]


def test_silence_beyond_neighbour_timeout_is_a_failure_in_realtime_and_is_permanent():
    v = view(3)
    now = 2.0
    last = {0: now - 0.6, 1: now - 0.02, 2: now - 0.02}  # the leader unheard for 0.6 s > 0.5 s
    made = v.update(now, last, alive=None)
    assert made and made[0].reason == "leader 0 silent" and v.leader == 1
    v.update(now + 0.02, heard(now + 0.02), alive=None)  # the old leader is heard again: no flapping
    assert v.leader == 1 and 0 in v.failed


def test_nothing_fails_in_the_first_neighbour_timeout_of_the_run():
    v = view(1)
    assert v.update(0.1, {}, alive=None) == [] and v.leader == 0


def test_the_succession_list_skips_robots_already_failed_and_the_fallback_can_be_distributed():
    v = view(3, ["formation.succession=[2, 1]"])
    v.update(1.0, heard(1.0), alive=(1, 3))  # 0 and 2 gone
    assert v.leader == 1
    d = view(3, ['formation.on_leader_failure="distributed"'])
    made = d.update(1.0, heard(1.0), alive=(1, 2, 3))
    assert made[0].after == "distributed" and d.reference() is None and d.leader_code == -1


def test_a_scheduled_switch_happens_at_its_time_for_everyone():
    overrides = ['formation.switches=[{at_s=3, topology="distributed"}, '
                 '{at_s=5, topology="leader_follower", leader=2}]']
    for robot in (1, 3):
        v = view(robot, overrides)
        v.update(2.98, heard(2.98), alive=(0, 1, 2, 3))
        assert v.kind == "leader_follower"
        v.update(3.0, heard(3.0), alive=(0, 1, 2, 3))
        assert v.kind == "distributed"
        v.update(5.0, heard(5.0), alive=(0, 1, 2, 3))
        assert (v.kind, v.leader) == ("leader_follower", 2)
        assert [s.reason for s in v.switches] == ["scheduled at 3 s", "scheduled at 5 s"]


def test_a_hierarchy_tracks_each_robot_s_supervisor():
    s = load("hierarchy")
    refs = [TopologyView(s.formation, i, 7, 0.5).reference() for i in range(7)]
    assert refs == [None, 0, 0, 1, 1, 2, 2]


def test_the_tracking_law_holds_a_moving_offset_exactly():
    """A follower on its offset, matching the reference's velocity, gets exactly u_ref."""
    p_ref, v_ref, u_ref = np.array([1.0, 2.0]), np.array([0.5, 0.1]), np.array([0.2, -0.3])
    delta = np.array([-0.7, 0.0])
    u = tracking_input(p_ref + delta, v_ref, p_ref, v_ref, u_ref, delta, np.zeros(2), np.zeros(2), 0.5, 1.5)
    np.testing.assert_allclose(u, u_ref)
    behind = tracking_input(p_ref + delta - [0.1, 0.0], v_ref, p_ref, v_ref, u_ref, delta, np.zeros(2),
                            np.zeros(2), 0.5, 1.5)
    assert behind[0] > u_ref[0]  # behind its slot: it speeds up


def test_a_braked_robot_never_leaves_its_disc(rng):
    """The world holds any input of norm <= u_max for up to tau, then brakes (models/double_integrator.py);
    every position from the moment it is known dead lies within braked_disc. 200 robots at once."""
    u_max, dt, n = 2.0, 0.002, 200
    p0 = rng.uniform(-1, 1, (n, 2))
    v0 = rng.uniform(-2.5, 2.5, (n, 2))
    tau = rng.uniform(0.0, 0.4, n)
    known_dead_after = rng.uniform(0.0, tau)
    discs = [braked_disc(p0[k], v0[k], tau[k] + dt, u_max) for k in range(n)]  # timeouts: once per step
    centre, radius = np.array([c for c, _ in discs]), np.array([r for _, r in discs])
    p, v = p0.copy(), v0.copy()
    u = rng.normal(size=(n, 2))
    u *= (u_max * rng.uniform(0.5, 1.0, n) / np.linalg.norm(u, axis=1))[:, None]
    t = 0.0
    while t < tau.max() + 5.0:
        braked = t >= tau
        change = ~braked & (rng.random(n) < 0.05)  # it may change its command before it dies
        fresh = rng.normal(size=(n, 2))
        fresh *= (u_max / np.maximum(np.linalg.norm(fresh, axis=1), u_max))[:, None]
        u = np.where(change[:, None], fresh, u)
        u = np.where(braked[:, None], brake_command(v, u_max, dt), u)
        p, v = step_double_integrator(p, v, u, dt)
        t += dt
        watched = t >= known_dead_after
        assert np.all(np.linalg.norm(p - centre, axis=1)[watched] <= radius[watched] + 1e-9)
    assert np.all(np.linalg.norm(v, axis=1) < 1e-9)  # at rest: a fixed obstacle from then on


@pytest.mark.parametrize("override, key, message", [
    ('formation.topology="star"', "formation.topology", "must be one of"),
    ("formation.leader=7", "formation.leader", "robot id in 0..3"),
    ('formation.topology="hierarchical"', "formation.parents", "one supervisor per robot"),
    ("formation.parents=[-1, 0, 0, 0]", "formation.parents", 'is for topology = "hierarchical"'),
    ("formation.succession=[1, 1]", "formation.succession", "lists a robot twice"),
    ("formation.succession=[9]", "formation.succession", "ids must be in 0..3"),
    ('formation.on_leader_failure="panic"', "formation.on_leader_failure", "must be one of"),
    ('formation.switches=[{at_s=1, topology="ring"}]', "formation.switches.0.topology", "distributed or leader"),
])
def test_a_bad_topology_key_is_named_with_its_value(override, key, message):
    with pytest.raises(ScenarioError) as err:
        load("leader_failure", [override])
    assert key in str(err.value) and message in str(err.value)


def test_hierarchies_with_cycles_or_two_roots_are_refused():
    for parents, message in (("[-1, 2, 1, 0, 0, 1, 1]", "cycle"), ("[-1, -1, 0, 1, 1, 2, 2]", "exactly one root")):
        with pytest.raises(ScenarioError, match=message):
            load("hierarchy", [f"formation.parents={parents}"])


def test_switching_keys_need_the_switched_topology():
    with pytest.raises(ScenarioError, match='formation.succession.*is for topology = "switched"'):
        load("convoy", ["formation.succession=[1, 2]"])


def test_the_exact_braked_path_is_the_world_s_own_trajectory(tmp_path):
    """Lockstep, nothing on the actuation channel: a dead robot's last input is held until
    the world's command timeout, then the world brakes it. braked_path predicts that exactly."""
    from hocbf_swarm.models.double_integrator import braked_path
    from hocbf_swarm.protocol.messages import Actuation
    from hocbf_swarm.world.world import World

    s = load("leader_failure")
    world = World(s, tmp_path)
    u0 = np.array([1.2, -0.9])
    world.x[0, 2:] = world.v[0] = [1.5, 0.4]  # the state is x; p and v are its parts
    p0, v0 = world.p[0].copy(), world.v[0].copy()
    world.apply_commands([Actuation(0, 1, 0.0, u0, "solved", 1.0, ())])
    ts, ps, vs, us = braked_path(p0, v0, u0, s.world.command_timeout_s, s.robots.u_max, s.world.physics_dt_s)
    for k in range(len(ts)):
        np.testing.assert_allclose(world.p[0], ps[k], rtol=0, atol=1e-12)
        np.testing.assert_allclose(world.v[0], vs[k], rtol=0, atol=1e-12)
        world.advance()
    assert not np.any(vs[-1]) and ts[-1] > s.world.command_timeout_s


@pytest.mark.parametrize("sets, exact", [
    (["time.mode=lockstep"], True),
    (["time.mode=lockstep", 'network.channels=["share", "act"]', "network.loss=10%"], False),
    (["time.mode=realtime"], False),
])
def test_a_dead_robot_is_its_exact_path_only_when_lockstep_and_actuation_are_faultless(sets, exact):
    from hocbf_swarm.agents.controller import Controller
    from hocbf_swarm.agents.estimators import PeerState

    s = load("leader_failure", sets)
    c = Controller(s, 1)
    period = 1.0 / s.control.rate_hz
    c.book.dead_since[0] = 2.52
    if s.time.mode == "realtime":  # realtime's dead: its liveliness token went (agents/neighbours.py)
        c.book.gone[0] = 2.52
    last = PeerState(0, 125, 2.48, np.array([7.0, 7.0]), np.array([1.9, 1.9]), np.array([0.3, 0.3]))
    e = c.estimate(last, 2.52, np.array([6.0, 6.0]))
    if exact:  # on the path: u0 held, so ahead of the stale state, and no disc
        assert e.fixed_radius_m == 0.0 and e.p[0] > 7.0 + 1.9 * 2 * period
    else:
        assert e.fixed_radius_m > 0.5 and not np.any(e.v)
    older = PeerState(0, 120, 2.38, last.p, last.v, last.u)  # its last share was lost: not exact
    assert c.estimate(older, 2.52, np.array([6.0, 6.0])).fixed_radius_m > 0.5
