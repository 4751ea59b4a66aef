"""Integration: kills at bad moments leave a record (issue: crashes, kills, overload)."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from test_pinned_trajectories import PINNED

pytestmark = pytest.mark.integration
SWARM = [sys.executable, "-m", "hocbf_swarm"]
QUIET = ["--quiet", "--set", "world.figures=false"]  # figures are tested elsewhere; each costs ~2 s


def progress_t(log: Path) -> float:
    lines = [line for line in log.read_text().splitlines() if line.startswith("PROGRESS")] if log.exists() else []
    return float(lines[-1].split()[1]) if lines else -1.0


def wait_for_progress(log: Path, t: float, proc: subprocess.Popen, timeout_s: float = 120.0) -> float:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and proc.poll() is None:
        if progress_t(log) >= t:
            return progress_t(log)
        time.sleep(0.1)
    raise AssertionError(f"the run never reached t = {t}")


def zenoh_session(conf):
    import zenoh

    return zenoh.open(conf)


def pid_of(pattern: str) -> int:
    found = subprocess.run(["pgrep", "-f", pattern], capture_output=True, text=True)
    return int(found.stdout.split()[0])


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return Path(f"/proc/{pid}").exists() and "zombie" not in Path(f"/proc/{pid}/status").read_text()


@pytest.mark.lockstep
def test_a_world_killed_mid_run_leaves_a_record_summarized_as_crashed(tmp_path):
    out = tmp_path / "r"
    # 60 s, far beyond the kill: lockstep runs several times faster than real time and the
    # progress line comes once a wall-clock second, so with 12 s the kill could land after the end.
    proc = subprocess.Popen([*SWARM, "run", "crossing", "--out", str(out), *QUIET, "--set", "time.mode=lockstep",
                             "--set", "duration_s=60.0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    t_kill = wait_for_progress(out / "logs" / "world.log", 4.0, proc)
    os.kill(pid_of(f"swarm world .*--out {out}"), signal.SIGKILL)
    killed_at = time.monotonic()
    proc.communicate(timeout=120)
    assert proc.returncode == 1
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "crashed" and "rebuilt from" in s["rebuilt"]
    assert t_kill - 1.0 <= s["simulated_s"] < 60.0  # at most the last record period is lost
    assert pq.read_table(out / "timeseries").column("t_s").to_numpy().max() == pytest.approx(s["simulated_s"])
    world = [p for p in s["processes"] if p["role"] == "world"][0]
    assert world["exit_code"] == -signal.SIGKILL and world["signal"] == "SIGKILL"
    robots = [p for p in s["processes"] if p["role"] == "robot"]
    assert [p["exit_code"] for p in robots] == [3, 3, 3]  # "the world has vanished", documented
    assert not any(alive(p["pid"]) for p in robots)
    assert time.monotonic() - killed_at < 30.0


@pytest.mark.lockstep
def test_summarize_rebuilds_the_safety_figures_of_a_finished_run(tmp_path):
    out = tmp_path / "r"
    proc = subprocess.run([*SWARM, "run", "crossing", "--out", str(out), *QUIET, "--set", "time.mode=lockstep",
                           "--set", "duration_s=5.0"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    live = json.loads((out / "summary.json").read_text())
    (out / "summary.json").rename(out / "summary.live.json")
    rebuilt = subprocess.run([*SWARM, "summarize", str(out), "--status", "completed"], capture_output=True,
                             text=True, timeout=60)
    assert rebuilt.returncode == 0, rebuilt.stderr[-2000:]
    again = json.loads((out / "summary.json").read_text())
    for key in ("collisions", "robot_collisions", "goals_reached", "violation_steps", "time_to_goal_s"):
        assert again[key] == live[key], key
    assert again["min_h_robot"] == pytest.approx(live["min_h_robot"], abs=1e-9)
    assert again["simulated_s"] == pytest.approx(live["simulated_s"])
    assert again["u_hat_error"]["samples"] == live["u_hat_error"]["samples"]


def test_a_killed_launcher_leaves_the_run_to_finish_and_no_process_behind(tmp_path):
    out = tmp_path / "r"
    proc = subprocess.Popen([*SWARM, "run", "crossing", "--out", str(out), *QUIET, "--set", "duration_s=6.0"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wait_for_progress(out / "logs" / "world.log", 2.0, proc)
    proc.kill()  # kill -9 the launcher: its children are not told
    proc.wait()
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        try:
            s = json.loads((out / "summary.json").read_text())
            if s["status"] != "running":
                break
        except (OSError, json.JSONDecodeError):
            pass
        time.sleep(0.2)
    assert s["status"] == "completed" and s["simulated_s"] == pytest.approx(6.0)
    assert "PROGRESS 6.00" in (out / "logs" / "world.log").read_text()  # its log did not stop with the pipe
    pids = [p["pid"] for p in s["processes"]]
    deadline = time.monotonic() + 15
    while time.monotonic() < deadline and any(alive(p) for p in pids):
        time.sleep(0.2)
    assert not any(alive(p) for p in pids)


def run_summary(out: Path, *sets: str, scenario: str = "case_study", timeout_s: float = 180.0) -> tuple[int, dict]:
    args = [x for item in sets for x in ("--set", item)]
    proc = subprocess.run([*SWARM, "run", scenario, "--out", str(out), *QUIET, *args], capture_output=True,
                          text=True, timeout=timeout_s)
    return proc.returncode, json.loads((out / "summary.json").read_text())


@pytest.mark.lockstep
def test_a_process_fault_kills_a_robot_at_the_same_virtual_instant_every_time(tmp_path):
    """Over real processes the fault is a real SIGKILL; in process the robot just stops. The two
    runs have one trajectory (and the in-process one is deterministic): the kill lands on the
    same virtual instant every time. (tests/test_inproc.py's cells cover the other faults.)"""
    kill = 'faults.process=[{robot=2, at_s=5, action="kill"}]'
    runs = [run_summary(tmp_path / transport, "time.mode=lockstep", "duration_s=8", kill,
                        f"time.transport={transport}") for transport in ("zenoh", "inproc")]
    for code, s in runs:
        assert code == 0  # the robot's death is the experiment, not a failure of the run
        assert s["status"] == "completed" and s["dead_robots"] == [2]
        assert s["dead_at_s"] == {"2": 5.0}  # it missed the tick of t = 5 s exactly
        assert s["process_faults"] == [{"robot": 2, "action": "kill", "at_s": 5.0, "t_s": 5.0}]
        robot2 = [p for p in s["processes"] if p["role"] == "robot" and p["id"] == 2][0]
        assert robot2["process_fault"] is True
        others = [p["exit_code"] for p in s["processes"] if p["role"] == "robot" and p["id"] != 2]
        assert others == [0, 0, 0, 0]
    robot2 = [p for p in runs[0][1]["processes"] if p["role"] == "robot" and p["id"] == 2][0]
    assert robot2["signal"] == "SIGKILL" and len({p["pid"] for p in runs[0][1]["processes"]}) == 6
    assert runs[0][1]["trajectory_sha256"] == runs[1][1]["trajectory_sha256"]


def test_a_stalled_world_slips_its_clock_the_robots_brake_meanwhile_and_nothing_genuine_is_refused(tmp_path):
    out = tmp_path / "r"
    proc = subprocess.Popen([*SWARM, "run", "case_study", "--out", str(out), *QUIET, "--set", "duration_s=10"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wait_for_progress(out / "logs" / "world.log", 3.0, proc)
    world = pid_of(f"swarm world .*--out {out}")
    # The world stalls for longer than the seq windows' 3 s of slack: no physics, no sensing,
    # while the robots go on counting control periods. Windows measured in world time once
    # refused every later command and share (seq_ahead) and counted every robot dead.
    os.kill(world, signal.SIGSTOP)
    time.sleep(4.0)
    os.kill(world, signal.SIGCONT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err[-2000:]
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "completed"
    rt = s["realtime"]
    assert rt["realtime_lag_s"]["max"] >= 3.9 and rt["clock_slip_s"] >= 3.8  # slowed, said so
    assert all(n >= 10 for n in s["controller"]["braking_steps"])  # >= 1.25 s at 50 Hz: braked, not stale QPs
    assert all(p["exit_code"] == 0 for p in s["processes"])  # the world finished: nobody says "vanished"
    assert s["collisions"] == 0
    assert s["rejected_messages"] == {} and s["rejected_by_robots"] == {}  # nothing genuine refused
    assert s["dead_robots"] == [] and min(s["commands_received"]) > 0.8 * 50 * 10  # all commanding again
    health = s["health"]
    assert health["verdict"] == "degraded" and any("slipped" in r for r in health["reasons"])
    assert health["stats_missing"] == [] and sorted(s["network"]["robots_reporting"]) == [0, 1, 2, 3, 4]


def test_an_overloaded_host_is_reported_and_parked_robots_stay_parked(tmp_path):
    import numpy as np

    from hocbf_swarm.scenario import load
    from hocbf_swarm.world.recorder import load_trajectories

    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2 * (os.cpu_count() or 1))]
    try:
        code, s = run_summary(tmp_path / "r", "duration_s=15")  # at their goals by ~12 s, unloaded
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()
    assert code == 0 and s["status"] == "completed"
    lag = s["realtime"]["realtime_lag_s"]
    assert lag["max"] is not None and lag["max"] > 0 and lag["p99"] <= lag["max"]
    scenario = load(tmp_path / "r" / "scenario.json")
    traj = load_trajectories(tmp_path / "r")
    tolerance = scenario.robots.goal_tolerance
    reached = [(i, t) for i, t in enumerate(s["time_to_goal_s"]) if t is not None]
    assert len(reached) >= 4
    for i, t_goal in reached:  # once within the tolerance, no fallback pushes it back out
        d = np.linalg.norm(traj["p"][traj["t"] >= t_goal, i] - np.asarray(scenario.robots.goal[i]), axis=1)
        assert d.max() <= tolerance + 0.02, (i, float(d.max()))


def test_a_realtime_robot_killed_is_noticed_dead_by_its_liveliness_token_and_the_run_goes_on(tmp_path):
    """...and a session holding robot 1's credentials, saying hello as robot 1 with the world's
    own pid all along, changes nothing: the kill hits robot 1's real process (a forged pid once
    made the world SIGKILL itself)."""
    from test_security_runs import client, free_port, wait_for

    from hocbf_swarm.protocol.messages import Hello, encode
    from hocbf_swarm.protocol.security import read_credentials

    out, port = tmp_path / "r", free_port()
    proc = subprocess.Popen([*SWARM, "run", "case_study", "--out", str(out), *QUIET, "--run-id", "forged",
                             "--listen", f"tcp/127.0.0.1:{port}", "--set", "duration_s=9",
                             "--set", 'faults.process=[{robot=1, at_s=3, action="kill"}]'],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wait_for(out / "secrets" / "robot-1.json", port, proc)
    with zenoh_session(client(port, read_credentials(out / "secrets" / "robot-1.json"))) as mallory:
        while proc.poll() is None and progress_t(out / "logs" / "world.log") < 3.5:
            world = subprocess.run(["pgrep", "-f", f"swarm world .*--out {out}"], capture_output=True, text=True)
            for pid in world.stdout.split():
                mallory.put("swarm/forged/hello/1", encode(Hello(1, int(pid), socket.gethostname())))
            time.sleep(0.02)
    _, err = proc.communicate(timeout=120)
    code, s = proc.returncode, json.loads((out / "summary.json").read_text())
    assert code == 0 and s["status"] == "completed", err[-2000:]
    assert s["rejected_messages"].get("hello:bad_value", 0) > 0  # the forged hellos, refused and counted
    world_pid = next(p["pid"] for p in s["processes"] if p["role"] == "world")
    assert next(p["exit_code"] for p in s["processes"] if p["role"] == "world") == 0  # alive to the end
    # Its session closes with the process: the token goes at once, not after time.deadline_s
    # (2 s) of silent commands, which remains the rule for a robot whose session stays up.
    assert s["dead_robots"] == [1] and 3.0 <= s["dead_at_s"]["1"] <= 3.5
    assert s["process_faults"][0]["robot"] == 1 and 3.0 <= s["process_faults"][0]["t_s"] < 3.1
    assert s["command_timeouts"][1] == 1  # braked once, never revived
    assert s["revived_at_s"] == {}
    assert [p["exit_code"] for p in s["processes"] if p["role"] == "robot" and p["id"] != 1] == [0, 0, 0, 0]
    robot_1 = next(p for p in s["processes"] if p["role"] == "robot" and p["id"] == 1)
    assert robot_1["signal"] == "SIGKILL" and robot_1["pid"] != world_pid  # the real robot 1 was hit


@pytest.mark.lockstep
def test_a_lockstep_robot_that_is_slow_not_dead_is_waited_for_and_the_trajectory_is_the_same(tmp_path):
    """Determinism that does not depend on the host's load (issue 12, item 4): a robot held
    far past time.deadline_s (here SIGSTOP for 4 s from outside the run, as an overloaded host
    would) is alive, so the world waits for it instead of counting it dead, the others wait
    too (the world's Waiting heartbeats tell them it has not vanished), and the trajectory is
    bit for bit the one of an undisturbed run."""
    # 8 s: the pinned crossing (tests/test_pinned_trajectories.py), the undisturbed run
    sets = ["--set", "time.mode=lockstep", "--set", "duration_s=8", "--set", "time.deadline_s=1s",
            "--set", "world.progress_period_s=0.1"]
    out = tmp_path / "held"
    proc = subprocess.Popen([*SWARM, "run", "crossing", "--out", str(out), *QUIET, *sets],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wait_for_progress(out / "logs" / "world.log", 3.0, proc)
    robot = pid_of(f"swarm agent --id 1 --scenario {out}/")
    os.kill(robot, signal.SIGSTOP)
    time.sleep(4.0)
    os.kill(robot, signal.SIGCONT)
    proc.communicate(timeout=120)
    assert proc.returncode == 0
    held = json.loads((out / "summary.json").read_text())
    assert held["status"] == "completed" and held["dead_robots"] == []
    assert held["lockstep"]["slow_waits"] >= 1 and held["lockstep"]["deterministic"] is True
    assert [p["exit_code"] for p in held["processes"]] == [0, 0, 0, 0]
    assert held["trajectory_sha256"] == PINNED["crossing"]
    assert held["wall_s"] >= 4.0  # it did wait (undisturbed, this run takes about 2 s of wall time)
