"""Integration: a hostile session against a default (secure) run over real processes.

Lockstep makes the outcome exact: a run attacked by a session holding robot 1's
credentials must end with the trajectory hash of the same run left alone, so nothing
forged arrived or was applied. Assertions are on outcomes (hashes, counts in
summary.json, what a subscription received), not on log lines."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh
from test_pinned_trajectories import PINNED

from hocbf_swarm.protocol.messages import Actuation, Hello, Sense, Share, Stop, encode
from hocbf_swarm.protocol.security import Credentials, apply_auth, read_credentials

pytestmark = pytest.mark.integration
SWARM = [sys.executable, "-m", "hocbf_swarm"]
QUIET = ["--quiet", "--set", "world.figures=false"]  # figures are tested elsewhere; each costs ~2 s
SETS = ["--set", "time.mode=lockstep", "--set", "duration_s=8.0"]  # the pinned crossing (test_pinned_trajectories)
RUN_ID = "attacked"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def client(port: int, creds: Credentials | None) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    if creds is not None:
        apply_auth(conf, creds, RUN_ID, 3, router=False)
    return conf


def wait_for(path: Path, port: int, proc: subprocess.Popen, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and proc.poll() is None:
        if path.exists():
            try:
                with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                    return
            except OSError:
                pass
        time.sleep(0.05)
    raise AssertionError(f"the run did not come up ({path}, port {port})")


def summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


def test_a_run_attacked_with_robot_1s_credentials_is_the_run_left_alone(tmp_path):
    port = free_port()
    out = tmp_path / "attacked"
    proc = subprocess.Popen([*SWARM, "run", "crossing", "--out", str(out), *QUIET, *SETS, "--run-id", RUN_ID,
                             "--listen", f"tcp/127.0.0.1:{port}"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    wait_for(out / "secrets" / "robot-1.json", port, proc)
    for creds in (None, Credentials("robot-1", "wrong"), Credentials("mallory", "x")):
        with pytest.raises(zenoh.ZError):
            zenoh.open(client(port, creds))
    overheard: list[str] = []
    root = f"swarm/{RUN_ID}"
    v = np.zeros(2)
    with zenoh.open(client(port, read_credentials(out / "secrets" / "robot-1.json"))) as mallory:
        # What the router delivers to this session (not its own puts, which a session sees locally).
        spy = mallory.declare_subscriber(f"{root}/sense/2", lambda s: overheard.append(str(s.key_expr)),
                                         allowed_origin=zenoh.Locality.REMOTE)
        spy_all = mallory.declare_subscriber(f"{root}/act/*", lambda s: overheard.append(str(s.key_expr)),
                                             allowed_origin=zenoh.Locality.REMOTE)
        k = 0
        while proc.poll() is None:
            k += 1
            big = 10**9 + k
            # Valid-looking messages in other robots' names, and the world's: the ACL must stop them.
            mallory.put(f"{root}/share/2", encode(Share(2, big, 0.1, np.array([5.0, 5.0]), v, v, 0.1)))
            mallory.put(f"{root}/act/2", encode(Actuation(2, big, 0.1, np.array([1.9, 0.0]), "solved", 1.0, ())))
            mallory.put(f"{root}/sense/2", encode(Sense(2, 10, 0.02, np.array([0.5, 0.5]), v)))
            mallory.put(f"{root}/ctl", encode(Stop("forged")))
            mallory.put(f"{root}/hello/3", encode(Hello(3, 1, "mallory")))
            # In its own name (allowed by the ACL): a huge seq must not become robot 1's mark.
            mallory.put(f"{root}/share/1", encode(Share(1, big, 0.1, np.array([9.0, 9.0]), v, v, 0.1)))
            mallory.put(f"{root}/act/1", encode(Actuation(1, big, 0.1, np.array([0.0, 1.9]), "solved", 1.0, ())))
            time.sleep(0.02)
        spy.undeclare()
        spy_all.undeclare()
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 0, stderr[-2000:]
    a = summary(out)
    assert a["status"] == "completed" and a["simulated_s"] == pytest.approx(8.0)  # the forged Stop did nothing
    assert a["trajectory_sha256"] == PINNED["crossing"]  # nothing forged was applied: the run left alone
    assert a["robots"] == 3 and len(a["processes"]) == 4  # no phantom robot 3
    assert overheard == []  # robot 1's credentials hear neither sense/2 nor anyone's actuation
    # What the ACL let through (robot 1's own keys) was rejected by the windows, and counted.
    assert a["rejected_from"].get("act/1", 0) > 0 and a["rejected_messages"].get("act:seq_ahead", 0) > 0
    assert "act/2" not in a["rejected_from"]  # act/2 never reached the world at all
    by_robot = a["rejected_by_robots"]
    assert by_robot["0"]["reasons"].get("share:seq_ahead", 0) > 0 and by_robot["0"]["from"].get("share/1", 0) > 0
    assert by_robot["1"]["reasons"].get("share:own_id", 0) > 0  # robot 1 is not fooled by its own name
    assert all("share/2" not in r["from"] for r in by_robot.values())


def test_secrets_are_private_and_appear_in_no_record(tmp_path):
    out = tmp_path / "r"
    proc = subprocess.run([*SWARM, "run", "crossing", "--out", str(out), *QUIET, "--set", "duration_s=1.0"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    secrets = out / "secrets"
    assert secrets.stat().st_mode & 0o777 == 0o700
    passwords = []
    for f in secrets.iterdir():
        assert f.stat().st_mode & 0o777 == 0o600, f
        if f.suffix == ".json":
            passwords.append(json.loads(f.read_text())["password"])
    assert len(passwords) == 4 and all(len(p) >= 24 for p in passwords)
    for f in [out / "scenario.json", out / "summary.json", *(out / "logs").glob("*.log")]:
        text = f.read_text()
        assert not any(p in text for p in passwords), f
    assert not any(p in proc.stdout + proc.stderr for p in passwords)


def test_a_process_without_credentials_is_told_how_to_get_them(tmp_path):
    proc = subprocess.run([*SWARM, "agent", "--id", "0", "--scenario", "crossing", "--run-id", "x"],
                          capture_output=True, text=True, timeout=60, env={"PATH": "/usr/bin:/bin"})
    assert proc.returncode == 2 and "--credentials" in proc.stderr and "swarm credentials" in proc.stderr


def test_mtls_refuses_a_certificate_from_another_ca_even_with_a_valid_password(tmp_path):
    from hocbf_swarm.protocol.certs import write_certs
    from hocbf_swarm.protocol.security import apply_tls

    port = free_port()
    out = tmp_path / "tls"
    proc = subprocess.Popen([*SWARM, "run", "crossing", "--out", str(out), *QUIET, "--set", "duration_s=4.0",
                             "--run-id", RUN_ID, "--listen", f"tls/127.0.0.1:{port}", "--tls", str(tmp_path / "pki")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    wait_for(out / "secrets" / "robot-1.json", port, proc)
    write_certs(tmp_path / "other", 3)  # a CA the run does not trust, and its robot-1
    creds = read_credentials(out / "secrets" / "robot-1.json")
    for pki in (tmp_path / "other", None):
        conf = client(port, creds)
        conf.insert_json5("connect/endpoints", json.dumps([f"tls/127.0.0.1:{port}"]))
        conf.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(str(tmp_path / "pki" / "ca.pem")))
        if pki is not None:
            apply_tls(conf, pki, "robot-1", router=False)
            conf.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(str(tmp_path / "pki" / "ca.pem")))
        with pytest.raises(zenoh.ZError):
            zenoh.open(conf)
    good = client(port, creds)  # the control: the run's own robot-1 certificate is let in
    good.insert_json5("connect/endpoints", json.dumps([f"tls/127.0.0.1:{port}"]))
    apply_tls(good, tmp_path / "pki", "robot-1", router=False)
    zenoh.open(good).close()
    proc.communicate(timeout=120)
    assert proc.returncode == 0 and summary(out)["status"] == "completed"  # the run itself used mTLS throughout


ROUTER = """
import json, sys, time, zenoh
conf = zenoh.Config.from_json5(open(sys.argv[1]).read())
with zenoh.open(conf):
    while True:
        time.sleep(1)
"""


@pytest.mark.lockstep
def test_a_run_on_an_external_router_with_the_printed_config(tmp_path):
    """`swarm config router` for a router that is not the world: the world's own rules are
    then enforced too (a client like the robots), and the run must still go through."""
    creds = tmp_path / "creds"
    subprocess.run([*SWARM, "credentials", str(creds), "--robots", "3"], check=True, capture_output=True)
    port = free_port()
    printed = subprocess.run([*SWARM, "config", "router", "--run-id", "ext", "--credentials", str(creds),
                              "--robots", "3", "--listen", f"tcp/127.0.0.1:{port}"],
                             check=True, capture_output=True, text=True).stdout
    (tmp_path / "router.json5").write_text(printed)
    router = subprocess.Popen([sys.executable, "-c", ROUTER, str(tmp_path / "router.json5")],
                              start_new_session=True)
    scenario = tmp_path / "s.json"
    scenario.write_text(subprocess.run([*SWARM, "check", "crossing", "--set", "time.mode=lockstep",
                                        "--set", "duration_s=3.0"], check=True, capture_output=True,
                                       text=True).stdout)
    endpoint = f"tcp/127.0.0.1:{port}"
    try:
        world = subprocess.Popen([*SWARM, "world", "--scenario", str(scenario), "--run-id", "ext", "--out",
                                  str(tmp_path / "run"), "--mode", "client", "--connect", endpoint,
                                  "--credentials", str(creds / "world.json")], stdout=subprocess.PIPE,
                                 stderr=subprocess.STDOUT, text=True)
        robots = [subprocess.Popen([*SWARM, "agent", "--id", str(i), "--scenario", str(scenario), "--run-id", "ext",
                                    "--connect", endpoint, "--credentials", str(creds / f"robot-{i}.json")],
                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) for i in range(3)]
        out, _ = world.communicate(timeout=180)
        codes = [r.wait(timeout=60) for r in robots]
    finally:
        router.kill()
    assert world.returncode == 0, out[-2000:]
    s = summary(tmp_path / "run")
    assert s["status"] == "completed" and s["simulated_s"] == pytest.approx(3.0) and s["dead_robots"] == []
    assert codes == [0, 0, 0]
    assert sorted(s["network"]["robots_reporting"]) == [0, 1, 2]  # the stats came through the router too


def test_a_junk_flood_from_an_insider_is_rejected_and_counted_and_an_outsider_gets_no_session(tmp_path):
    """A default secure realtime run while robot 1's credentials flood junk at a rate this
    machine sustains (swarm bench flood measures higher ones), and a stranger tries too."""
    port = free_port()
    out = tmp_path / "flooded"
    run_id = "flooded"
    proc = subprocess.Popen([*SWARM, "run", "case_study", "--out", str(out), *QUIET, "--run-id", run_id,
                             "--listen", f"tcp/127.0.0.1:{port}", "--set", "duration_s=14"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    creds = out / "secrets" / "robot-1.json"
    deadline = time.monotonic() + 60
    while not creds.exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(2.0)  # the robots are up
    flood = [sys.executable, "-m", "hocbf_swarm.flood", "--connect", f"tcp/127.0.0.1:{port}", "--run-id", run_id,
             "--rate", "1000", "--seconds", "8"]
    insider = subprocess.run([*flood, "--credentials", str(creds), "--channels", "share,act,hello"],
                             capture_output=True, text=True, timeout=60)
    outsider = subprocess.run([*flood, "--seconds", "1"], capture_output=True, text=True, timeout=60)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err[-2000:]
    inside, outside = json.loads(insider.stdout.splitlines()[-1]), json.loads(outsider.stdout.splitlines()[-1])
    assert inside["session"] and inside["sent"] > 4000
    assert not outside["session"] and outside["sent"] == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "completed" and s["collisions"] == 0
    assert all(p["exit_code"] == 0 for p in s["processes"])  # nothing crashed
    # Round-robin over 15 keys, of which the ACL passes robot 1's own three: act/1 junk reaches
    # the world, share/1 junk the four other robots (hello/1 is not read once the run is on).
    # Counted, allowing for ring slots a burst overwrote before the loop drained them.
    per_key = inside["sent"] / 15
    world_rejects = sum(s["rejected_messages"].values())
    robot_rejects = sum(sum(r["reasons"].values()) for r in s["rejected_by_robots"].values())
    assert world_rejects >= 0.5 * per_key and robot_rejects >= 0.5 * 4 * per_key, (world_rejects, robot_rejects)
    # ... and only on robot 1's keys: the ACL let nothing onto anyone else's.
    assert s["rejected_from"] and all(key.endswith("/1") for key in s["rejected_from"])


def test_an_insider_declares_no_liveliness_token_but_its_own(tmp_path):
    """Realtime robots and the world count a robot dead when its liveliness token goes.
    Zenoh keeps a key alive while any token on it lives, so a second token on robot 0's key
    could not end robot 0's life early; the ACL still lets robot k declare only alive/k. An
    observer with robot 2's credentials sees the three robots' tokens, never the ones that
    robot 1's credentials declare for robot 0 and for an unknown robot 7; and nobody dies."""
    port = free_port()
    out = tmp_path / "r"
    proc = subprocess.Popen([*SWARM, "run", "crossing", "--out", str(out), *QUIET, "--set", "duration_s=5.0",
                             "--run-id", RUN_ID, "--listen", f"tcp/127.0.0.1:{port}"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    wait_for(out / "secrets" / "robot-2.json", port, proc)
    root = f"swarm/{RUN_ID}"
    seen: list[tuple[str, str]] = []
    with zenoh.open(client(port, read_credentials(out / "secrets" / "robot-1.json"))) as mallory, \
            zenoh.open(client(port, read_credentials(out / "secrets" / "robot-2.json"))) as observer:
        watch = observer.liveliness().declare_subscriber(
            f"{root}/alive/*", lambda s: seen.append((str(s.key_expr), str(s.kind))), history=True)
        time.sleep(2.0)  # the run is under way, every robot's token declared
        for _ in range(10):
            fakes = [mallory.liveliness().declare_token(f"{root}/alive/{k}") for k in (0, 7)]
            time.sleep(0.05)
            for token in fakes:
                token.undeclare()
            time.sleep(0.05)
        time.sleep(0.3)
        watch.undeclare()
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 0, stderr[-2000:]
    assert {key for key, _ in seen} == {f"{root}/alive/{k}" for k in range(3)}  # the real robots', not 7
    assert not any(key == f"{root}/alive/0" and "DELETE" in kind for key, kind in seen)
    s = summary(out)
    assert s["status"] == "completed" and s["dead_robots"] == []
    logs = "".join(p.read_text() for p in (out / "logs").glob("*.log"))
    assert "liveliness token gone" not in logs


def test_router_certificates_name_their_router_and_the_hosts_it_is_reached_by(tmp_path):
    from cryptography import x509

    from hocbf_swarm.protocol.certs import write_certs

    written = {p.name for p in write_certs(tmp_path, 2, hosts=["10.0.0.5"], n_routers=2)}
    assert {"router-0.pem", "router-0.key", "router-1.pem", "router-1.key"} <= written
    cert = x509.load_pem_x509_certificate((tmp_path / "router-1.pem").read_bytes())
    assert cert.subject.rfc4514_string() == "CN=router-1"  # what the ACL's cert_common_names match
    names = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert {"router-1", "router", "edge-router", "localhost"} <= set(names.get_values_for_type(x509.DNSName))
    assert "10.0.0.5" in {str(ip) for ip in names.get_values_for_type(x509.IPAddress)}
    robot = x509.load_pem_x509_certificate((tmp_path / "robot-0.pem").read_bytes())
    robot_names = robot.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert robot_names.get_values_for_type(x509.DNSName) == ["robot-0"]  # a robot is never a server
    assert (tmp_path / "router-0.key").stat().st_mode & 0o777 == 0o600
