"""`swarm run`: start the world and every robot as separate OS processes and supervise them.

The world opens the embedded router on a free loopback port; robots are started once the
port accepts connections and connect to it as clients. Each child's output goes to
`<run>/logs/<role>.log`; the world's progress lines are echoed as a progress bar. The run
ends when the world exits (robots get its stop message); stragglers are terminated. On
Ctrl-C every child gets SIGINT, the world finishes its run directory (status
"interrupted"), and the launcher exits with 130. The exit status is non-zero if any
process failed, except robots that the scenario's `[[faults.process]]` signalled (they get
SIGCONT at the end, so that a stopped one can finish).
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from hocbf_swarm.protocol import keys
from hocbf_swarm.rundirs import new_run_dir
from hocbf_swarm.scenario import Scenario
from hocbf_swarm.world.recorder import write_json_atomic

ROBOT_GRACE_S = 10.0


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def wait_for_port(port: int, proc: subprocess.Popen, timeout_s: float = 20.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                return True
        except OSError:
            time.sleep(0.05)
    return False


def loopback_port(endpoint: str) -> int:
    proto, _, address = endpoint.partition("/")
    host, _, port = address.rpartition(":")
    if proto not in ("tcp", "tls") or host not in ("127.0.0.1", "localhost") or not port.isdigit():
        raise ValueError(f"--listen must be tcp/127.0.0.1:PORT (or tls/...) for a local run. Got: {endpoint!r}")
    return int(port)


def default_run_dir(scenario: Scenario) -> Path:
    """runs/<time>-<name>, made now and no other run's (hocbf_swarm/rundirs.py)."""
    return new_run_dir(scenario.name)


class Progress:
    """Echo the world's PROGRESS lines as one updating line (or sparse lines without a TTY)."""

    def __init__(self, stream: IO[str], quiet: bool) -> None:
        self.stream, self.quiet = stream, quiet
        self.tty = stream.isatty()
        self._last_print = 0.0

    def line(self, text: str) -> None:
        if self.quiet:
            return
        if text.startswith("READY"):
            self.stream.write(f"world: {text[6:]}; clock started\n")
        elif text.startswith("PROGRESS"):
            parts = text.split()
            t, total = float(parts[1]), float(parts[2])
            width = 30
            filled = int(width * min(1.0, t / total)) if total > 0 else width
            bar = f"[{'#' * filled}{'.' * (width - filled)}] {t:6.1f}/{total:.1f} s  {' '.join(parts[3:])}"
            if self.tty:
                self.stream.write("\r" + bar)
            elif time.monotonic() - self._last_print > 5.0 or t >= total:
                self.stream.write(bar + "\n")
                self._last_print = time.monotonic()
        self.stream.flush()

    def done(self) -> None:
        if self.tty and not self.quiet:
            self.stream.write("\n")


def _follow(path: Path, progress: Progress, stop: threading.Event) -> None:
    """Echo the progress lines the world writes to its log, as `tail -f` would."""
    with open(path) as f:
        pending = ""
        while True:
            chunk = f.readline()
            if not chunk:
                if stop.is_set():
                    return
                time.sleep(0.1)
                continue
            pending += chunk
            if pending.endswith("\n"):
                progress.line(pending.strip())
                pending = ""


@dataclass(frozen=True)
class LaunchOutcome:
    run_dir: Path
    exit_code: int
    interrupted: bool  # Ctrl-C (SIGINT) reached this process during the run


def run_swarm(scenario: Scenario, out_dir: Path | None = None, quiet: bool = False,
              run_id: str | None = None, listen: str | None = None, rerun: str | None = None,
              tls: Path | None = None) -> int:
    """Launch one world and `n_robots` robot processes; return the exit status. With
    time.transport = "inproc", run them all in this process instead (hocbf_swarm/inproc.py)."""
    return launch(scenario, out_dir, quiet, run_id, listen, rerun, tls).exit_code


def launch(scenario: Scenario, out_dir: Path | None = None, quiet: bool = False,
           run_id: str | None = None, listen: str | None = None, rerun: str | None = None,
           tls: Path | None = None) -> LaunchOutcome:
    """`run_swarm`, saying where the run went and whether Ctrl-C ended it."""
    out_dir = Path(out_dir) if out_dir else default_run_dir(scenario)
    out_dir.mkdir(parents=True, exist_ok=True)
    logs = out_dir / "logs"
    logs.mkdir(exist_ok=True)
    if scenario.time.transport == "inproc":
        code = _run_inproc(scenario, out_dir, quiet, run_id, rerun)
        return LaunchOutcome(out_dir, code, code == 130)
    scenario_file = out_dir / "scenario.json"
    write_json_atomic(scenario_file, scenario.to_dict())
    run_id = keys.check_run_id(run_id) if run_id else f"r{uuid.uuid4().hex[:10]}"
    endpoint = listen or f"{'tls' if tls else 'tcp'}/127.0.0.1:{free_port()}"
    port = loopback_port(endpoint)
    world_auth, robot_auth = _security(scenario, out_dir, tls, quiet)
    python = [sys.executable, "-m", "hocbf_swarm"]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    progress = Progress(sys.stderr, quiet)
    if not quiet:
        print(f"run {run_id}: {scenario.name}, {scenario.n_robots} robots, {scenario.duration_s:g} s "
              f"-> {out_dir}", file=sys.stderr)
    # Every child writes its own log file (not a pipe of ours): if the launcher dies, the world
    # still finishes and writes its summary. Progress comes from following the world's log.
    world_log = open(logs / "world.log", "w")
    world = subprocess.Popen(
        [*python, "world", "--scenario", str(scenario_file), "--run-id", run_id, "--out", str(out_dir),
         "--mode", "router", "--listen", endpoint, *(["--rerun", rerun] if rerun else []), *world_auth],
        stdout=world_log, stderr=subprocess.STDOUT, env=env,
    )
    follow_stop = threading.Event()
    pump = threading.Thread(target=_follow, args=(logs / "world.log", progress, follow_stop), daemon=True)
    pump.start()
    robots: list[subprocess.Popen] = []
    robot_logs = []
    interrupted = False
    try:
        if not wait_for_port(port, world):
            print(f"error: the world did not open {endpoint}; see {logs / 'world.log'}", file=sys.stderr)
        else:
            per = scenario.launch.robots_per_process
            for first in range(0, scenario.n_robots, per):
                ids = list(range(first, min(first + per, scenario.n_robots)))
                name = f"robot-{ids[0]}" if len(ids) == 1 else f"robots-{ids[0]}-{ids[-1]}"
                f = open(logs / f"{name}.log", "w")
                robot_logs.append(f)
                who = ["--id", str(ids[0])] if len(ids) == 1 else ["--ids", f"{ids[0]}-{ids[-1]}"]
                # robot_auth(i) is ["--credentials", FILE, *tls]: one FILE per robot, the tls once
                parts = [robot_auth(i) for i in ids]
                auth = [arg for part in parts for arg in part[:2]] + parts[0][2:]
                proc = subprocess.Popen(
                    [*python, "agent", *who, "--scenario", str(scenario_file), "--run-id", run_id,
                     "--mode", "client", "--connect", endpoint, *auth],
                    stdout=f, stderr=subprocess.STDOUT, env=env,
                )
                robots += [proc] * len(ids)  # robots[i]: the process that hosts robot i
        limit = scenario.duration_s + scenario.world.connect_timeout_s + 120.0
        start = time.monotonic()
        while world.poll() is None:
            if time.monotonic() - start > limit:
                print("error: the world overran its time limit; stopping it", file=sys.stderr)
                world.send_signal(signal.SIGINT)
                break
            time.sleep(0.1)
    except KeyboardInterrupt:
        interrupted = True
        for proc in [world, *dict.fromkeys(robots)]:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
    finally:
        _wait(world, 60.0)
        faulted = {f.robot for f in scenario.faults.process}
        for i in faulted & set(range(len(robots))):  # a robot a fault stopped must be able to end
            if robots[i].poll() is None:
                robots[i].send_signal(signal.SIGCONT)
        for proc in dict.fromkeys(robots):  # each process once
            _wait(proc, ROBOT_GRACE_S)
        follow_stop.set()
        pump.join(timeout=5.0)
        progress.done()
        world_log.close()
        for f in robot_logs:
            f.close()
    codes = _merge_processes(out_dir, world, robots, faulted)
    if not quiet:
        print_summary(out_dir)
    warn_if_degraded(out_dir)
    # Interrupted: the launcher saw Ctrl-C, or the world did (a SIGINT to the world alone, or
    # one that reached the world before this process took its own): exit 130 either way.
    if interrupted or codes[0] == 130:
        return LaunchOutcome(out_dir, 130, interrupted)
    # A robot the scenario's [[faults.process]] signalled may end any way: that is the experiment.
    judged = [codes[0]] + [c for i, c in enumerate(codes[1:]) if i not in faulted]
    return LaunchOutcome(out_dir, 0 if all(code == 0 for code in judged) and robots else 1, False)


def _run_inproc(scenario: Scenario, out_dir: Path, quiet: bool, run_id: str | None, rerun: str | None = None) -> int:
    """The in-process transport: the world's output (progress lines, log) goes to
    logs/world.log as a world process's would, and is followed the same way; `rerun` as over
    processes (world/live.py)."""
    import contextlib
    import logging

    from hocbf_swarm.inproc import run_inproc

    logs = out_dir / "logs"
    progress = Progress(sys.stderr, quiet)
    if not quiet:
        print(f"run (in process): {scenario.name}, {scenario.n_robots} robots, {scenario.duration_s:g} s "
              f"-> {out_dir}", file=sys.stderr)
    follow_stop = threading.Event()
    root = logging.getLogger()
    with open(logs / "world.log", "w", buffering=1) as log_file:
        handler = logging.StreamHandler(log_file)
        handler.setFormatter(logging.Formatter("%(asctime)s %(name)s %(levelname)s %(message)s"))
        saved = root.handlers[:]
        root.handlers = [handler]
        pump = threading.Thread(target=_follow, args=(logs / "world.log", progress, follow_stop), daemon=True)
        pump.start()
        try:
            with contextlib.redirect_stdout(log_file):
                code = run_inproc(scenario, out_dir, run_id, rerun=rerun)
        finally:
            root.handlers = saved
            follow_stop.set()
            pump.join(timeout=5.0)
            progress.done()
    if not quiet:
        print_summary(out_dir)
    warn_if_degraded(out_dir)
    return code


def _security(scenario: Scenario, out_dir: Path, tls: Path | None, quiet: bool):
    """Per-run credentials in <run>/secrets/ (0700, files 0600), passed by path, never by
    value; with --tls, certificates too (made in the directory if it has none)."""
    from hocbf_swarm.protocol import security

    if scenario.security.mode == "off":
        print("warning: security.mode = off: any session that reaches the router can speak as any robot",
              file=sys.stderr)
        return [], lambda i: []
    paths = security.write_credentials(out_dir / "secrets", scenario.n_robots)
    tls_args: list[str] = []
    if tls is not None:
        from hocbf_swarm.protocol.certs import write_certs

        if not (Path(tls) / "ca.pem").exists():
            write_certs(Path(tls), scenario.n_robots)
        tls_args = ["--tls", str(tls)]
    return (["--credentials", str(paths["world"]), *tls_args],
            lambda i: ["--credentials", str(paths[security.identity(i)]), *tls_args])


def _wait(proc: subprocess.Popen, timeout_s: float) -> None:
    try:
        proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.terminate()
        try:
            proc.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _merge_processes(out_dir: Path, world: subprocess.Popen, robots: list[subprocess.Popen],
                     faulted: set[int] = frozenset()) -> list[int]:
    """Add every child's exit status (and the signal that ended it) to summary.json. A world
    that left no final summary (killed: the placeholder says "running") crashed: the summary
    is rebuilt from its record (`swarm summarize`)."""
    path = out_dir / "summary.json"
    try:
        summary = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        summary = {"status": "running"}
    if summary.get("status") == "running":
        from hocbf_swarm.world.summarize import rebuild_summary

        try:
            summary = rebuild_summary(out_dir, "crashed")
        except Exception as exc:  # even the record is unreadable: say so, keep the exit codes
            summary = {"status": "crashed", "rebuilt": f"failed: {type(exc).__name__}: {exc}"}
    codes = [world.returncode] + [r.returncode for r in robots]

    def entry(role: str, i: int | None, proc: subprocess.Popen) -> dict:
        out = {"role": role, "id": i, "pid": proc.pid, "exit_code": proc.returncode}
        if proc.returncode is not None and proc.returncode < 0:
            out["signal"] = signal.Signals(-proc.returncode).name
        if role == "robot" and i in faulted:
            out["process_fault"] = True  # its end does not count against the run
        return out

    processes = [entry("world", None, world)] + [entry("robot", i, r) for i, r in enumerate(robots)]
    reported = {(p.get("role"), p.get("id")): p.get("pid") for p in summary.get("processes", [])}
    for entry in processes:
        entry["seen_by_world"] = reported.get((entry["role"], entry["id"])) == entry["pid"]
    summary["processes"] = processes
    summary["launcher_pid"] = os.getpid()
    write_json_atomic(path, summary)
    return codes


SUMMARY_KEYS = ("status", "robots", "collisions", "min_h_robot", "min_h_obstacle", "min_h_wall",
                "violation_time_s", "goals_reached", "time_to_goal_s", "qp_infeasible_steps",
                "u_hat_error", "command_timeouts", "rejected_messages")


EXIT_DEGRADED = 5  # `swarm run --fail-degraded`: the run finished, but its health verdict is degraded


def exit_status(code: int, out_dir: Path, fail_degraded: bool) -> int:
    """`swarm run`'s exit status: the launcher's, or EXIT_DEGRADED for a run that finished
    cleanly with a degraded verdict when `fail_degraded` asks for it."""
    if not fail_degraded or code != 0:
        return code
    try:
        health = json.loads((Path(out_dir) / "summary.json").read_text()).get("health") or {}
    except (OSError, json.JSONDecodeError):
        return code
    return EXIT_DEGRADED if health.get("verdict") == "degraded" else code


def warn_if_degraded(out_dir: Path) -> bool:
    """One loud line on stderr (even with --quiet) if the run's health verdict is `degraded`
    (world/health.py): its numbers are not the scenario's alone. Returns whether it was."""
    try:
        health = json.loads((out_dir / "summary.json").read_text()).get("health") or {}
    except (OSError, json.JSONDecodeError):
        return False
    if health.get("verdict") != "degraded":
        return False
    print(f"DEGRADED RUN ({out_dir}): " + "; ".join(health.get("reasons", [])) +
          " -- see summary.json 'health' before trusting its numbers", file=sys.stderr)
    return True


def print_summary(out_dir: Path) -> None:
    try:
        summary = json.loads((out_dir / "summary.json").read_text())
    except (OSError, json.JSONDecodeError) as exc:
        print(f"no summary in {out_dir}: {exc}", file=sys.stderr)
        return
    print(f"summary ({out_dir / 'summary.json'}):")
    for key in SUMMARY_KEYS:
        if key in summary:
            print(f"  {key:22s} {json.dumps(summary[key])}")
    health = summary.get("health") or {}
    if health:
        print(f"  {'health':22s} {health.get('verdict')}" +
              (f" ({'; '.join(health.get('reasons', []))})" if health.get("reasons") else ""))
    procs = summary.get("processes", [])
    print(f"  {'processes':22s} {len(procs)} ({len({p['pid'] for p in procs})} distinct pids), exit codes "
          f"{[p['exit_code'] for p in procs]}")
