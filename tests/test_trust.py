"""Realtime results you can trust: the parts, one by one (the runs: test_crash_runs.py,
test_security_runs.py; the table of faults and attacks: `swarm bench trust`)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hocbf_swarm.bench_trust import refused, row
from hocbf_swarm.protocol.inbox import Doorbell, PerSender
from hocbf_swarm.protocol.inproc import Bus, InprocSession
from hocbf_swarm.protocol.messages import Actuation, Assumed, RejectCounter, Rejected
from hocbf_swarm.protocol.windows import check_seq
from hocbf_swarm.scenario import load
from hocbf_swarm.world.health import run_health
from hocbf_swarm.world.process_faults import robot_process_problem
from hocbf_swarm.world.recorder import write_json_atomic
from hocbf_swarm.world.world import World


def test_a_pid_is_believed_only_for_the_robots_own_agent_process_of_this_run():
    fake = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)", "agent", "--ids", "0-2",
                             "--run-id", "rx"])
    try:
        time.sleep(0.2)
        assert robot_process_problem(fake.pid, 1, "rx") is None
        assert "does not host robot 3" in robot_process_problem(fake.pid, 3, "rx")
        assert "not of run" in robot_process_problem(fake.pid, 1, "ry")
    finally:
        fake.kill()
        fake.wait()
    assert "the world" in robot_process_problem(os.getpid(), 1, "rx")  # the forged hello of the issue
    assert "the world" in robot_process_problem(os.getppid(), 1, "rx")
    assert "not an agent" in robot_process_problem(subprocess.Popen(["sleep", "5"]).pid, 1, "rx")


def test_a_flood_on_one_robots_key_leaves_the_others_messages_alone():
    bus = Bus()
    world, robot0, robot1 = InprocSession(bus), InprocSession(bus), InprocSession(bus)
    inbox = PerSender(world, [f"swarm/r/act/{i}" for i in range(2)], Doorbell(), capacity=16, budget=4)
    robot0.put("swarm/r/act/0", b"genuine")
    for k in range(1000):  # far more than its ring holds: only its own oldest are dropped
        robot1.put("swarm/r/act/1", b"flood %d" % k)
    first_pass = []
    while (got := inbox.try_recv()) is not None:
        first_pass.append(got)
    assert first_pass[0].data == b"genuine"
    assert [g.key for g in first_pass].count("swarm/r/act/1") == 4  # its budget per pass
    second = []
    while (got := inbox.try_recv()) is not None:
        second.append(got.data)
    assert second == [b"flood %d" % k for k in range(988, 992)]  # the next pass: the next 4 of its newest 16


def test_the_worlds_seq_window_counts_wall_time_not_its_slipping_clock(tmp_path):
    w = World(load("case_study", ["time.mode=realtime"]), tmp_path)
    assert w.t == 0.0
    w.started_mono = time.monotonic() - 10.0  # the world stalled for 10 s: its clock still reads 0
    check_seq(10 * 50, w.seq_clock_s(), 50.0)  # a robot that counted 10 s of periods meanwhile
    with pytest.raises(Rejected, match="seq_ahead"):
        check_seq(20 * 50, w.seq_clock_s(), 50.0)


def world_of(tmp_path, *sets: str) -> World:
    return World(load("case_study", list(sets)), tmp_path)


def test_an_actuation_is_refused_for_what_it_says_of_its_neighbours(tmp_path):
    w = world_of(tmp_path)
    u = np.zeros(2)
    w.check_actuation(1, Actuation(1, 1, 0.0, u, "solved", 1.0, (Assumed(0, np.ones(2), 0.1),)))
    for nbrs, reason in [((Assumed(0, np.array([1e308, 0.0]), 0.1),), "input_bound"),  # once: Infinity in JSON
                         ((Assumed(1, u, 0.1),), "bad_value"), ((Assumed(7, u, 0.1),), "bad_value"),
                         ((Assumed(0, u, 0.1), Assumed(0, u, 0.1)), "bad_value"),
                         ((Assumed(0, u, -1e9),), "out_of_range"), ((Assumed(0, u, 1e9),), "out_of_range"),
                         ((Assumed(0, u, 0.1), Assumed(2, u, float("nan"))), "out_of_range")]:
        with pytest.raises(Rejected) as err:
            w.check_actuation(1, Actuation(1, 1, 0.0, u, "solved", 1.0, nbrs))
        assert err.value.reason == reason
    # the first neighbour beyond its bound is named, its norm finite (the overflow-free one)
    bound = w.models[0].accel_bound
    nbrs = (Assumed(0, np.array([bound, 0.0]), 0.1), Assumed(2, np.array([1e308, 1e308]), 0.1),
            Assumed(3, np.array([0.0, 2.0 * bound]), 0.1))
    with pytest.raises(Rejected, match=r"neighbour 2's u_hat: \|\|u\|\| = 1\.414e\+308"):
        w.check_actuation(1, Actuation(1, 1, 0.0, u, "solved", 1.0, nbrs))
    w.check_actuation(1, Actuation(1, 1, 0.0, u, "solved", 1.0, nbrs[:1]))  # at the bound: taken


_WORLDS: list[World] = []


def _shared_world(tmp_path_factory) -> World:
    """One world for every example: its checks of an actuation change nothing in it."""
    if not _WORLDS:
        _WORLDS.append(world_of(tmp_path_factory.mktemp("w")))
    return _WORLDS[0]


def _passes_alone(w: World, i: int, msg: Actuation) -> bool:
    try:
        w.check_actuation(i, msg)
    except Rejected:
        return False
    return True


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 4), st.sampled_from([0.0, 0.5, 1.0, 1.0000011, 3.0, 1e308]),
                          st.sampled_from([-1, 0, 7]),
                          st.lists(st.tuples(st.integers(-1, 6), st.sampled_from([0.0, 0.9, 1.0, 2.0, 1e308,
                                                                                  float("nan")]),
                                             st.sampled_from([0.1, -3.0, 1e9, float("nan")])), max_size=5)),
                min_size=1, max_size=6))
def test_a_ticks_actuations_pass_together_exactly_when_each_passes_alone(tmp_path_factory, cases):
    """`World.actuations_pass` (a tick's checks as columns) says True exactly when every one of
    them passes `check_actuation` alone (a nan age included, wherever it is)."""
    w = _shared_world(tmp_path_factory)
    bound = w.models[0].accel_bound
    msgs = [(i, Actuation(i, 1, 0.0, np.array([u * bound, 0.0]), "solved", 1.0,
                          tuple(Assumed(j, np.array([0.0, a * bound]), age) for j, a, age in nbrs), leader))
            for i, u, leader, nbrs in cases]
    alone = all(_passes_alone(w, i, msg) for i, msg in msgs)
    assert w.actuations_pass(msgs) == alone
    honest = [(i, Actuation(i, 1, 0.0, np.zeros(2), "solved", 1.0,
                            tuple(Assumed(j, np.zeros(2), 0.1) for j in range(5) if j != i)))
              for i, *_ in cases]
    assert w.actuations_pass(honest)


def test_a_share_cell_far_from_the_robot_is_not_believed_and_the_first_word_stands(tmp_path):
    w = world_of(tmp_path, "time.mode=lockstep", "network.share_scope=cells")
    true_cell = w.grid.cell(w.p[1])
    w.note_share_cell(1, 1, true_cell)
    w.note_share_cell(1, 1, tuple(c + 1 for c in true_cell))  # a second word for seq 1: ignored
    assert w.share_cells[1][1] == true_cell
    w.note_share_cell(1, 2, tuple(c + 9 for c in true_cell))  # nine cells off: a lie
    assert 2 not in w.share_cells[1] and w.implausible_cells == 1
    assert w._cell_at(1, 2) == true_cell  # the promise follows the last believed cell


def test_health_is_ok_for_a_clean_run_and_names_each_reason_when_degraded(tmp_path):
    w = world_of(tmp_path)
    w.step = w.n_steps
    ok = run_health(w, "completed", RejectCounter(), set())
    assert ok["verdict"] == "ok" and ok["reasons"] == []
    w.clock_slip_s = 2.0
    w.braked_steps_by_robot[2] = w.n_steps // 2
    w.commands[:] = 100
    w.commands_too_old[0] = 50
    rejects = RejectCounter()
    rejects.reject("act", "swarm/r/act/1", Rejected("seq_ahead"))
    rejects.reject("act", "swarm/r/act/1", Rejected("checksum"))  # corruption: not a verdict by itself
    w.dead = {3}
    bad = run_health(w, "completed", rejects, {0, 1})
    assert bad["verdict"] == "degraded"
    text = "; ".join(bad["reasons"])
    for part in ("slipped 2.00 s", "braked for silence", "50 commands dropped", "1 messages refused",
                 "robots [3] counted dead", "no statistics from robots [0, 1]"):
        assert part in text, (part, text)
    assert bad["refused_implausible"] == {"world": 1, "robots": 0}


def test_a_run_still_going_is_pending_not_degraded(tmp_path):
    """The placeholder summary of a run in progress (what a sweep's partial results.csv lists for
    a cell being run) has no statistics yet: that is not a fault to report."""
    w = world_of(tmp_path)
    h = run_health(w, "running", RejectCounter(), {0, 1})
    assert h["verdict"] == "pending" and h["reasons"] == []
    assert run_health(w, "crashed", RejectCounter(), {0, 1})["verdict"] == "degraded"


def test_health_leaves_out_robots_a_process_fault_hit(tmp_path):
    w = world_of(tmp_path, 'faults.process=[{robot=2, at_s=1.0, action="kill"}]')
    w.step = w.n_steps
    w.braked_steps_by_robot[2] = w.n_steps
    w.dead = {2}
    assert run_health(w, "completed", RejectCounter(), set())["verdict"] == "ok"


def test_a_summary_never_holds_infinity(tmp_path):
    path = tmp_path / "s.json"
    write_json_atomic(path, {"a": float("inf"), "b": [np.float64("nan"), 1.5], "c": np.array([np.inf, 2.0])})

    def refuse(name):
        raise ValueError(name)

    assert json.loads(path.read_text(), parse_constant=refuse) == {"a": None, "b": [None, 1.5], "c": [None, 2.0]}


def test_the_trust_table_counts_refusals_from_senders_other_than_the_attacked_one():
    s = {"_exit": 0, "status": "completed", "goals_reached": 5, "robots": 5, "collisions": 0, "min_h_robot": 0.1,
         "rejected_messages": {"act:seq_ahead": 7}, "rejected_from": {"act/1": 6, "act/2": 1},
         "rejected_by_robots": {"0": {"reasons": {"share:seq_ahead": 3}, "from": {"share/1": 3}}},
         "health": {"verdict": "degraded", "reasons": ["x"]}}
    assert refused(s, 1) == (1, 10)
    assert row("c", s, 1)["refused_others"] == 1 and row("c", s, 1)["verdict"] == "degraded"


def test_with_sensed_neighbour_states_a_share_places_nobody_and_moves_nobody():
    """An insider holding robot 1's credentials can say anything about robot 1 within the
    windows; with `network.neighbour_states = "sensed"` its word about a state is never taken."""
    from hocbf_swarm.agents.node import RobotNode
    from hocbf_swarm.protocol import keys
    from hocbf_swarm.protocol.messages import Sense, Sensed, Share, encode

    s = load("crossing", ["time.mode=lockstep", "network.neighbour_states=sensed"])
    bus = Bus()
    node, tester = RobotNode(s, 0, "rs", InprocSession(bus)), InprocSession(bus)
    dt = s.world.physics_dt_s
    step = int(round(1.0 / (s.control.rate_hz * dt)))
    p1 = np.array([1.0, 1.0])
    tester.put(keys.robot_key("rs", "sense", 0), encode(Sense(0, 0, 0.0, np.zeros(2), np.zeros(2),
                                                              (Sensed(1, p1, np.zeros(2)),), (0, 1, 2))))
    node.pump()
    lies = {1: np.array([4.0, 4.0]), 2: np.array([0.3, 0.0])}  # robot 1 pulled away; a ghost of robot 2 near
    for j, p in lies.items():
        tester.put(keys.robot_key("rs", "share", j), encode(Share(j, 1, 0.0, p, np.ones(2), np.array([0.5, 0.0]),
                                                                  0.0)))
    tester.put(keys.robot_key("rs", "sense", 0), encode(Sense(0, step, step * dt, np.zeros(2), np.zeros(2),
                                                              (Sensed(1, p1, np.zeros(2)),), (0, 1, 2))))
    node.pump()
    assert np.array_equal(node.peers[1].p, p1) and np.array_equal(node.peers[1].v, np.zeros(2))  # sensed, not said
    assert np.array_equal(node.peers[1].u, [0.5, 0.0])  # its input is taken
    assert 2 not in node.peers and node.unsensed_inputs[2][0] == 1  # nobody placed; the input waits


def test_a_share_faster_than_its_senders_model_can_go_is_refused():
    from hocbf_swarm.agents.node import RobotNode
    from hocbf_swarm.protocol import keys
    from hocbf_swarm.protocol.messages import Share, encode

    s = load("case_study", ["time.mode=lockstep", "robots.model=unicycle"])
    bus = Bus()
    node, tester = RobotNode(s, 0, "ru", InprocSession(bus)), InprocSession(bus)
    bound = node.model.speed_bound
    for speed in (0.9 * bound, 10.0 * bound):
        tester.put(keys.robot_key("ru", "share", 1), encode(Share(1, 1, 0.0, np.ones(2), np.array([speed, 0.0]),
                                                                  np.zeros(2), 0.0)))
    node.pump()
    assert node.rejects.as_dict() == {"share:out_of_range": 1}


def test_a_realtime_neighbour_the_world_brakes_is_a_fixed_disc_until_its_commands_return():
    """A SIGSTOPped robot was a reachable set whose centre kept moving at its last velocity
    while the world had braked it; its neighbours ran into it (3 of 4 runs)."""
    from hocbf_swarm.agents.estimators import PeerState, make_estimator
    from hocbf_swarm.agents.neighbours import NeighbourBook
    from hocbf_swarm.agents.topology import braked_disc
    from hocbf_swarm.models.config import robot_models

    s = load("crossing", ["time.mode=realtime"])
    book = NeighbourBook(s, 0, robot_models(s), make_estimator(s.estimator))
    peer = PeerState(1, 10, 1.0, np.array([3.0, 3.0]), np.array([1.0, 0.0]), np.zeros(2))
    y = np.zeros(2)
    book.dead_now = (1,)  # the world's sensing at t = 1.3 lists robot 1 braked
    book.note_alive(1.3)
    later = [book.estimate(peer, t, y) for t in (1.3, 2.0, 4.0)]
    centre, radius = braked_disc(peer.p, peer.v, 0.3 + s.world.physics_dt_s, float(book.accel_bounds[1]))
    for est in later:  # the same disc however long the silence: braking began by t = 1.3
        assert np.allclose(est.p, centre) and est.fixed_radius_m == pytest.approx(radius) and not est.v.any()
    book.note_alive(4.5)  # still listed: the disc keeps its start
    assert book.braked_since == {1: 1.3}
    book.dead_now = ()
    book.note_alive(5.0)  # its commands are back: no longer braked
    est = book.estimate(peer, 5.0, y)
    assert est.fixed_radius_m == 0.0 and est.margin_m > 0  # silent for 4 s: its reachable set again
    book.gone = {1: 2.0}  # its process died by t = 2: braking began by its last lease
    est = book.estimate(peer, 5.0, y)
    # its last command's stamp led the clock by two periods at most, and held for its lease
    tau = 2.0 + s.command_lease_s + 2 * s.control_period_s - 1.0 + s.world.physics_dt_s
    assert est.fixed_radius_m == pytest.approx(braked_disc(peer.p, peer.v, tau, float(book.accel_bounds[1]))[1])


def test_the_realtime_world_lists_whom_it_brakes_in_every_sensing_message(tmp_path):
    from hocbf_swarm.protocol.messages import Sense, decode
    from hocbf_swarm.world.clock import _publish_sensing

    w = world_of(tmp_path, "time.mode=realtime")
    sent = []

    class Pub:
        def put(self, data: bytes) -> None:
            sent.append(decode(data, "sense", 2, None))

    w.braked[:] = [False, True, False, True, False]
    _publish_sensing(w, [Pub() for _ in range(5)])
    assert all(isinstance(m, Sense) and m.dead == (1, 3) for m in sent)


def test_fail_degraded_turns_a_clean_but_degraded_run_into_exit_5(tmp_path):
    from hocbf_swarm.launcher import EXIT_DEGRADED, exit_status

    for verdict, asked, code, expected in [("degraded", True, 0, EXIT_DEGRADED), ("degraded", False, 0, 0),
                                           ("ok", True, 0, 0), ("degraded", True, 1, 1)]:
        write_json_atomic(tmp_path / "summary.json", {"health": {"verdict": verdict}})
        assert exit_status(code, tmp_path, asked) == expected
    assert exit_status(0, tmp_path / "missing", True) == 0  # no summary: the launcher's own status


def test_a_lockstep_robot_named_by_the_worlds_waiting_for_a_tick_it_answered_sends_its_answer_again():
    """A flood of forged actuations on robot 1's key can push its genuine answer out of the
    world's ring before the world reads it; the world then waits, naming robot 1 in `Waiting`
    every deadline. The robot sends the same bytes again (the world takes a seq once), and only
    for the tick it answered."""
    from hocbf_swarm.agents.node import RobotNode
    from hocbf_swarm.protocol import keys
    from hocbf_swarm.protocol.messages import Sense, Waiting, decode, encode

    s = load("case_study", ["time.mode=lockstep"])
    bus = Bus()
    node, world = RobotNode(s, 0, "rw", InprocSession(bus)), InprocSession(bus)
    acts = world.subscribe_inproc(keys.channel_wildcard("rw", "act"), 64, remote_only=True)
    tick = Sense(0, 0, 0.0, np.asarray(s.starts[0]), np.zeros(2), (), tuple(range(s.n_robots)))
    world.put(keys.robot_key("rw", "sense", 0), encode(tick))
    node.pump()
    node.answer_tick(node.tick, 0)
    assert len(acts) == 1 and decode(acts[0].data, "act", 2).seq == 1
    for waiting in (Waiting(0, (1, 2)), Waiting(1, (0,))):  # another robot's wait; a tick not yet answered
        world.put(keys.control_key("rw"), encode(waiting))
        node.pump()
    assert len(acts) == 1 and node.acts_resent == 0
    world.put(keys.control_key("rw"), encode(Waiting(0, (0, 3))))
    node.pump()
    assert len(acts) == 2 and acts[1].data == acts[0].data and node.acts_resent == 1
    assert node.stats().control["acts_resent"] == 1
