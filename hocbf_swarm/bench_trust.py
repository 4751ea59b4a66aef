"""`swarm bench trust`: faults and insider attacks against realtime runs over processes, one table.

Each case starts a real run (`swarm run`, every robot its own process over Zenoh, security on
as by default), does one thing to it while it runs, and reads what the run recorded:

- `world_stop_4s`: the world SIGSTOPped for 4 s mid-run (its clock stalls, robots go on);
- `loaded_host`: swap_circle at 200 ms delay, estimator `last`, beside 2 busy processes per core;
- `forged_pid_hello`: with a kill fault of robot 1, a session holding robot 1's credentials says
  hello as robot 1 with the world's own pid;
- `robot_stop_3s`: crossing, robot 1 SIGSTOPped at 3 s and continued at 6 s;
- `insider_big_acts`: robot 1's credentials put valid actuations listing 128 neighbours at 1,000/s;
- `insider_pull` / `insider_ghost`: robot 1's credentials put valid shares of robot 1 that pull
  its neighbours toward the real robot 1, or place a ghost of it elsewhere (`--set
  network.neighbour_states=sensed` in the scenario makes a peer's word about its own state moot).

Per case: the exit code and status, goals reached, collisions, messages refused from senders
other than the attacked one (genuine by construction: 0 is the target), all refusals, and the
run's health verdict (summary.json `health`). `--cases` picks some, `--repeat` runs each again.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

SWARM = [sys.executable, "-m", "hocbf_swarm"]
TARGET_SCHEMA: int | None = None  # the schema of the code under test (`--python`), if not this one's


def use_python(python: str) -> None:
    """Run the swarms with another interpreter's hocbf_swarm (an older checkout: the "before"
    of a before/after table); forged messages are re-sealed with its schema number."""
    global SWARM, TARGET_SCHEMA
    SWARM = [python, "-m", "hocbf_swarm"]
    got = subprocess.run([python, "-c", "from hocbf_swarm.protocol.messages import SCHEMA_VERSION as v; print(v)"],
                         capture_output=True, text=True, check=True)
    TARGET_SCHEMA = int(got.stdout.strip())


def sealed(data: bytes, schema: int | None = None) -> bytes:
    """A message encoded here, with the schema number of the code under test (or `schema`)."""
    schema = schema if schema is not None else TARGET_SCHEMA
    if schema is None:
        return data
    import zlib

    import msgpack

    body = msgpack.unpackb(data[:-4])
    body["schema"] = schema
    packed = msgpack.packb(body, use_bin_type=True)
    return packed + zlib.crc32(packed).to_bytes(4, "little")


def resealed_here(data: bytes) -> bytes:
    """A message of the code under test, with this code's schema number (to decode it here)."""
    from hocbf_swarm.protocol.messages import SCHEMA_VERSION

    return data if TARGET_SCHEMA is None else sealed(data, SCHEMA_VERSION)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def progress_t(log: Path) -> float:
    lines = [line for line in log.read_text().splitlines() if line.startswith("PROGRESS")] if log.exists() else []
    return float(lines[-1].split()[1]) if lines else -1.0


def wait_progress(out: Path, t: float, proc: subprocess.Popen, timeout_s: float = 120.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and proc.poll() is None:
        if progress_t(out / "logs" / "world.log") >= t:
            return
        time.sleep(0.05)


def pid_of(pattern: str) -> int | None:
    got = subprocess.run(["pgrep", "-f", pattern], capture_output=True, text=True).stdout.split()
    return int(got[0]) if got else None


def insider(out: Path, port: int, run_id: str, n: int):
    """A Zenoh session holding robot 1's credentials."""
    import zenoh

    from hocbf_swarm.protocol.security import apply_auth, read_credentials

    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    apply_auth(conf, read_credentials(out / "secrets" / "robot-1.json"), run_id, n, router=False)
    return zenoh.open(conf)


EXTRA_SETS: list[str] = []  # --set: overrides for every case's run, after its own


class Run:
    """One `swarm run` with a listening router, started and read back."""

    def __init__(self, tmp: Path, name: str, scenario: str, sets: list[str]) -> None:
        self.port = free_port()
        self.run_id = f"trust-{name}-{os.getpid()}-{int(time.monotonic() * 1e3) % 100000}"
        self.out = tmp / self.run_id
        cmd = [*SWARM, "run", scenario, "--out", str(self.out), "--quiet", "--run-id", self.run_id,
               "--listen", f"tcp/127.0.0.1:{self.port}", "--set", "world.figures=false"]
        for s in [*sets, *EXTRA_SETS]:
            cmd += ["--set", s]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    def wait_up(self, timeout_s: float = 60.0) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and self.proc.poll() is None:
            if (self.out / "secrets" / "robot-1.json").exists():
                try:
                    with socket.create_connection(("127.0.0.1", self.port), timeout=0.2):
                        return
                except OSError:
                    pass
            time.sleep(0.05)

    def finish(self, timeout_s: float = 300.0) -> dict:
        stdout, _ = self.proc.communicate(timeout=timeout_s)
        s = json.loads((self.out / "summary.json").read_text())
        s["_exit"] = self.proc.returncode
        s["_stdout"] = stdout
        return s


def refused(s: dict, attacked: int | None) -> tuple[int, int]:
    """(refused from senders other than `attacked`, all refused), by the world and the robots."""
    total = sum(s.get("rejected_messages", {}).values())
    others = sum(n for k, n in s.get("rejected_from", {}).items() if k.rsplit("/", 1)[-1] != str(attacked))
    for r in s.get("rejected_by_robots", {}).values():
        total += sum(r.get("reasons", {}).values())
        others += sum(n for k, n in r.get("from", {}).items() if k.rsplit("/", 1)[-1] != str(attacked))
    return int(others), int(total)


def refusal_reasons(s: dict) -> dict[str, int]:
    """Every refusal by reason, the world's and the robots' together."""
    out: dict[str, int] = {}
    for reasons in [s.get("rejected_messages", {})] + [r.get("reasons", {}) for r in
                                                        s.get("rejected_by_robots", {}).values()]:
        for k, n in reasons.items():
            out[k] = out.get(k, 0) + int(n)
    return out


def row(case: str, s: dict, attacked: int | None, extra: str = "") -> dict:
    others, total = refused(s, attacked)
    if total:
        extra = (extra + " " if extra else "") + json.dumps(refusal_reasons(s))
    health = s.get("health", {})
    return {"case": case, "exit": s["_exit"], "status": s.get("status"),
            "goals": f"{s.get('goals_reached')}/{s.get('robots')}", "collisions": s.get("collisions"),
            "min_h": round(s.get("min_h_robot", float("nan")), 3), "refused_others": others, "refused_all": total,
            "slip_s": round(s.get("realtime", {}).get("clock_slip_s", 0.0) or 0.0, 2),
            "verdict": health.get("verdict", "-"), "reasons": "; ".join(health.get("reasons", [])), "note": extra}


def _stopped(tmp: Path, name: str, scenario: str, duration_s: float, pattern: str, hold_s: float,
             attacked: int | None) -> dict:
    """A run whose process matching `pattern` ({out}: the run directory) is SIGSTOPped at
    t >= 3 s for `hold_s` of wall time, then continued."""
    r = Run(tmp, name, scenario, [f"duration_s={duration_s:g}"])
    wait_progress(r.out, 3.0, r.proc)
    pid = pid_of(pattern.format(out=r.out))
    os.kill(pid, signal.SIGSTOP)
    time.sleep(hold_s)
    os.kill(pid, signal.SIGCONT)
    return row(name, r.finish(), attacked)


def case_world_stop_4s(tmp: Path) -> dict:
    return _stopped(tmp, "world_stop_4s", "case_study", 16, "swarm world .*--out {out}", 4.0, None)


def case_loaded_host(tmp: Path) -> dict:
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2 * (os.cpu_count() or 1))]
    try:
        r = Run(tmp, "loaded", "swap_circle", ["network.delay=200ms", "estimator=last"])
        s = r.finish()
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()
    return row("loaded_host", s, None)


def case_forged_pid_hello(tmp: Path) -> dict:
    from hocbf_swarm.protocol.messages import Hello, encode

    r = Run(tmp, "pid", "case_study", ["duration_s=10", 'faults.process=[{robot=1, at_s=4, action="kill"}]'])
    r.wait_up()
    world = None
    deadline = time.monotonic() + 30
    while world is None and time.monotonic() < deadline:
        world = pid_of(f"swarm world .*--out {r.out}")
        time.sleep(0.05)
    with insider(r.out, r.port, r.run_id, 5) as mallory:
        while r.proc.poll() is None and progress_t(r.out / "logs" / "world.log") < 5.0:
            mallory.put(f"swarm/{r.run_id}/hello/1", sealed(encode(Hello(1, world or 1, socket.gethostname()))))
            time.sleep(0.01)
    s = r.finish()
    fault = (s.get("process_faults") or [{}])[0]
    killed = "robot 1 killed" if s.get("dead_robots") == [1] and "skipped" not in fault else f"fault {fault}"
    return row("forged_pid_hello", s, 1, killed)


def case_robot_stop_3s(tmp: Path) -> dict:
    return _stopped(tmp, "robot_stop_3s", "crossing", 14, "swarm agent --id 1 --scenario {out}/scenario.json", 3.0, 1)


def _flood_acts(tmp: Path, name: str, make: Callable[[int, float], list[tuple[str, bytes]]], sets: list[str],
                rate_hz: float, seconds: float) -> dict:
    r = Run(tmp, name, "case_study", sets)
    r.wait_up()
    wait_progress(r.out, 1.0, r.proc)
    sent = 0
    with insider(r.out, r.port, r.run_id, 5) as mallory:
        start = time.monotonic()
        while r.proc.poll() is None and (now := time.monotonic()) - start < seconds:
            due = int(rate_hz * (now - start)) - sent
            if due <= 0:
                time.sleep(0.001)
                continue
            for _ in range(min(due, 50)):
                for key, data in make(sent, progress_t(r.out / "logs" / "world.log")):
                    mallory.put(f"swarm/{r.run_id}/{key}", sealed(data))
                sent += 1
    return row(name, r.finish(), 1, f"{sent} sent")


def case_insider_big_acts(tmp: Path) -> dict:
    from hocbf_swarm.protocol.messages import Actuation, Assumed, encode

    nbrs = tuple(Assumed(j % 5, np.zeros(2), 0.0) for j in range(128))

    def make(k: int, t: float) -> list[tuple[str, bytes]]:
        return [("act/1", encode(Actuation(1, max(1, int(t * 50)) + 1, max(t, 0.0), np.zeros(2), "solved", 1.0,
                                           nbrs)))]

    return _flood_acts(tmp, "insider_big_acts", make, ["duration_s=16"], 1000.0, 12.0)


def _lie_about_robot_1(tmp: Path, name: str, shift: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]],
                       sets: list[str]) -> dict:
    """Robot 1's credentials follow robot 1's genuine shares and put, for each, a lie with the
    next seq (so that the genuine next share is a duplicate, dropped): `shift(p, v)`."""
    import threading

    from hocbf_swarm.protocol.messages import Share, decode, encode

    r = Run(tmp, name, "case_study", ["duration_s=16", *sets])
    r.wait_up()
    latest: list[Share] = []
    lock = threading.Lock()
    sent = 0

    def on_share(sample) -> None:
        try:
            msg = decode(resealed_here(sample.payload.to_bytes()), "share", 2, 1)
        except Exception:  # its own lies come back too, re-sealed for the target schema
            return
        with lock:
            latest[:] = [msg]

    import zenoh

    with insider(r.out, r.port, r.run_id, 5) as mallory:
        sub = mallory.declare_subscriber(f"swarm/{r.run_id}/share/1", on_share, allowed_origin=zenoh.Locality.REMOTE)
        last_seq = -1
        while r.proc.poll() is None:
            with lock:
                msg = latest[0] if latest else None
            if msg is not None and msg.seq != last_seq:
                last_seq = msg.seq
                p, v = shift(np.asarray(msg.p), np.asarray(msg.v))
                lie = Share(1, msg.seq + 1, msg.t, p, v, np.asarray(msg.u), msg.t_sent)
                mallory.put(f"swarm/{r.run_id}/share/1", sealed(encode(lie)))
                sent += 1
            time.sleep(0.002)
        sub.undeclare()
    return row(name, r.finish(), 1, f"{sent} lies")


def _pull(p: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Robot 1 said to be 1 m further out from the middle than it is: the others come closer."""
    norm = float(np.linalg.norm(p)) or 1.0
    return p + p / norm, v


def _ghost(p: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Robot 1 said to be where it is not: mirrored through the middle, moving the other way."""
    return -p, -v


def case_insider_pull(tmp: Path) -> dict:
    return _lie_about_robot_1(tmp, "insider_pull", _pull, [])


def case_insider_ghost(tmp: Path) -> dict:
    return _lie_about_robot_1(tmp, "insider_ghost", _ghost, [])


def case_insider_pull_sensed(tmp: Path) -> dict:
    return _lie_about_robot_1(tmp, "insider_pull_sensed", _pull, ["network.neighbour_states=sensed"])


def case_insider_ghost_sensed(tmp: Path) -> dict:
    return _lie_about_robot_1(tmp, "insider_ghost_sensed", _ghost, ["network.neighbour_states=sensed"])


CASES: dict[str, Callable[[Path], dict]] = {
    "world_stop_4s": case_world_stop_4s, "loaded_host": case_loaded_host, "forged_pid_hello": case_forged_pid_hello,
    "robot_stop_3s": case_robot_stop_3s, "insider_big_acts": case_insider_big_acts,
    "insider_pull": case_insider_pull, "insider_ghost": case_insider_ghost,
    "insider_pull_sensed": case_insider_pull_sensed, "insider_ghost_sensed": case_insider_ghost_sensed,
}
COLUMNS = ("case", "exit", "status", "goals", "collisions", "min_h", "refused_others", "refused_all", "slip_s",
           "verdict", "reasons", "note")


def main_trust(cases: list[str] | None = None, repeat: int = 1, python: str | None = None,
               sets: list[str] | None = None) -> int:
    """Run the cases and print one JSON line each, then the table. `python`: the interpreter
    whose hocbf_swarm runs the swarms (default this one); `sets`: overrides for every run."""
    if python:
        use_python(python)
    EXTRA_SETS[:] = sets or []
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in cases or list(CASES):
            for _ in range(repeat):
                got = CASES[name](Path(tmp))
                rows.append(got)
                print(json.dumps(got), flush=True)
    print()
    print("| " + " | ".join(COLUMNS) + " |")
    print("|" + "---|" * len(COLUMNS))
    for r in rows:
        print("| " + " | ".join(str(r[k]) for k in COLUMNS) + " |")
    return 0
