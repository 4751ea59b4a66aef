"""Integration: a two-router mesh (hocbf_swarm/router.py). The world connects to router A on
127.0.0.2, the robots to router B on 127.0.0.3, and B connects to A: every key crosses the
inter-router link. Lockstep gives the trajectory of the one-router run; realtime is safe and
reaches the goals."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_pinned_trajectories import PINNED

pytestmark = pytest.mark.integration
SWARM = [sys.executable, "-m", "hocbf_swarm"]


def free_port(host: str) -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def wait_port(host: str, port: int, proc: subprocess.Popen, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            with socket.create_connection((host, port), timeout=0.2):
                return
        except OSError:
            time.sleep(0.05)
    raise AssertionError(f"router on {host}:{port} did not come up")


def _refused(endpoint: str) -> bool:
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("transport/auth/usrpwd/user", '"router-1"')
    conf.insert_json5("transport/auth/usrpwd/password", '"guessed"')
    try:
        zenoh.open(conf).close()
    except zenoh.ZError:
        return True
    return False


def mesh_run(tmp: Path, sets: list[str], auth: bool = False) -> dict:
    """With `auth`, every process has its own credentials, and each router checks whoever
    connects to it and enforces the run's ACL; the routers admit each other as routers."""
    tmp.mkdir(parents=True, exist_ok=True)
    scenario = tmp / "s.json"
    checked = subprocess.run([*SWARM, "check", "case_study", *sum((["--set", s] for s in sets), [])],
                             capture_output=True, text=True, check=True)
    scenario.write_text(checked.stdout)
    a_host, b_host = "127.0.0.2", "127.0.0.3"
    a = f"tcp/{a_host}:{free_port(a_host)}"
    b = f"tcp/{b_host}:{free_port(b_host)}"
    procs: list[subprocess.Popen] = []
    logs = tmp / "logs"
    logs.mkdir()
    n = len(json.loads(checked.stdout)["robots"]["start"])
    secrets = tmp / "secrets"
    if auth:
        subprocess.run([*SWARM, "credentials", str(secrets), "--robots", str(n), "--routers", "2"], check=True,
                       capture_output=True)

    def creds(name: str, router: bool = False) -> list[str]:
        if not auth:
            return []
        extra = ["--run-id", "mesh", "--robots", str(n), "--routers", "2"] if router else []
        return ["--credentials", str(secrets / f"{name}.json"), *extra]

    try:
        def start(name: str, *args: str) -> subprocess.Popen:
            proc = subprocess.Popen([*SWARM, *args], stdout=open(logs / f"{name}.log", "w"), stderr=subprocess.STDOUT)
            procs.append(proc)
            return proc

        router_a = start("router-a", "router", "--listen", a, *creds("router-0", router=True))
        wait_port(a_host, int(a.rsplit(":", 1)[1]), router_a)
        router_b = start("router-b", "router", "--listen", b, "--connect", a, *creds("router-1", router=True))
        wait_port(b_host, int(b.rsplit(":", 1)[1]), router_b)
        out = tmp / "run"
        world = start("world", "world", "--scenario", str(scenario), "--run-id", "mesh", "--out", str(out),
                      "--mode", "client", "--connect", a, *creds("world"))
        robots = [start(f"robot-{i}", "agent", "--id", str(i), "--scenario", str(scenario), "--run-id", "mesh",
                        "--mode", "client", "--connect", b, *creds(f"robot-{i}")) for i in range(n)]
        assert world.wait(timeout=240) == 0, (logs / "world.log").read_text()[-2000:]
        assert all(r.wait(timeout=60) == 0 for r in robots)
        summary = json.loads((out / "summary.json").read_text())
        if auth:  # while the routers are still up: no session without a password of the run
            summary["_outsider_refused"] = [_refused(endpoint) for endpoint in (a, b)]
        return summary
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.terminate()
        for proc in procs:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()


def test_a_lockstep_run_across_two_routers_is_the_one_router_run(tmp_path):
    # The one-router run (and the in-process one) of this scenario is pinned:
    # tests/test_pinned_trajectories.py, over one router in tests/test_hosting_runs.py.
    sets = ["security.mode=off", "time.mode=lockstep", "duration_s=6", "world.figures=false"]
    mesh = mesh_run(tmp_path / "mesh", sets)
    assert mesh["status"] == "completed" and mesh["trajectory_sha256"] == PINNED["case_study_6s"]


def test_a_realtime_run_across_two_routers_is_safe_and_reaches_its_goals(tmp_path):
    s = mesh_run(tmp_path, ["security.mode=off", "duration_s=14", "world.figures=false"])
    assert s["status"] == "completed" and s["collisions"] == 0
    assert s["goals_reached"] == s["robots"]
    assert sum(s["command_timeouts"]) == 0 and sum(s["commands_too_old"]) == 0


def test_an_authenticated_mesh_runs_the_same_trajectory_and_refuses_an_outsider(tmp_path):
    """Each router checks passwords and enforces the run's ACL for whoever connects to it; the
    routers admit each other by name (where they connect) and by Zenoh id (where they are
    connected to: usrpwd proves only the connecting side)."""
    sets = ["time.mode=lockstep", "duration_s=6", "world.figures=false"]  # security.mode = "auth"
    mesh = mesh_run(tmp_path / "mesh", sets, auth=True)
    assert mesh["status"] == "completed" and mesh["trajectory_sha256"] == PINNED["case_study_6s"]
    assert mesh["rejected_messages"] == {}
    assert mesh["_outsider_refused"] == [True, True]  # a router's name with a guessed password
