"""Integration: kills at bad moments leave a record (issue: crashes, kills, overload)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

pytestmark = pytest.mark.integration
SWARM = [sys.executable, "-m", "swarm"]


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


def pid_of(pattern: str) -> int:
    found = subprocess.run(["pgrep", "-f", pattern], capture_output=True, text=True)
    return int(found.stdout.split()[0])


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return Path(f"/proc/{pid}").exists() and "zombie" not in Path(f"/proc/{pid}/status").read_text()


def test_a_world_killed_mid_run_leaves_a_record_summarized_as_crashed(tmp_path):
    out = tmp_path / "r"
    proc = subprocess.Popen([*SWARM, "run", "crossing", "--out", str(out), "--quiet", "--set", "time.mode=lockstep",
                             "--set", "duration_s=12.0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    t_kill = wait_for_progress(out / "logs" / "world.log", 4.0, proc)
    os.kill(pid_of(f"swarm world .*--out {out}"), signal.SIGKILL)
    killed_at = time.monotonic()
    proc.communicate(timeout=120)
    assert proc.returncode == 1
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "crashed" and "rebuilt from" in s["rebuilt"]
    assert t_kill - 1.0 <= s["simulated_s"] < 12.0  # at most the last record period is lost
    assert pq.read_table(out / "timeseries").column("t_s").to_numpy().max() == pytest.approx(s["simulated_s"])
    world = [p for p in s["processes"] if p["role"] == "world"][0]
    assert world["exit_code"] == -signal.SIGKILL and world["signal"] == "SIGKILL"
    robots = [p for p in s["processes"] if p["role"] == "robot"]
    assert [p["exit_code"] for p in robots] == [3, 3, 3]  # "the world has vanished", documented
    assert not any(alive(p["pid"]) for p in robots)
    assert time.monotonic() - killed_at < 30.0


def test_summarize_rebuilds_the_safety_figures_of_a_finished_run(tmp_path):
    out = tmp_path / "r"
    proc = subprocess.run([*SWARM, "run", "crossing", "--out", str(out), "--quiet", "--set", "time.mode=lockstep",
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
    proc = subprocess.Popen([*SWARM, "run", "crossing", "--out", str(out), "--quiet", "--set", "duration_s=6.0"],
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
