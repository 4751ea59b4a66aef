"""The world process: true physics, sensing, safety checks and the run directory.

Lifecycle:
1. open a session (by default the embedded router the robots connect to), declare the
   actuation and hello subscribers and the sensing publishers;
2. wait until every robot has said hello (each robot says it only after its own
   subscribers exist), so the clock starts with everyone listening;
3. run the physics in real time: every `physics_dt_s` step applies each robot's latest
   command (zero-order hold), brakes robots whose commands are older than
   `command_timeout_s`, checks safety on the true states and records them; sensing goes
   out at `sensing_rate_hz`; a progress line (`PROGRESS ...`) is printed every second;
4. at the end, on SIGINT/SIGTERM, or on an error: publish stop, flush the records, write
   `summary.json` (with `status`) and the figures. Files are written atomically, so the
   run directory is consistent whenever the process ends.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import time
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from protocol import keys
from protocol.messages import (
    Actuation, Hello, Rejected, RejectCounter, Sense, Stop, check_input_bound, decode, encode,
)
from protocol.session import QOS, open_session
from world.monitor import AssumptionMonitor, SafetyMonitor
from world.physics import brake_command, step_double_integrator
from world.recorder import STATUS_CODES, Recorder

log = logging.getLogger("world")


def write_json_atomic(path: Path, data: Any) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, default=_json_default) + "\n")
    os.replace(tmp, path)


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(type(value).__name__)


def _finite_or_none(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


class World:
    """The state of the true system and its monitors; no I/O beyond the recorder."""

    def __init__(self, scenario, run_dir: Path, view=None) -> None:
        self.s = scenario
        self.view = view  # an optional world.live.RerunView
        n, d = scenario.n_robots, scenario.dim
        self.dt = scenario.world.physics_dt_s
        self.n_steps = int(round(scenario.duration_s / self.dt))
        self.p = np.asarray(scenario.robots.start, dtype=float).copy()
        self.v = np.zeros((n, d))
        self.u_cmd = np.zeros((n, d))  # the latest command of each robot
        self.status = np.zeros(n, dtype=np.int8)
        self.last_cmd_t = np.zeros(n)  # world time of each robot's latest command
        self.last_seq = np.zeros(n, dtype=np.int64)
        self.braked = np.zeros(n, dtype=bool)
        self.step = 0
        self.monitor = SafetyMonitor.for_scenario(scenario)
        self.assumptions = AssumptionMonitor()
        self.recorder = Recorder(run_dir, n, d)
        self.commands = np.zeros(n, dtype=np.int64)
        self.qp_counts = {name: np.zeros(n, dtype=np.int64) for name in STATUS_CODES}
        self.solve_us: list[float] = []
        self.timeouts = np.zeros(n, dtype=np.int64)  # entries into the braked state
        self.stale_commands = 0

    @property
    def t(self) -> float:
        return self.step * self.dt

    def apply_command(self, msg: Actuation) -> None:
        i = msg.id
        if msg.seq <= self.last_seq[i]:
            self.stale_commands += 1
            return
        self.last_seq[i] = msg.seq
        # The assumption monitor compares u_hat_j with what j has applied right now.
        self.assumptions.observe(self.t, i, msg.nbrs, self.applied_inputs())
        self.u_cmd[i] = msg.u
        self.status[i] = STATUS_CODES[msg.status]
        self.last_cmd_t[i] = self.t
        self.commands[i] += 1
        self.qp_counts[msg.status][i] += 1
        self.solve_us.append(msg.solve_us)

    def applied_inputs(self) -> np.ndarray:
        u = self.u_cmd.copy()
        if self.braked.any():
            u[self.braked] = brake_command(self.v[self.braked], self.s.robots.u_max, self.dt)
        return u

    def advance(self) -> None:
        """One physics step: timeouts, safety check and record at t, then integrate."""
        timed_out = (self.t - self.last_cmd_t) > self.s.world.command_timeout_s
        for i in np.nonzero(timed_out & ~self.braked)[0]:
            self.timeouts[i] += 1
            log.warning("robot %d: no command for %.3f s at t=%.3f, braking", i,
                        self.t - self.last_cmd_t[i], self.t)
        self.braked = timed_out
        u = self.applied_inputs()
        safe = self.monitor.observe(self.t, self.p, u)
        min_h = (safe.min_h_robot, safe.min_h_obstacle, safe.min_h_wall)
        self.recorder.append(self.step, self.t, self.p, self.v, u, self.status, self.braked, min_h)
        if self.view is not None:
            self.view.log(self.t, self.p, min_h)
        self.p, self.v = step_double_integrator(self.p, self.v, u, self.dt)
        self.step += 1

    def summary(self, status: str, rejects: RejectCounter, processes: list[dict]) -> dict[str, Any]:
        s, m = self.s, self.monitor
        dist = np.linalg.norm(self.p - np.asarray(s.robots.goal), axis=1)
        reached = dist <= s.robots.goal_tolerance
        solve = np.asarray(self.solve_us) if self.solve_us else np.zeros(1)
        return {
            "status": status,
            "scenario": s.name,
            "robots": s.n_robots,
            "duration_s": s.duration_s,
            "simulated_s": round(self.t, 6),
            "collisions": m.collisions,
            "robot_collisions": m.robot_collisions,
            "obstacle_collisions": m.obstacle_collisions,
            "wall_collisions": m.wall_collisions,
            "min_h_robot": _finite_or_none(m.min_h_robot),
            "min_h_obstacle": _finite_or_none(m.min_h_obstacle),
            "min_h_wall": _finite_or_none(m.min_h_wall),
            "min_distance_robot_m": _finite_or_none(np.sqrt(max(m.min_h_robot + s.robots.d_safe**2, 0.0))),
            "violation_steps": m.violation_steps,
            "violation_time_s": m.violation_time_s,
            "goals_reached": int(reached.sum()),
            "time_to_goal_s": [None if np.isnan(x) else round(float(x), 4) for x in m.goal_since],
            "final_goal_distance_m": [round(float(x), 4) for x in dist],
            "qp_infeasible_steps": int(self.qp_counts["infeasible"].sum() + self.qp_counts["failed"].sum()),
            "qp_status_counts": {k: v.tolist() for k, v in self.qp_counts.items()},
            "qp_solve_us": {"p50": float(np.percentile(solve, 50)), "p99": float(np.percentile(solve, 99))},
            "commands_received": self.commands.tolist(),
            "stale_commands": self.stale_commands,
            "command_timeouts": self.timeouts.tolist(),
            "input_bound_breaches": m.input_bound_breaches,
            "control_effort": [round(float(x), 4) for x in m.effort_integral],
            "u_hat_error": self.assumptions.summary(),
            "u_hat_age_s": self.assumptions.age_summary(),
            "rejected_messages": rejects.as_dict(),
            "collision_events": m.events,
            "processes": processes,
        }


class _StopFlag:
    def __init__(self) -> None:
        self.reason: str | None = None
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._handle)

    def _handle(self, signum: int, frame: object) -> None:
        self.reason = "interrupted"


def run_world(scenario, run_id: str, run_dir: Path, conf: zenoh.Config, rerun: str | None = None) -> int:
    """Run the world for one scenario; returns the exit code (0 also when unsafe)."""
    from world.live import make_view

    stop = _StopFlag()
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    write_json_atomic(run_dir / "scenario.json", scenario.to_dict())
    world = World(scenario, run_dir, make_view(rerun, run_id, scenario))
    n, dim = scenario.n_robots, scenario.dim
    rejects = RejectCounter(log)
    processes = [{"role": "world", "id": None, "pid": os.getpid()}]
    status = "failed"
    write_json_atomic(run_dir / "summary.json", world.summary("running", rejects, processes))
    with open_session(conf, timeout_s=10.0) as session:
        act_sub = session.declare_subscriber(keys.channel_wildcard(run_id, "act"),
                                             zenoh.handlers.RingChannel(4096))
        hello_sub = session.declare_subscriber(keys.channel_wildcard(run_id, "hello"),
                                               zenoh.handlers.RingChannel(256))
        sense_pubs = [session.declare_publisher(keys.robot_key(run_id, "sense", i), **QOS["sense"])
                      for i in range(n)]
        ctl_pub = session.declare_publisher(keys.control_key(run_id), **QOS["ctl"])
        try:
            hellos = _await_robots(hello_sub, n, dim, scenario.world.connect_timeout_s, rejects, stop)
            if hellos is None:
                status = stop.reason or "robots_missing"
                return 130 if stop.reason else 4
            processes += [{"role": "robot", "id": i, "pid": hellos[i].pid, "host": hellos[i].host}
                          for i in range(n)]
            print(f"READY {n} robots connected", flush=True)
            _run_clock(world, act_sub, sense_pubs, rejects, stop)
            status = stop.reason or "completed"
            return 130 if stop.reason else 0
        except Exception:
            log.exception("world failed at t=%.3f", world.t)
            status = "failed"
            return 1
        finally:
            for _ in range(3):  # BLOCK + reliable, repeated in case a robot is reconnecting
                ctl_pub.put(encode(Stop(status)))
            _finish(world, run_dir, status, rejects, processes)


def _await_robots(hello_sub, n: int, dim: int, timeout_s: float, rejects: RejectCounter,
                  stop: _StopFlag) -> dict[int, Hello] | None:
    hellos: dict[int, Hello] = {}
    deadline = time.monotonic() + timeout_s
    while len(hellos) < n:
        if stop.reason or time.monotonic() > deadline:
            log.error("robots missing after %.1f s: %s", timeout_s, sorted(set(range(n)) - set(hellos)))
            return None
        while (sample := hello_sub.try_recv()) is not None:
            key = str(sample.key_expr)
            rid = keys.id_from_key(key)
            try:
                if rid is None or rid >= n:
                    raise Rejected("unknown_sender", key)
                msg = decode(sample.payload.to_bytes(), "hello", dim, rid)
            except Rejected as err:
                rejects.reject("hello", key, err)
                continue
            if rid not in hellos:
                log.info("robot %d connected (pid %d on %s)", rid, msg.pid, msg.host)
            hellos[rid] = msg
        time.sleep(0.01)
    return hellos


def _drain_actuation(world: World, act_sub, rejects: RejectCounter) -> None:
    n, dim = world.s.n_robots, world.s.dim
    while (sample := act_sub.try_recv()) is not None:
        key = str(sample.key_expr)
        rid = keys.id_from_key(key)
        try:
            if rid is None or rid >= n:
                raise Rejected("unknown_sender", key)
            msg = decode(sample.payload.to_bytes(), "act", dim, rid)
            check_input_bound(msg.u, world.s.robots.u_max)
        except Rejected as err:
            rejects.reject("act", key, err)
            continue
        world.apply_command(msg)


def _publish_sensing(world: World, sense_pubs) -> None:
    for i, pub in enumerate(sense_pubs):
        pub.put(encode(Sense(i, world.step, world.t, world.p[i], world.v[i])))


def _run_clock(world: World, act_sub, sense_pubs, rejects: RejectCounter, stop: _StopFlag) -> None:
    s = world.s
    sense_period = 1.0 / s.world.sensing_rate_hz
    next_sense_t = 0.0
    next_progress = 0.0
    world.last_cmd_t[:] = 0.0
    _publish_sensing(world, sense_pubs)
    next_sense_t += sense_period
    t0 = time.monotonic()
    while world.step < world.n_steps and not stop.reason:
        elapsed = time.monotonic() - t0
        target = min(world.n_steps, int(elapsed / world.dt))
        if target <= world.step:
            time.sleep(max(0.0, (world.step + 1) * world.dt - elapsed))
            continue
        while world.step < target:
            _drain_actuation(world, act_sub, rejects)
            world.advance()
        if world.t + 1e-12 >= next_sense_t:
            _publish_sensing(world, sense_pubs)
            next_sense_t = (np.floor(world.t / sense_period) + 1) * sense_period
        if elapsed >= next_progress:
            m = world.monitor
            print(f"PROGRESS {world.t:.2f} {s.duration_s:.2f} collisions={m.collisions} "
                  f"min_h_robot={m.min_h_robot:.3f} min_h_obstacle={m.min_h_obstacle:.3f}", flush=True)
            next_progress += s.world.progress_period_s
    # The final state, so the records end at t = duration.
    safe = world.monitor.observe(world.t, world.p, world.applied_inputs())
    world.recorder.append(world.step, world.t, world.p, world.v, world.applied_inputs(), world.status,
                          world.braked, (safe.min_h_robot, safe.min_h_obstacle, safe.min_h_wall))


def _finish(world: World, run_dir: Path, status: str, rejects: RejectCounter, processes: list[dict]) -> None:
    if world.view is not None:
        world.view.close()
    try:
        world.recorder.flush()
        world.recorder.write_assumptions(world.assumptions.rows)
    finally:
        summary = world.summary(status, rejects, processes)
        write_json_atomic(run_dir / "summary.json", summary)
    if world.step > 1:
        try:
            from world.figures import plot_run

            plot_run(run_dir, world.s)
        except Exception:  # figures are a convenience; the data and summary are already safe
            log.exception("could not draw the figures")
