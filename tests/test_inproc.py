"""The in-process transport (hocbf_swarm/inproc.py, protocol/inproc.py): the same node code as the
multi-process lockstep, over an in-process bus, must give the same trajectory bit for bit.

The equivalence cells here run both ways and compare `trajectory_sha256`; `swarm bench
equivalence` runs the whole matrix (scenarios x networks x estimators)."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import env_with_rerun
from test_pinned_trajectories import CASES, PINNED, PINNED_COMPILED

from hocbf_swarm.protocol.inbox import Received
from hocbf_swarm.protocol.inproc import Bus, InprocSession, key_matches

SWARM = [sys.executable, "-m", "hocbf_swarm"]


@pytest.mark.parametrize("pattern,key,expected", [
    ("swarm/r1/share/*", "swarm/r1/share/3", True),
    ("swarm/r1/share/*", "swarm/r1/share/3/x", False),
    ("swarm/r1/**", "swarm/r1/share/3", True),
    ("swarm/r1/sense/2", "swarm/r1/sense/2", True),
    ("swarm/r1/sense/2", "swarm/r1/sense/12", False),
    ("swarm/r1/*/2", "swarm/r2/sense/2", False),
])
def test_key_expressions_match_as_zenoh_s_do_for_the_project_s_keys(pattern, key, expected):
    assert key_matches(pattern, key) is expected


def test_the_bus_leaves_out_a_session_s_own_samples_when_asked_and_drops_the_oldest_when_full():
    bus = Bus()
    a, b = InprocSession(bus), InprocSession(bus)
    own = a.subscribe_inproc("k/*", capacity=2, remote_only=True)
    every = a.subscribe_inproc("k/*", capacity=2, remote_only=False)
    a.declare_publisher("k/1").put(b"from a")
    pub = b.declare_publisher("k/2")
    for data in (b"1", b"2", b"3"):
        pub.put(data)
    assert [s.data for s in own] == [b"2", b"3"]  # a's own put left out; the oldest dropped
    assert [s.data for s in every] == [b"2", b"3"] and every[0].key == "k/2"


def run(out: Path, scenario: str, transport: str, *sets: str) -> dict:
    args = [*SWARM, "run", scenario, "--out", str(out), "--quiet", "--set", "time.mode=lockstep",
            "--set", f"time.transport={transport}", "--set", "world.figures=false"]
    for s in sets:
        args += ["--set", s]
    done = subprocess.run(args, capture_output=True, text=True, timeout=300, start_new_session=True)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads((out / "summary.json").read_text())


# Runs pinned in process (tests/test_pinned_trajectories.py) run here over processes only, against
# their pinned hash: the mixed swarm of every model below, the case study alone in
# tests/test_hosting_runs.py. A killed robot: tests/test_crash_runs.py, both ways.
CELLS = {
    "swap_circle, 100 ms, predict": ("swap_circle", "duration_s=6", "network.delay=100ms", "estimator=predict"),
    "formation_gap, 30 % loss": ("formation_gap", "duration_s=6", "network.loss=30%"),
    "swap_circle, bursts, split": ("swap_circle", "duration_s=6", "network.loss_model=gilbert_elliott",
                                   "network.ge_p=5%", "network.ge_r=20%", "network.ge_1_h=100%",
                                   "network.ge_1_k=0%", "estimator=split"),
    "crossing, partition, robust": ("crossing", "duration_s=6", "estimator=robust",
                                    "network.partitions=[{start_s=1.0, end_s=2.0, groups=[[0], [1, 2]]}]"),
}


@pytest.mark.lockstep
@pytest.mark.integration
@pytest.mark.parametrize("cell", list(CELLS))
def test_in_process_and_multi_process_lockstep_give_the_same_trajectory(tmp_path, cell):
    scenario, *sets = CELLS[cell]
    procs = run(tmp_path / "zenoh", scenario, "zenoh", *sets)
    inproc = run(tmp_path / "inproc", scenario, "inproc", *sets)
    assert inproc["status"] == procs["status"] == "completed"
    assert inproc["trajectory_sha256"] == procs["trajectory_sha256"]
    for key in ("collisions", "goals_reached", "dead_robots", "dead_at_s", "qp_infeasible_steps"):
        assert inproc[key] == procs[key], key
    assert inproc["network"]["share"]["dropped_loss"] == procs["network"]["share"]["dropped_loss"]
    assert {p["pid"] for p in inproc["processes"]} != {p["pid"] for p in procs["processes"]}
    assert len({p["pid"] for p in inproc["processes"]}) == 1  # one process: really in process


@pytest.mark.lockstep
@pytest.mark.integration
def test_a_mixed_swarm_over_processes_has_its_pinned_in_process_trajectory(tmp_path):
    scenario, overrides = CASES["heterogeneous"]
    procs = run(tmp_path / "zenoh", scenario, "zenoh", *overrides)
    assert procs["status"] == "completed" and len({p["pid"] for p in procs["processes"]}) == 6
    assert procs["models"] == ["double_integrator", "unicycle", "diff_drive", "omni", "unicycle_dynamic"]
    assert procs["trajectory_sha256"] == PINNED["heterogeneous"]


@pytest.mark.lockstep
@pytest.mark.integration
def test_the_compiled_core_over_processes_has_its_pinned_in_process_trajectory(tmp_path):
    """Each robot process compiles (or loads) the kernels itself: the same bits as in process."""
    scenario, overrides = CASES["three_d"]
    procs = run(tmp_path / "zenoh", scenario, "zenoh", *overrides, "control.core=compiled")
    assert procs["status"] == "completed" and len({p["pid"] for p in procs["processes"]}) == 4
    assert procs["trajectory_sha256"] == PINNED_COMPILED["three_d"]


@pytest.mark.lockstep
@pytest.mark.integration
def test_sweep_verify_reruns_cells_over_processes_and_catches_a_different_trajectory(tmp_path):
    out = tmp_path / "sweep"
    args = [*SWARM, "sweep", "crossing", "--grid", "estimator=last", "--set", "time.mode=lockstep",
            "--set", "time.transport=inproc", "--set", "duration_s=4", "--jobs", "1", "--out", str(out),
            "--verify", "1"]
    done = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "verify: 1 of 1 cells gave the same trajectory over processes" in done.stderr
    assert "sweep: cells run lockstep in process; seeds 0..0" in done.stderr
    (cell,) = [d for d in (out / "runs").iterdir() if d.is_dir()]
    rerun = json.loads((out / "verify" / cell.name / "summary.json").read_text())
    assert {p["pid"] for p in rerun["processes"]} != {rerun["processes"][0]["pid"]}  # really over processes
    summary = json.loads((cell / "summary.json").read_text())
    # both runs say where they came from, the same code under the same numeric profile
    here, there = summary["provenance"], rerun["provenance"]
    assert here["git"] == there["git"] and here["numerics"] == there["numerics"] and here["numerics"]["reference"]
    assert json.loads((out / "sweep.json").read_text())["provenance"]["packages"] == here["packages"]
    report = subprocess.run([*SWARM, "report", str(out)], capture_output=True, text=True, timeout=120)
    assert report.returncode == 0 and "code: hocbf-swarm" in report.stdout and "the reference profile" in report.stdout
    summary["trajectory_sha256"] = "0" * 64  # as if the in-process run had gone another way
    (cell / "summary.json").write_text(json.dumps(summary))
    again = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert again.returncode == 1 and "DIFFERENT" in again.stderr


def test_an_in_process_run_records_its_rerun_view_and_the_view_does_not_move_it(tmp_path):
    """`--rerun` was ignored in process (exit 0, no file); now it records as a world process does."""
    sets = ["--set", "time.mode=lockstep", "--set", "time.transport=inproc", "--set", "duration_s=3",
            "--set", "world.figures=false", "--quiet"]
    rrd = tmp_path / "view.rrd"
    viewed = subprocess.run([*SWARM, "run", "crossing", *sets, "--out", str(tmp_path / "a"), "--rerun", str(rrd)],
                            capture_output=True, text=True, timeout=300, env=env_with_rerun())
    plain = subprocess.run([*SWARM, "run", "crossing", *sets, "--out", str(tmp_path / "b")], capture_output=True,
                           text=True, timeout=300)
    assert viewed.returncode == 0 and plain.returncode == 0, viewed.stderr[-2000:] + plain.stderr[-2000:]
    data = rrd.read_bytes()
    assert data[:4] == b"RRF2" and all(e in data for e in (b"world/robots", b"safety/min_h_robot"))
    hashes = [json.loads((tmp_path / d / "summary.json").read_text())["trajectory_sha256"] for d in "ab"]
    assert hashes[0] == hashes[1]


# -- the robot node on its own, over the in-process bus (no processes, no network) -----------

import numpy as np  # noqa: E402

from hocbf_swarm import scenario as scen  # noqa: E402
from hocbf_swarm.agents.node import RobotNode  # noqa: E402
from hocbf_swarm.protocol import keys  # noqa: E402
from hocbf_swarm.protocol.messages import Actuation, Sense, Share, decode, encode  # noqa: E402

RUN = "rnode1"


def lone_node(robot: int = 0):
    """Robot `robot` of the crossing scenario (3 robots) in lockstep, with a test session on
    the same bus that plays the world and the other robots."""
    s = scen.load("crossing", ["time.mode=lockstep"])
    bus = Bus()
    node = RobotNode(s, robot, RUN, InprocSession(bus))
    tester = InprocSession(bus)
    acts = tester.subscribe_inproc(keys.channel_wildcard(RUN, "act"), 64, remote_only=False)
    shares = tester.subscribe_inproc(keys.channel_wildcard(RUN, "share"), 64, remote_only=False)
    return s, node, tester, acts, shares


def tick(s, robot: int, step: int, alive=(0, 1, 2)) -> bytes:
    p = np.asarray(s.starts[robot], float)
    return encode(Sense(robot, step, step * s.world.physics_dt_s, p, np.zeros(2), (), tuple(alive)))


def test_a_node_answers_a_tick_with_its_share_first_then_its_actuation():
    s, node, tester, acts, shares = lone_node()
    tester.put(keys.robot_key(RUN, "sense", 0), tick(s, 0, 0))
    node.pump()
    assert node.tick is not None and node.tick.step == 0
    node.answer_tick(node.tick, 0)
    (share,), (act,) = list(shares), list(acts)
    share, act = decode(share.data, "share", 2, 0), decode(act.data, "act", 2, 0)
    assert isinstance(share, Share) and isinstance(act, Actuation)
    assert share.seq == act.seq == 1 and np.array_equal(share.u, act.u)
    assert np.linalg.norm(act.u) <= s.robots.u_max * (1 + 1e-6) and act.status == "solved"


def test_a_node_rejects_counts_and_never_applies_a_forged_corrupted_or_absurd_share():
    s, node, tester, acts, shares = lone_node()
    tester.put(keys.robot_key(RUN, "sense", 0), tick(s, 0, 0))
    forged = encode(Share(0, 1, 0.0, np.array([5.0, 5.0]), np.zeros(2), np.zeros(2), 0.0))  # in robot 0's name
    tester.put(keys.robot_key(RUN, "share", 0), forged)
    flipped = bytearray(encode(Share(1, 1, 0.0, np.array([5.0, 5.0]), np.zeros(2), np.zeros(2), 0.0)))
    huge = encode(Share(2, 1, 0.0, np.array([5.0, 5.0]), np.zeros(2), np.array([1e6, 0.0]), 0.0))
    tester.put(keys.robot_key(RUN, "share", 2), huge)
    flipped[10] ^= 0x40  # one flipped bit: the checksum catches it
    tester.put(keys.robot_key(RUN, "share", 1), bytes(flipped))
    node.pump()
    assert node.rejects.as_dict() == {"share:checksum": 1, "share:input_bound": 1, "share:own_id": 1}
    assert node.peers == {}  # none of them reached the peer table


def test_lockstep_release_hides_a_share_sent_at_the_tick_itself():
    """A peer's share stamped at tick k is never visible at tick k, whether or not it arrived
    first: the rule that makes the answer independent of delivery order."""
    s, node, tester, acts, shares = lone_node()
    step = int(round(1.0 / (s.control.rate_hz * s.world.physics_dt_s)))  # the next control step's tick
    tester.put(keys.robot_key(RUN, "sense", 0), tick(s, 0, 0))
    node.pump()
    node.answer_tick(node.tick, 0)
    same_tick = encode(Share(1, 1, 0.0, np.array([3.0, 3.0]), np.zeros(2), np.zeros(2), 0.0))
    tester.put(keys.robot_key(RUN, "share", 1), same_tick)  # sent at t = 0, the tick's own time
    node.pump()
    assert 1 not in node.peers  # held: t_sent is not strictly before now
    tester.put(keys.robot_key(RUN, "sense", 0), tick(s, 0, step))
    node.pump()
    assert 1 in node.peers and np.array_equal(node.peers[1].p, [3.0, 3.0])  # released at the next tick


@pytest.mark.integration
def test_a_realtime_node_takes_a_share_that_comes_before_its_first_sensing():
    """A peer's share (or a hostile session's) can arrive before a robot's first tick: the
    clock reads 0 then, and the share enters the link (found by the hostile-messages run,
    which crashed a robot this way)."""
    s = scen.load("crossing", ["time.mode=realtime"])
    bus = Bus()
    node = RobotNode(s, 0, RUN, InprocSession(bus))
    share = encode(Share(1, 1, 0.0, np.array([5.0, 5.0]), np.zeros(2), np.zeros(2), 0.0))
    # As over Zenoh in realtime: the sample carries the arrival time the router stamped.
    node.share_sub._items.append(Received(keys.robot_key(RUN, "share", 1), share, time.monotonic()))
    node.pump()
    assert node.tick is None and node.world_time() == 0.0
    assert node.injector.stats["share"].received == 1 and 1 in node.peers


@pytest.mark.lockstep
@pytest.mark.integration
def test_a_3d_swarm_over_processes_is_its_in_process_run_and_is_recorded_in_3d(tmp_path):
    """stress/sphere12: twelve double integrators in R^3 crossing the centre of a sphere, one
    process each over Zenoh, then in process: one trajectory, no contact, and a 3-D view."""
    procs = run(tmp_path / "zenoh", "stress/sphere12", "zenoh", "duration_s=5")
    assert len({p["pid"] for p in procs["processes"]}) == 13  # the world and twelve robots
    here = run(tmp_path / "inproc", "stress/sphere12", "inproc", "duration_s=5")
    assert procs["trajectory_sha256"] == here["trajectory_sha256"]
    assert procs["collisions"] == 0 and procs["min_h_robot"] > 0
    rrd = subprocess.run([*SWARM, "rerun", str(tmp_path / "zenoh"), "--out", str(tmp_path / "v.rrd")],
                         capture_output=True, text=True, timeout=120, env=env_with_rerun())
    assert rrd.returncode == 0, rrd.stderr
    assert all(e in (tmp_path / "v.rrd").read_bytes() for e in (b"world3d/robots", b"world3d/velocities"))
