"""Integration: `swarm run` as real OS processes talking over real Zenoh sessions.

Each test launches the `swarm` command in its own process group (as a terminal would),
and reads what the world certified in the run directory.
"""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
import uuid
import zlib
from pathlib import Path

import msgpack
import numpy as np
import pyarrow.parquet as pq
import pytest
from conftest import env_with_rerun

from hocbf_swarm.protocol.messages import SCHEMA_VERSION

pytestmark = pytest.mark.integration
SWARM = [sys.executable, "-m", "hocbf_swarm"]
FIGURES = ["fig3_1_positions.png", "fig3_2_trajectories.png", "fig3_3_min_h_robot.png",
           "fig3_4_min_h_obstacle.png", "fig3_5_goal_distance.png", "fig3_6_control_effort.png"]


NO_FIGURES = ["--set", "world.figures=false"]  # the default run below checks them; each costs ~2 s


def swarm_run(out: Path, *args: str, timeout: float = 240, figures: bool = False,
              rerun: bool = False) -> subprocess.CompletedProcess:
    """`swarm run`; `rerun`: with RERUN taken out of the environment (tests/conftest.py)."""
    return subprocess.run([*SWARM, "run", "--out", str(out), *args, *([] if figures else NO_FIGURES)],
                          capture_output=True, text=True, timeout=timeout, start_new_session=True,
                          env=env_with_rerun() if rerun else None)


def summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def framed(obj) -> bytes:
    """A hostile message with a valid checksum, so it reaches the deeper validation."""
    body = msgpack.packb(obj)
    return body + zlib.crc32(body).to_bytes(4, "little")


def no_process_left(run_id: str) -> bool:
    found = subprocess.run(["pgrep", "-f", f"--run-id {run_id}"], capture_output=True, text=True)
    return found.stdout.strip() == ""


def test_default_scenario_is_safe_and_reaches_every_goal_from_six_processes(tmp_path):
    out = tmp_path / "run"
    proc = swarm_run(out, figures=True, rerun=True)  # `swarm run`, nothing else
    assert proc.returncode == 0, proc.stderr[-3000:]
    s = summary(out)
    assert s["status"] == "completed"
    assert s["robots"] == 5
    assert s["collisions"] == 0, s["collision_events"]
    assert s["min_h_robot"] > 0 and s["min_h_obstacle"] > 0 and s["min_h_wall"] > 0
    assert s["violation_time_s"] == 0.0
    assert s["goals_reached"] == 5 and all(t is not None for t in s["time_to_goal_s"])
    assert s["rejected_messages"] == {}
    assert s["command_timeouts"] == [0] * 5
    assert {"p50", "p95", "max"} <= set(s["u_hat_error"]) and s["u_hat_error"]["samples"] > 1000
    # Six distinct OS processes, each one the world saw over Zenoh, none of them this one.
    procs = s["processes"]
    assert sorted((p["role"], p["id"] if p["id"] is not None else -1) for p in procs) == \
        [("robot", i) for i in range(5)] + [("world", -1)]
    pids = {p["pid"] for p in procs}
    assert len(pids) == 6 and os.getpid() not in pids
    assert all(p["seen_by_world"] and p["exit_code"] == 0 for p in procs)
    # The run directory: resolved scenario, columnar time series, figures.
    assert json.loads((out / "scenario.json").read_text())["name"] == "case_study"
    table = pq.read_table(out / "timeseries")
    steps = int(round(20.0 / 0.002)) + 1
    assert table.num_rows == 5 * steps
    assert {"t_s", "robot", "p_x", "p_y", "v_x", "v_y", "u_x", "u_y", "qp_status"} <= set(table.column_names)
    assert np.all(np.linalg.norm(np.stack([table["u_x"].to_numpy(), table["u_y"].to_numpy()]), axis=0) <= 2.0 + 1e-9)
    for name in FIGURES:
        assert (out / name).stat().st_size > 10_000, name
    recording = (out / "recording.rrd").read_bytes()  # and the rerun recording, from the record
    assert recording[:4] == b"RRF2" and b"world/robots" in recording and b"world/velocities" in recording
    assert "collisions" in proc.stdout and "goals_reached" in proc.stdout


def test_the_world_reports_collisions_when_pair_constraints_are_off(tmp_path):
    out = tmp_path / "run"
    proc = swarm_run(out, "crossing", "--set", "control.inter_robot=false", "--set", "duration_s=4")  # meet at ~2 s
    assert proc.returncode == 0, proc.stderr[-3000:]
    s = summary(out)
    assert s["robot_collisions"] >= 1
    assert s["min_h_robot"] < 0 and s["violation_time_s"] > 0
    assert any(e["kind"] == "robot" for e in s["collision_events"])


def test_hostile_messages_are_rejected_counted_and_never_applied(tmp_path):
    import zenoh

    out = tmp_path / "run"
    run_id = f"hostile{uuid.uuid4().hex[:6]}"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    # Security off: this is what the codec and the windows stop on their own, from a session
    # that, with security on, would get no session at all (tests/test_security_runs.py).
    proc = subprocess.Popen([*SWARM, "run", "crossing", "--out", str(out), "--run-id", run_id,
                             "--listen", endpoint, "--set", "security.mode=off", "--set", "duration_s=6",
                             *NO_FIGURES], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    nan_share = framed({"schema": SCHEMA_VERSION, "kind": "share", "id": 0, "seq": 10**9, "t": 0.0,
                               "p": [float("nan"), 5.0], "v": [0.0, 0.0], "u": [0.0, 0.0], "t_sent": 0.0})
    huge_act = framed({"schema": SCHEMA_VERSION, "kind": "act", "id": 1, "seq": 10**9, "t": 0.0, "u": [1e308, 1e308],
                       "status": "solved", "solve_us": 1.0, "nbrs": [], "leader": -1, "cell": [], "lease_s": 0.25})
    wrong_id_act = framed({"schema": SCHEMA_VERSION, "kind": "act", "id": 2, "seq": 10**9, "t": 0.0,
                           "u": [1.0, 0.0], "status": "solved", "solve_us": 1.0, "nbrs": [], "leader": -1,
                           "cell": [], "lease_s": 0.25})
    bogus_status = framed({"schema": SCHEMA_VERSION, "kind": "act", "id": 0, "seq": 10**9, "t": 0.0,
                           "u": [1.0, 0.0], "status": "bogus", "solve_us": 1.0, "nbrs": [], "leader": -1,
                           "cell": [], "lease_s": 0.25})
    wrong_id_share = framed({"schema": SCHEMA_VERSION, "kind": "share", "id": 0, "seq": 10**9, "t": 0.0,
                                    "p": [5.0, 5.0], "v": [0.0, 0.0], "u": [0.0, 0.0], "t_sent": 0.0})
    # Valid, in robot 0's name, from another session: robot 0 knows it never sent it. (Its
    # seq of 1 makes it stale for the others once robot 0 has really spoken.)
    forged_own_share = framed({"schema": SCHEMA_VERSION, "kind": "share", "id": 0, "seq": 1, "t": 0.0,
                                      "p": [5.0, 5.0], "v": [0.0, 0.0], "u": [0.0, 0.0], "t_sent": 0.0})
    huge_share = framed({"schema": SCHEMA_VERSION, "kind": "share", "id": 2, "seq": 10**9, "t": 0.0,
                                "p": [5.0, 5.0], "v": [0.0, 0.0], "u": [1e300, 0.0], "t_sent": 0.0})
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    deadline = time.monotonic() + 30
    session = None
    while session is None and time.monotonic() < deadline:
        try:
            session = zenoh.open(conf)
        except zenoh.ZError:
            time.sleep(0.2)
    assert session is not None, "could not reach the world's router"
    sent = 0
    with session:
        base = f"swarm/{run_id}"
        t_end = time.monotonic() + 8.0
        while time.monotonic() < t_end and proc.poll() is None:
            session.put(f"{base}/share/0", nan_share)           # NaN state for robot 0
            session.put(f"{base}/share/1", b"\xc1\xff garbage")  # not msgpack
            session.put(f"{base}/share/2", wrong_id_share)      # id 0 on robot 2's key
            session.put(f"{base}/act/1", huge_act)              # finite but absurd: ||u|| = 1.4e308
            session.put(f"{base}/act/0", wrong_id_act)          # id 2 on robot 0's key
            session.put(f"{base}/act/0", bogus_status)          # not a QP status
            session.put(f"{base}/share/2", huge_share)          # absurd neighbour input
            session.put(f"{base}/share/0", forged_own_share)    # robot 0's name, not robot 0
            session.put(f"{base}/act/77", huge_act)             # no such robot
            session.put(f"{base}/hello/3", b"")
            session.put(f"{base}/act/2", msgpack.packb({"schema": SCHEMA_VERSION}))  # no checksum
            sent += 1
            time.sleep(0.05)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 0, stderr[-3000:]
    assert sent > 50
    s = summary(out)
    rejected = s["rejected_messages"]
    for reason in ("act:id_mismatch", "act:input_bound", "act:bad_value", "act:checksum"):
        assert rejected.get(reason, 0) >= 1, (reason, rejected)
    # The world subscribes to each robot's actuation key (protocol/inbox.PerSender), so act/77
    # names no key it hears: such junk is never delivered, let alone decoded.
    assert "act:unknown_sender" not in rejected and "act/77" not in s["rejected_from"]
    # The absurd-but-finite command must never have been applied: inputs stay within u_max.
    table = pq.read_table(out / "timeseries")
    u = np.hypot(table["u_x"].to_numpy(), table["u_y"].to_numpy())
    assert np.all(np.isfinite(u)) and u.max() <= 2.0 + 1e-9
    assert s["collisions"] == 0 and s["status"] == "completed"
    logs = "".join((out / "logs" / f"robot-{i}.log").read_text() for i in range(3))
    for reason in ("share:not_finite", "share:checksum", "share:id_mismatch", "share:input_bound"):
        assert reason in logs, reason
    assert "share:own_id" in (out / "logs" / "robot-0.log").read_text()


def test_ctrl_c_leaves_a_consistent_run_directory(tmp_path):
    out = tmp_path / "run"
    run_id = f"sigint{uuid.uuid4().hex[:6]}"
    proc = subprocess.Popen([*SWARM, "run", "--out", str(out), "--run-id", run_id, *NO_FIGURES],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    world_log = out / "logs" / "world.log"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if world_log.exists() and "PROGRESS 3." in world_log.read_text():
            break
        time.sleep(0.2)
    else:
        proc.kill()
        pytest.fail("the run never got going")
    os.killpg(proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C does to the foreground group
    proc.communicate(timeout=90)
    assert proc.returncode == 130
    s = summary(out)
    assert s["status"] == "interrupted"
    assert 3.0 <= s["simulated_s"] < 20.0
    table = pq.read_table(out / "timeseries")
    assert table.num_rows == 5 * (round(s["simulated_s"] / 0.002) + 1)
    assert not list(out.rglob("*.tmp"))
    assert len(s["processes"]) == 6
    assert no_process_left(run_id)


def test_a_robot_that_dies_is_braked_by_the_world_and_fails_the_run(tmp_path):
    out = tmp_path / "run"
    run_id = f"kill{uuid.uuid4().hex[:6]}"
    proc = subprocess.Popen([*SWARM, "run", "crossing", "--out", str(out), "--run-id", run_id, "--set", "duration_s=5",
                             *NO_FIGURES], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    world_log = out / "logs" / "world.log"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (world_log.exists() and "PROGRESS 2." in world_log.read_text()):
        time.sleep(0.2)
    found = subprocess.run(["pgrep", "-f", f"agent --id 1 .*--run-id {run_id}"], capture_output=True, text=True)
    pid = int(found.stdout.split()[0])
    os.kill(pid, signal.SIGKILL)
    proc.communicate(timeout=120)
    assert proc.returncode == 1
    s = summary(out)
    assert s["status"] == "completed"
    assert s["command_timeouts"][1] == 1 and s["command_timeouts"][0] == 0
    robot1 = [p for p in s["processes"] if p["id"] == 1][0]
    assert robot1["exit_code"] == -signal.SIGKILL
    assert re.search(r"robot 1: no command", (out / "logs" / "world.log").read_text())


def test_a_bad_scenario_fails_fast_naming_the_key_and_value(tmp_path):
    proc = subprocess.run([*SWARM, "run", "--out", str(tmp_path / "r"), "--set", "robots.u_max=-2"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "robots.u_max: must be > 0 (got -2" in proc.stderr
    assert not (tmp_path / "r").exists()


def test_a_run_can_be_recorded_for_the_rerun_viewer(tmp_path):
    out = tmp_path / "run"
    rrd = tmp_path / "view.rrd"
    proc = swarm_run(out, "crossing", "--set", "duration_s=3.0", "--rerun", str(rrd), rerun=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    data = rrd.read_bytes()
    assert data[:4] == b"RRF2"  # rerun's file magic
    for entity in (b"world/robots", b"world/goals", b"world/workspace", b"safety/min_h_robot"):
        assert entity in data, entity
