"""The world process: true physics, sensing, safety checks and the run directory.

Lifecycle:
1. open a session (by default the embedded router the robots connect to), declare the
   actuation and hello subscribers and the sensing publishers;
2. wait until every robot has said hello (each robot says it only after its own
   subscribers exist), so the clock starts with everyone listening;
3. run the physics (world/clock.py), in one of two time modes:
   - realtime: every `physics_dt_s` step of the wall clock applies each robot's latest
     command (zero-order hold); sensing goes out at `sensing_rate_hz`;
   - lockstep: a virtual clock. For control step k the world sends every live robot its
     sensing (the tick, listing who answered step k-1), waits until each has answered
     (or `time.deadline_s` of wall time has passed: it is then dead and braked), and
     integrates the physics over the control period. Same scenario and seed, same
     trajectory, bit for bit (`trajectory_sha256` in the summary);
   in both, robots whose commands are older than `command_timeout_s` are braked, safety is
   checked on the true states at every physics step and everything is recorded; actuation
   passes through the world's `FaultInjector`; a progress line is printed every second;
4. at the end, on SIGINT/SIGTERM, or on an error: publish stop, flush the records, write
   `summary.json` (with `status`) and the figures. Files are written atomically, so the
   run directory is consistent whenever the process ends.
"""

from __future__ import annotations

import collections
import hashlib
import json
import logging
import os
import signal
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
import zenoh

from hocbf_swarm.protocol import keys
from hocbf_swarm.geometry.cells import promised
from hocbf_swarm.protocol.faults import WORLD, FaultInjector, network_model
from hocbf_swarm.models.fleet import Fleet
from hocbf_swarm.protocol.messages import (
    Actuation, Dims, Hello, Rejected, RejectCounter, Sense, Sensed, Stats, Stop,
    decode_from_robot, encode,
)
from hocbf_swarm.protocol.inbox import Doorbell, Inbox
from hocbf_swarm.protocol.session import QOS, inbox_capacity, open_session, qos
from hocbf_swarm.protocol.stats import LogHistogram, Running
from hocbf_swarm.world.clock import run_clock, run_lockstep
from hocbf_swarm.world.monitor import AssumptionMonitor, SafetyMonitor
from hocbf_swarm.world.process_faults import ProcessFaults
from hocbf_swarm.world.topology_monitor import TopologyMonitor
from hocbf_swarm.world.recorder import STATUS_CODES, Recorder
from hocbf_swarm.models.config import model_parameters, robot_models
from hocbf_swarm.models.rules import share_grid

log = logging.getLogger("world")
ADMISSIBLE_TOL = 1e-6  # a command may exceed its input set by this much (rounding on the way), no more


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
        self.p = scenario.starts  # robots.start, moved by robots.start_jitter
        self.v = np.zeros((n, d))
        self.models = robot_models(scenario)
        # Every robot's full state in one array, stepped by its model (models/fleet.py); the
        # centres p and their velocities v, which sensing and the monitor use, derived from it.
        self.fleet = Fleet(self.models)
        self.x = self.fleet.initial_state(self.p, np.asarray(scenario.robots.goal, float))
        self.u_cmd = np.zeros((n, self.fleet.nu_max))  # the latest command of each robot
        self.status = np.zeros(n, dtype=np.int8)
        self.last_cmd_t = np.zeros(n)  # world time of each robot's latest command
        self.last_seq = np.zeros(n, dtype=np.int64)
        self.braked = np.zeros(n, dtype=bool)
        self.step = 0
        self.monitor = SafetyMonitor.for_scenario(scenario)
        self.assumptions = AssumptionMonitor()
        extra_columns = self.fleet.extra_names + (
            tuple(f"input_{k}" for k in range(self.fleet.nu_max)) if self.fleet.records_inputs else ())
        self.recorder = Recorder(run_dir, n, d, max(1, int(round(scenario.world.record_period_s / self.dt))),
                                 extra_columns)
        self.commands = np.zeros(n, dtype=np.int64)
        self.qp_counts = {name: np.zeros(n, dtype=np.int64) for name in STATUS_CODES}
        self.solve_us = LogHistogram(1.0, 1e6)  # µs, streaming: constant memory
        self.timeouts = np.zeros(n, dtype=np.int64)  # entries into the braked state
        self.stale_commands = 0
        self.commands_too_old = np.zeros(n, dtype=np.int64)  # realtime: dropped for their age (clock.py)
        self.command_age = LogHistogram(1e-5, 1e3)  # s, realtime: arrival world time minus stamp
        self.braked_steps = 0  # robot-steps spent braked (timed out, or dead)
        self.injector = FaultInjector(network_model(scenario.network, scenario.seed), WORLD)
        self.act_delays_ms = Running()
        self.sent_sense = 0
        self.robot_stats: dict[int, Stats] = {}
        self.hash = hashlib.sha256()
        self.dead: set[int] = set()  # lockstep: missed a deadline; realtime: silent > time.deadline_s now
        self.dead_at: dict[int, float] = {}  # world time each robot was first noticed dead
        self.revived_at: dict[int, float] = {}  # realtime: a dead robot's commands came back
        self.process_faults = ProcessFaults.for_scenario(scenario)
        # realtime overload: how far the world's clock was behind the wall clock (s), physics
        # steps run more than world.clock.LATE_S late, and the time its clock slipped (max_lag_s)
        self.lag = LogHistogram(1e-5, 1e3)
        self.late_steps = 0
        self.clock_slip_s = 0.0
        self.wall_s = 0.0
        self.doorbell: Doorbell | None = None
        # lockstep: ticks at which the world waited past time.deadline_s for a live robot, and
        # robots counted dead by the deadline alone (on another host: liveness unknown)
        self.slow_waits = 0
        self.deadline_deaths = 0
        self.ctl_pub = None  # the control key's publisher (run_world sets it)
        self._outputs_step, self._outputs = -1, None  # robot models: outputs of this step (sensing)
        f = scenario.formation
        self.topology = TopologyMonitor(scenario) if f is not None and f.topology != "distributed" else None
        # Realtime: robots' liveliness tokens (agents/process.py); one seen and then gone is a
        # robot whose session closed: dead at once, not after time.deadline_s of silence.
        self._token_events: collections.deque = collections.deque(maxlen=4 * n + 16)
        self._tokens_seen: set[int] = set()
        self.gone: set[int] = set()
        self._alive_sub = None
        # Scoped shares (geometry/cells.py): each robot's share cell by seq, from its actuation
        # (raw, before faults); seq 0 is the start, which every robot knows.
        self.grid = share_grid(scenario)
        self.share_cells: list[dict[int, tuple[int, ...]]] = (
            [{0: self.grid.cell(p)} for p in self.p] if self.grid is not None else [])

    def watch_liveliness(self, session, run_id: str) -> None:
        def on_token(sample) -> None:  # Zenoh's thread
            self._token_events.append((str(sample.key_expr), sample.kind == zenoh.SampleKind.DELETE))

        self._alive_sub = session.liveliness().declare_subscriber(keys.channel_wildcard(run_id, "alive"), on_token,
                                                                  history=True)

    def take_gone(self) -> None:
        """Count dead the robots whose liveliness token went since the last call."""
        while self._token_events:
            key, dropped = self._token_events.popleft()
            j = keys.id_from_key(key)
            if j is None or j >= self.s.n_robots:
                continue
            if not dropped:
                self._tokens_seen.add(j)
                if j in self.gone:  # its session is back (a process held past its lease): commands may follow
                    self.gone.discard(j)
                    log.warning("robot %d: liveliness token back at t=%.3f", j, self.t)
            elif j in self._tokens_seen and j not in self.gone:
                self.gone.add(j)
                log.error("robot %d: liveliness token gone at t=%.3f (its session closed); counted dead", j, self.t)
                self.note_deaths([j])

    @property
    def t(self) -> float:
        return self.step * self.dt

    def dims_of(self, i: int) -> Dims:
        """What robot i's actuation carries: its model's number of inputs."""
        return Dims(self.s.dim, int(self.fleet.nu[i]), 0)

    def check_command(self, i: int, u: np.ndarray) -> None:
        """Reject a command outside robot i's input set (Rejected "input_bound"): its model's
        `admissible` (||u|| <= u_max for a double integrator, wheel-speed limits for others)."""
        if not self.fleet.admissible(i, u, ADMISSIBLE_TOL):
            raise Rejected("input_bound", f"u = {np.round(u, 4).tolist()} outside {self.models[i].name}'s input set")

    def check_leader(self, leader: int) -> None:
        """The leader an actuation reports must be -1 or a robot of the run."""
        if self.topology is not None:
            self.topology.check(leader)
        elif leader != -1:
            raise Rejected("bad_value", f"leader {leader} without a formation topology")

    def apply_commands(self, msgs: list[Actuation]) -> None:
        """Apply the commands released together, then check each one's assumptions against
        what its neighbours now apply (so the order they arrived in does not matter)."""
        applied = [m for m in sorted(msgs, key=lambda m: (m.id, m.seq)) if self._apply(m)]
        u_now = self.world_frame_inputs(self.applied_inputs())
        for msg in applied:
            self.assumptions.observe(self.t, msg.id, msg.nbrs, u_now)
        self.recorder.add_assumptions(self.assumptions.take_rows())
        if self.topology is not None:
            for msg in applied:
                self.topology.observe(self.t, msg.id, msg.leader, self.dead | self.gone)
            # Only robots that command count: a braked one (timed out) has no say any more.
            self.topology.settle(self.t, self.dead | {int(i) for i in np.nonzero(self.braked)[0]})

    def _apply(self, msg: Actuation) -> bool:
        i = msg.id
        if msg.seq <= self.last_seq[i]:
            self.stale_commands += 1
            return False
        self.last_seq[i] = msg.seq
        self.u_cmd[i] = 0.0
        self.u_cmd[i, :len(msg.u)] = msg.u
        self.status[i] = STATUS_CODES[msg.status]
        self.last_cmd_t[i] = self.t
        self.commands[i] += 1
        self.qp_counts[msg.status][i] += 1
        self.solve_us.add(msg.solve_us)
        return True

    def applied_inputs(self) -> np.ndarray:
        """The inputs held over the next step: each robot's latest command, braking (its
        model's `brake`) for the robots timed out."""
        u = self.u_cmd.copy()
        if self.braked.any():
            u[self.braked] = self.fleet.brake(self.x, self.dt)[self.braked]
        return u

    def world_frame_inputs(self, u: np.ndarray) -> np.ndarray:
        """Every robot's input as its safety output's acceleration y'' (the u_j of (3.41)
        that neighbours estimate): the input itself for a double integrator."""
        return self.fleet.output_accel(self.x, u)

    def advance(self) -> None:
        """One physics step: timeouts, safety check and record at t, then integrate."""
        timed_out = (self.t - self.last_cmd_t) > self.s.world.command_timeout_s
        for i in np.nonzero(timed_out & ~self.braked)[0]:
            self.timeouts[i] += 1
            log.warning("robot %d: no command for %.3f s at t=%.3f, braking", i,
                        self.t - self.last_cmd_t[i], self.t)
        self.braked = timed_out
        self.braked_steps += int(timed_out.sum())
        u = self.applied_inputs()
        min_h = self._check_and_record(u)
        if self.view is not None:
            self.view.log(self.t, self.p, min_h, self.fleet.extras_table(self.x) if self.fleet.extra_names else None)
        self.x = self.fleet.step(self.x, u, self.dt)
        self.p, self.v = self.fleet.centre(self.x), self.fleet.centre_velocity(self.x, u)
        self.hash.update(self.fleet.state_bytes(self.x))
        self.step += 1

    def record_final(self) -> None:
        """Check and record the state at the end (no step after it), so records end at t = duration."""
        self._check_and_record(self.applied_inputs())

    def _check_and_record(self, u: np.ndarray) -> tuple[float, float, float]:
        """Check and record the state at t: the centres, u_* as each output's y'' under u (the
        input itself for a double integrator), and where a model has them its extra state and
        its own inputs as columns. Inputs outside a robot's input set are breaches."""
        safe = self.monitor.observe(self.t, self.p, self.fleet.output_accel(self.x, u),
                                    admissible=self.fleet.admissible_all(u))
        min_h = (safe.min_h_robot, safe.min_h_obstacle, safe.min_h_wall)
        self.recorder.append(self.step, self.t, self.p, self.v, self.fleet.output_accel(self.x, u), self.status,
                             self.braked, min_h, self._record_extra(self.x, u))
        return min_h

    def _record_extra(self, x: np.ndarray, u: np.ndarray) -> np.ndarray | None:
        """The recorder's extra columns: the models' extra state (theta, s), then input_k."""
        if not self.recorder.extra_columns:
            return None
        parts = [self.fleet.extras_table(x)] + ([u] if self.fleet.records_inputs else [])
        return np.concatenate(parts, axis=1)

    def can_batch(self, m: int) -> bool:
        """True if the next m steps hold every input constant: nothing braked, nothing timing
        out, no command due for release inside the window."""
        t_end = self.t + (m - 1) * self.dt
        if self.braked.any() or self.view is not None:
            return False
        if np.any(t_end - self.last_cmd_t > self.s.world.command_timeout_s):
            return False
        due = self.injector.next_due()
        return due is None or due > t_end + 1e-12

    def advance_batch(self, m: int) -> Callable[[], None]:
        """m physics steps at once with constant inputs (see `can_batch`), each model's own
        way (models/fleet.py: the double integrator's exact ZOH solution in closed form at every
        step). The state moves on at once; the returned function checks and records the m
        steps, so that the caller can do that while the robots compute (lockstep overlaps the
        two)."""
        u = self.u_cmd.copy()
        status, braked = self.status.copy(), self.braked.copy()
        X = self.fleet.step_many(self.x, u, self.dt, m)  # (m + 1, N, nx): now, then after each step
        for k in range(1, m + 1):
            self.hash.update(self.fleet.state_bytes(X[k]))
        P = X[:m, :, :self.fleet.dim]
        V = np.stack([self.v] + [self.fleet.centre_velocity(X[k], u) for k in range(1, m)])
        U = self.fleet.output_accel(self.x, u)  # y'' under a held input, at the first state
        admissible = self.fleet.admissible_all(u)
        step0 = self.step
        ts = (step0 + np.arange(m)) * self.dt
        self.x = X[m]
        self.p, self.v = self.fleet.centre(self.x), self.fleet.centre_velocity(self.x, u)
        self.step += m

        def check_and_record() -> None:
            mins = self.monitor.observe_batch(ts, P, U, admissible=admissible)
            if not self.recorder.extra_columns:  # y'' = u for every robot: constant over the batch
                self.recorder.append_many(step0, ts, P, V, U, status, braked, mins)
                return
            for k in range(m):
                self.recorder.append(step0 + k, float(ts[k]), P[k], V[k], self.fleet.output_accel(X[k], u), status,
                                     braked, (mins[0][k], mins[1][k], mins[2][k]), self._record_extra(X[k], u))
        return check_and_record

    def note_share_cell(self, i: int, seq: int, cell: tuple[int, ...]) -> None:
        """Lockstep: where robot i's share of `seq` went (its actuation says)."""
        if self.grid is None:
            return
        if len(cell) != self.s.dim:
            raise Rejected("bad_length", f"cell {list(cell)}: shares are scoped to {self.s.dim}-d cells")
        cells = self.share_cells[i]
        cells[seq] = cell
        cells.pop(seq - 4, None)

    def promised_shares(self, k: int, alive: tuple[int, ...]) -> dict[int, tuple[int, ...]]:
        """Lockstep tick k, scoped shares: for each robot alive, the robots whose share of seq
        k it will receive and use (geometry/cells.promised)."""
        cur = np.array([self._cell_at(j, k) for j in range(self.s.n_robots)])
        prev = np.array([self._cell_at(j, k - 1) for j in range(self.s.n_robots)])
        return promised(cur, prev, self.grid.reach, list(alive))

    def _cell_at(self, j: int, seq: int) -> tuple[int, ...]:
        cells = self.share_cells[j]
        found = cells.get(seq)
        return found if found is not None else cells[max(cells)]  # a dead robot: its last

    def sense_message(self, i: int, alive: tuple[int, ...] = (), dead: tuple[int, ...] = ()) -> Sense:
        """Robot i's sensing: its own true state, and its neighbours' if the world senses them."""
        nbrs: tuple[Sensed, ...] = ()
        if self.s.network.neighbour_states == "sensed":
            dist = np.linalg.norm(self.p - self.p[i], axis=1)
            near = [int(j) for j in np.nonzero(dist <= self.s.robots.sensing_radius)[0] if j != i]
            y, y_dot = self._sensed_outputs()  # neighbours in world-frame terms: safety outputs, velocities
            nbrs = tuple(Sensed(j, y[j], y_dot[j]) for j in near)
        self.sent_sense += 1
        extra = self.fleet.extra(self.x, i)
        return Sense(i, self.step, self.t, self.p[i], self.v[i], nbrs, alive, dead, extra)

    def _sensed_outputs(self) -> tuple[np.ndarray, np.ndarray]:
        """Every robot's safety output and its velocity at this step, computed once for all
        the sensing messages of the step (not once per message)."""
        if self._outputs_step != self.step:
            self._outputs = self.fleet.output(self.x), self.fleet.output_velocity(self.x, self.applied_inputs())
            self._outputs_step = self.step
        return self._outputs

    def network_summary(self) -> dict[str, Any]:
        """Per channel: sent, what the receivers saw, and the measured loss and delay."""
        out: dict[str, Any] = {}
        sent = {"share": sum(st.sent.get("share", 0) for st in self.robot_stats.values()),
                "act": sum(st.sent.get("act", 0) for st in self.robot_stats.values()),
                "sense": self.sent_sense}
        for channel in ("share", "sense", "act"):
            if channel == "act":
                inj = self.injector.stats["act"]
                totals = {"received": inj.received, "dropped_loss": inj.dropped_loss,
                          "dropped_partition": inj.dropped_partition, "duplicated": inj.duplicated,
                          "corrupted": inj.corrupted, "released": inj.released,
                          "delay_ms_sum": self.act_delays_ms.total,
                          "delay_ms_count": self.act_delays_ms.count,
                          "delay_ms_max": self.act_delays_ms.max if self.act_delays_ms.count else 0.0}
            else:
                totals: dict[str, float] = {}
                for st in self.robot_stats.values():
                    for key, value in st.links.get(channel, {}).items():
                        totals[key] = max(totals.get(key, 0.0), value) if key == "delay_ms_max" else \
                            totals.get(key, 0.0) + value
            received = totals.get("received", 0)
            count = totals.get("delay_ms_count", 0)
            out[channel] = {
                "sent": sent[channel],
                **{k: int(v) for k, v in totals.items() if not k.startswith("delay_ms")},
                "loss_measured": round(totals.get("dropped_loss", 0) / received, 6) if received else None,
                "delay_ms_mean": round(totals["delay_ms_sum"] / count, 4) if count else None,
                "delay_ms_max": round(totals.get("delay_ms_max", 0.0), 4) if count else None,
            }
        out["robots_reporting"] = sorted(self.robot_stats)
        return out

    def controller_summary(self) -> dict[str, Any]:
        """What the robots' controllers counted, per robot (None for a robot that did not
        report): steps at which the neighbour cap left a robot within R out of the QP, the
        most robots within R and the most barrier rows in one QP, deadlock detours, control
        steps spent braking because the world was silent."""
        n = self.s.n_robots
        out: dict[str, Any] = {}
        for key in ("cap_exceeded_steps", "candidates_max", "rows_max", "detours", "braking_steps"):
            out[key] = [int(self.robot_stats[i].control.get(key, 0)) if i in self.robot_stats else None
                        for i in range(n)]
        c = self.s.control
        out["max_neighbours"] = c.max_neighbours or None
        out["barrier"], out["margin"] = c.barrier, c.margin
        return out

    def summary(self, status: str, rejects: RejectCounter, processes: list[dict]) -> dict[str, Any]:
        s, m = self.s, self.monitor
        return {
            **safety_summary(s, m, status, self.t, self.p),
            "qp_infeasible_steps": int(self.qp_counts["infeasible"].sum() + self.qp_counts["failed"].sum()),
            "qp_backup_steps": int(self.qp_counts["backup"].sum()),
            "qp_status_counts": {k: v.tolist() for k, v in self.qp_counts.items()},
            "qp_solve_us": {"p50": self.solve_us.quantile(0.5), "p99": self.solve_us.quantile(0.99)},
            "commands_received": self.commands.tolist(),
            "stale_commands": self.stale_commands,
            "commands_too_old": self.commands_too_old.tolist(),
            "braked_fraction": round(self.braked_steps / max(1, self.step * s.n_robots), 6),
            **({"command_age_s": {"p50": self.command_age.quantile(0.5), "p99": self.command_age.quantile(0.99),
                                  "max": self.command_age.max}} if self.command_age.count else {}),
            "command_timeouts": self.timeouts.tolist(),
            "controller": self.controller_summary(),
            "u_hat_error": self.assumptions.summary(),
            "u_hat_age_s": self.assumptions.age_summary(),
            "rejected_messages": rejects.as_dict(),
            "rejected_from": rejects.senders(),
            "rejected_by_robots": {str(i): {"reasons": st.rejects, "from": st.rejects_from}
                                   for i, st in sorted(self.robot_stats.items()) if st.rejects},
            "trajectory_sha256": self.hash.hexdigest(),
            "model_params": {m.name: model_parameters(m) for m in self.models},
            "wall_s": round(self.wall_s, 3),
            "speed_x": round(self.t / self.wall_s, 3) if self.wall_s > 0 else None,
            "dead_robots": sorted(self.dead),
            "dead_at_s": {str(i): round(t, 6) for i, t in sorted(self.dead_at.items())},
            "revived_at_s": {str(i): round(t, 6) for i, t in sorted(self.revived_at.items())},
            "process_faults": self.process_faults.events,
            **(self.topology.summary(self.t, self.dead) if self.topology is not None else {}),
            **({"realtime": self.realtime_summary()} if s.time.mode == "realtime" else
               {"lockstep": {"slow_waits": self.slow_waits, "deadline_deaths": self.deadline_deaths,
                             "deterministic": self.deadline_deaths == 0}}),
            "network": self.network_summary(),
            "processes": processes,
        }


    def realtime_summary(self) -> dict[str, Any]:
        """How well the world kept real time (realtime mode): its lag behind the wall clock,
        late physics steps, and the clock slip beyond world.max_lag_s."""
        return {"realtime_lag_s": {"p50": self.lag.quantile(0.5), "p99": self.lag.quantile(0.99),
                                   "max": self.lag.max if self.lag.count else None},
                "late_steps": self.late_steps, "clock_slip_s": round(self.clock_slip_s, 6),
                "max_lag_s": self.s.world.max_lag_s}

    def note_deaths(self, dead: list[int]) -> None:
        for i in dead:
            self.dead.add(i)
            self.dead_at.setdefault(i, self.t)


def safety_summary(s, m: SafetyMonitor, status: str, t: float, p: np.ndarray) -> dict[str, Any]:
    """What the safety monitor and the final positions say: the part of summary.json that
    `swarm summarize` can rebuild from the record alone (world/summarize.py)."""
    dist = np.linalg.norm(p - np.asarray(s.robots.goal), axis=1)
    return {
        "status": status,
        "scenario": s.name,
        "robots": s.n_robots,
        "duration_s": s.duration_s,
        "simulated_s": round(t, 6),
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
        "goals_reached": int((dist <= s.robots.goal_tolerance).sum()),
        "time_to_goal_s": [None if np.isnan(x) else round(float(x), 4) for x in m.goal_since],
        "final_goal_distance_m": [round(float(x), 4) for x in dist],
        "input_bound_breaches": m.input_bound_breaches,
        "control_effort": [round(float(x), 4) for x in m.effort_integral],
        "collision_events": m.events,
        "time_mode": s.time.mode,
        "models": list(s.model_names),
        "estimator": s.estimator,
        "seed": s.seed,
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
    from hocbf_swarm.world.live import make_view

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
        doorbell = Doorbell()
        capacity = inbox_capacity(n)  # bounded in bytes too: Zenoh drops messages > MAX_WIRE_BYTES
        act_sub = Inbox(session, keys.channel_wildcard(run_id, "act"), doorbell, capacity, blocking=False)
        hello_sub = Inbox(session, keys.channel_wildcard(run_id, "hello"), doorbell, capacity)
        stats_sub = Inbox(session, keys.channel_wildcard(run_id, "stats"), doorbell, capacity)
        world.doorbell = doorbell
        sense_qos = qos("sense", scenario.time.mode, scenario.network.express)
        sense_pubs = [session.declare_publisher(keys.robot_key(run_id, "sense", i), **sense_qos) for i in range(n)]
        ctl_pub = session.declare_publisher(keys.control_key(run_id), **QOS["ctl"])
        world.ctl_pub = ctl_pub
        if scenario.time.mode == "realtime":
            world.watch_liveliness(session, run_id)
        try:
            hellos = _await_robots(hello_sub, n, dim, scenario.world.connect_timeout_s, rejects, stop)
            if hellos is None:
                status = stop.reason or "robots_missing"
                return 130 if stop.reason else 4
            processes += [{"role": "robot", "id": i, "pid": hellos[i].pid, "host": hellos[i].host}
                          for i in range(n)]
            world.process_faults.pids = {i: (hellos[i].pid, hellos[i].host) for i in range(n)}
            print(f"READY {n} robots connected", flush=True)
            if scenario.time.mode == "lockstep":
                run_lockstep(world, act_sub, sense_pubs, rejects, stop)
            else:
                run_clock(world, act_sub, sense_pubs, rejects, stop)
            status = stop.reason or "completed"
            return 130 if stop.reason else 0
        except Exception:
            log.exception("world failed at t=%.3f", world.t)
            status = "failed"
            return 1
        finally:
            for _ in range(3):  # BLOCK + reliable, repeated in case a robot is reconnecting
                ctl_pub.put(encode(Stop(status)))
            _collect_stats(world, stats_sub, rejects, timeout_s=2.0 if len(processes) > 1 else 0.0)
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
            try:
                rid, msg = decode_from_robot(sample.key, sample.data, "hello", dim, n)
            except Rejected as err:
                rejects.reject("hello", sample.key, err)
                continue
            if rid not in hellos:
                log.info("robot %d connected (pid %d on %s)", rid, msg.pid, msg.host)
            hellos[rid] = msg
        time.sleep(0.01)
    return hellos


def _collect_stats(world: World, stats_sub, rejects: RejectCounter, timeout_s: float) -> None:
    """Wait briefly for every robot's link statistics after the stop."""
    n = world.s.n_robots
    deadline = time.monotonic() + timeout_s
    while True:  # at least one pass: in process (timeout 0) the stats are already there
        while (sample := stats_sub.try_recv()) is not None:
            try:
                rid, msg = decode_from_robot(sample.key, sample.data, "stats", world.s.dim, n)
                world.robot_stats[rid] = msg
            except Rejected as err:
                rejects.reject("stats", sample.key, err)
        if len(world.robot_stats) >= n - len(world.dead) or time.monotonic() >= deadline:
            return
        time.sleep(0.01)


def _finish(world: World, run_dir: Path, status: str, rejects: RejectCounter, processes: list[dict]) -> None:
    if world.view is not None:
        world.view.close()
    try:
        world.recorder.flush()
    finally:
        summary = world.summary(status, rejects, processes)
        write_json_atomic(run_dir / "summary.json", summary)
    errors = None
    if world.s.formation is not None and world.step > 1:
        from hocbf_swarm.world.formation_metrics import formation_metrics
        from hocbf_swarm.world.recorder import load_trajectories

        traj = load_trajectories(run_dir)
        every = max(1, int(round(0.01 / world.dt)))  # edges checked every 10 ms of the record
        metrics = formation_metrics(world.s, traj["t"][::every], traj["p"][::every], traj["v"][::every],
                                    dead=set(world.dead))
        errors = (traj["t"][::every], metrics.pop("_errors"), metrics.pop("_scales"))
        summary.update(metrics)
        write_json_atomic(run_dir / "summary.json", summary)
    if world.step > 1 and world.s.world.figures:
        try:
            from hocbf_swarm.world.figures import plot_formation, plot_run

            plot_run(run_dir, world.s)
            if errors is not None:
                plot_formation(run_dir, world.s, *errors)
        except Exception:  # figures are a convenience; the data and summary are already safe
            log.exception("could not draw the figures")
