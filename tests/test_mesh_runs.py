"""Integration: a two-router mesh (hocbf_swarm/router.py). The world connects to router A on
127.0.0.2, the robots to router B on 127.0.0.3, and B connects to A: every key crosses the
inter-router link. Lockstep gives the trajectory of the one-router run; realtime is safe and
reaches the goals."""

from __future__ import annotations

import contextlib
import json
import os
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


def wait_port(host: str, port: int, proc: subprocess.Popen, timeout_s: float = 30.0,
              prefix: list[str] | None = None) -> None:
    if prefix:  # on another host (a network namespace): ask from there
        probe = ("import socket, sys, time\n"
                 f"for _ in range({int(timeout_s / 0.05)}):\n"
                 "    try:\n"
                 f"        socket.create_connection(({host!r}, {port}), timeout=0.2).close(); sys.exit(0)\n"
                 "    except OSError:\n"
                 "        time.sleep(0.05)\n"
                 "sys.exit(1)\n")
        assert subprocess.run([*prefix, sys.executable, "-c", probe], timeout=timeout_s + 10).returncode == 0, \
            f"router on {host}:{port} did not come up"
        return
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


def mesh_run(tmp: Path, sets: list[str], auth: bool = False, hosts: tuple | None = None, tls: bool = False) -> dict:
    """With `auth`, every process has its own credentials, and each router checks whoever
    connects to it and enforces the run's ACL; the routers admit each other as routers.
    `hosts`: ((command prefix, address) of host A, the same of host B), e.g. two network
    namespaces (`two_hosts`): router A and the world on A, router B and the robots on B.
    `tls` (with `auth`): mTLS on every link, with `swarm certs --routers 2` naming both hosts."""
    tmp.mkdir(parents=True, exist_ok=True)
    scenario = tmp / "s.json"
    checked = subprocess.run([*SWARM, "check", "case_study", *sum((["--set", s] for s in sets), [])],
                             capture_output=True, text=True, check=True)
    scenario.write_text(checked.stdout)
    if hosts is None:
        (a_prefix, a_host), (b_prefix, b_host) = ([], "127.0.0.2"), ([], "127.0.0.3")
        a, b = f"tcp/{a_host}:{free_port(a_host)}", f"tcp/{b_host}:{free_port(b_host)}"
    else:  # hosts of their own: their ports are free
        (a_prefix, a_host), (b_prefix, b_host) = hosts
        a, b = f"tcp/{a_host}:7447", f"tcp/{b_host}:7447"
    if tls:
        a, b = a.replace("tcp/", "tls/"), b.replace("tcp/", "tls/")
    procs: list[subprocess.Popen] = []
    logs = tmp / "logs"
    logs.mkdir()
    n = len(json.loads(checked.stdout)["robots"]["start"])
    secrets = tmp / "secrets"
    if auth:
        subprocess.run([*SWARM, "credentials", str(secrets), "--robots", str(n), "--routers", "2"], check=True,
                       capture_output=True)
    certs = tmp / "certs"
    if tls:
        subprocess.run([*SWARM, "certs", str(certs), "--robots", str(n), "--routers", "2", "--host", a_host,
                        "--host", b_host], check=True, capture_output=True)

    def creds(name: str, router: bool = False) -> list[str]:
        if not auth:
            return []
        extra = ["--run-id", "mesh", "--robots", str(n), "--routers", "2"] if router else []
        return ["--credentials", str(secrets / f"{name}.json"), *extra, *(["--tls", str(certs)] if tls else [])]

    try:
        def start(name: str, prefix: list[str], *args: str) -> subprocess.Popen:
            proc = subprocess.Popen([*prefix, *SWARM, *args], stdout=open(logs / f"{name}.log", "w"),
                                    stderr=subprocess.STDOUT)
            procs.append(proc)
            return proc

        router_a = start("router-a", a_prefix, "router", "--listen", a, *creds("router-0", router=True))
        wait_port(a_host, int(a.rsplit(":", 1)[1]), router_a, prefix=a_prefix)
        router_b = start("router-b", b_prefix, "router", "--listen", b, "--connect", a,
                         *creds("router-1", router=True))
        wait_port(b_host, int(b.rsplit(":", 1)[1]), router_b, prefix=b_prefix)
        out = tmp / "run"
        world = start("world", a_prefix, "world", "--scenario", str(scenario), "--run-id", "mesh", "--out", str(out),
                      "--mode", "client", "--connect", a, *creds("world"))
        robots = [start(f"robot-{i}", b_prefix, "agent", "--id", str(i), "--scenario", str(scenario), "--run-id",
                        "mesh", "--mode", "client", "--connect", b, *creds(f"robot-{i}")) for i in range(n)]
        assert world.wait(timeout=240) == 0, (logs / "world.log").read_text()[-2000:]
        assert all(r.wait(timeout=60) == 0 for r in robots)
        summary = json.loads((out / "summary.json").read_text())
        if auth and hosts is None:  # while the routers are still up: no session without a password of the run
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


@pytest.mark.lockstep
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


@pytest.mark.lockstep
def test_an_authenticated_mesh_runs_the_same_trajectory_and_refuses_an_outsider(tmp_path):
    """Each router checks passwords and enforces the run's ACL for whoever connects to it; the
    routers admit each other by name (where they connect) and by Zenoh id (where they are
    connected to: usrpwd proves only the connecting side)."""
    sets = ["time.mode=lockstep", "duration_s=6", "world.figures=false"]  # security.mode = "auth"
    mesh = mesh_run(tmp_path / "mesh", sets, auth=True)
    assert mesh["status"] == "completed" and mesh["trajectory_sha256"] == PINNED["case_study_6s"]
    assert mesh["rejected_messages"] == {}
    assert mesh["_outsider_refused"] == [True, True]  # a router's name with a guessed password


NETNS_SUBNET = "10.213.7"  # host A .1, host B .2, one veth link between them


@contextlib.contextmanager
def two_hosts():
    """Two network namespaces joined by a veth pair: two hosts with their own interfaces and
    addresses, only the link between them in common. Yields ((prefix, address) of A, of B,
    a function returning the bytes A's interface has sent and received)."""
    a, b = f"swa{os.getpid()}", f"swb{os.getpid()}"
    made = subprocess.run(["ip", "netns", "add", a], capture_output=True, text=True)
    # This machine kind (and its CI) can make namespaces: a failure here is a finding, not a skip.
    assert made.returncode == 0, f"could not make a network namespace (needs CAP_SYS_ADMIN): {made.stderr.strip()}"
    try:
        for command in (f"netns add {b}", f"link add {a}v type veth peer name {b}v", f"link set {a}v netns {a}",
                        f"link set {b}v netns {b}", f"-n {a} addr add {NETNS_SUBNET}.1/24 dev {a}v",
                        f"-n {b} addr add {NETNS_SUBNET}.2/24 dev {b}v", f"-n {a} link set {a}v up",
                        f"-n {b} link set {b}v up", f"-n {a} link set lo up", f"-n {b} link set lo up"):
            subprocess.run(["ip", *command.split()], check=True, capture_output=True)

        def link_bytes() -> int:
            shown = subprocess.run(["ip", "-n", a, "-s", "-j", "link", "show", f"{a}v"], capture_output=True,
                                   text=True, check=True)
            stats = json.loads(shown.stdout)[0]["stats64"]
            return stats["rx"]["bytes"] + stats["tx"]["bytes"]

        yield (["ip", "netns", "exec", a], f"{NETNS_SUBNET}.1"), (["ip", "netns", "exec", b], f"{NETNS_SUBNET}.2"), \
            link_bytes
    finally:
        for ns in (a, b):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)


@pytest.mark.lockstep
@pytest.mark.parametrize("tls", [False, True], ids=["auth", "auth+mtls"])
def test_an_authenticated_mesh_across_two_network_namespaces_is_the_one_router_run(tmp_path, tls):
    """The routers on two hosts of their own (network namespaces, one veth link, no loopback
    in common): the world and router A on one, router B and the robots on the other, so every
    key crosses a real interface between two routers that check each other's credentials
    (and, with mTLS, each other's certificates: `swarm certs --routers 2`)."""
    sets = ["time.mode=lockstep", "duration_s=6", "world.figures=false"]
    with two_hosts() as (host_a, host_b, link_bytes):
        before = link_bytes()
        mesh = mesh_run(tmp_path / "mesh", sets, auth=True, hosts=(host_a, host_b), tls=tls)
        crossed = link_bytes() - before
    assert mesh["status"] == "completed" and mesh["trajectory_sha256"] == PINNED["case_study_6s"]
    assert mesh["rejected_messages"] == {}
    assert crossed > 100_000  # 6 s of shares, sensing and actuations went over the link
