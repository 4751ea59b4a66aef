"""The world: the true state of every robot, its physics, the safety and assumption monitors,
and the record; no I/O beyond the recorder, no waiting (world/clock.py runs it in time,
world/process.py over Zenoh, hocbf_swarm/inproc.py in process).

Every robot's full state lives in one array `x`, stepped by its model (models/fleet.py: the
double integrator's exact zero-order-hold step, the planar models' own); the centres `p` and
their velocities `v`, which sensing and the monitors use, are derived from it. Commands are
applied in world time with zero-order hold, each within its lease: until `lease_s` (at most
the scenario's `command_lease_s`) after its stamp, and at most `world.command_timeout_s` after
it arrived; a robot without a command in lease is braked (its model's `brake`), and that is
logged and counted. The stamp counted is never later than the arrival, so a robot cannot
stretch its lease by stamping ahead.
Safety is checked on the true states at every physics step; the trajectory hash takes in
every state the world integrated (`trajectory_sha256`).
"""

from __future__ import annotations

import collections
import hashlib
import logging
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from hocbf_swarm.geometry.cells import promised
from hocbf_swarm.models.config import robot_models
from hocbf_swarm.models.fleet import Fleet
from hocbf_swarm.models.rules import share_grid
from hocbf_swarm.protocol import keys
from hocbf_swarm.protocol.faults import WORLD, FaultInjector, network_model
from hocbf_swarm.protocol.inbox import Doorbell
from hocbf_swarm.protocol.messages import (
    Actuation,
    Dims,
    RejectCounter,
    Rejected,
    Reports,
    Sense,
    Sensed,
    Stats,
)
from hocbf_swarm.protocol.stats import LogHistogram, Tally
from hocbf_swarm.spec import Scenario
from hocbf_swarm.world.monitor import AssumptionMonitor, SafetyMonitor
from hocbf_swarm.world.process_faults import ProcessFaults
from hocbf_swarm.world.recorder import STATUS_CODES, Recorder
from hocbf_swarm.world.summary import run_summary
from hocbf_swarm.world.topology_monitor import TopologyMonitor

log = logging.getLogger("world")
ADMISSIBLE_TOL = 1e-6  # a command may exceed its input set by this much (rounding on the way), no more
CELL_TOLERANCE = 2  # cells (Chebyshev) a robot's share cell may lie from its true cell (note_share_cell)


class World:
    """The state of the true system and its monitors; no I/O beyond the recorder."""

    def __init__(self, scenario: Scenario, run_dir: Path, view=None) -> None:
        self.s = scenario
        self.view = view  # an optional world.live.RerunView
        n, d = scenario.n_robots, scenario.dim
        self.dt = scenario.world.physics_dt_s
        self.n_steps = scenario.n_steps
        self.p = scenario.starts  # robots.start, moved by robots.start_jitter
        self.v = np.zeros((n, d))
        self.models = robot_models(scenario)
        # what an actuation may say of neighbour j's input: its model's bound (check_actuation)
        self._accel_bounds_sq = np.array([(m.accel_bound * (1.0 + 1e-6)) ** 2 for m in self.models])
        self.max_report_age_s = scenario.duration_s + 60.0  # and its age's magnitude: within the run's length
        # Every robot's full state in one array, stepped by its model (models/fleet.py); the
        # centres p and their velocities v, which sensing and the monitor use, derived from it.
        self.fleet = Fleet(self.models)
        self.x = self.fleet.initial_state(self.p, np.asarray(scenario.robots.goal, float))
        self._dims = [Dims(d, int(nu), 0, n - 1) for nu in self.fleet.nu]  # dims_of, every actuation
        self.u_cmd = np.zeros((n, self.fleet.nu_max))  # the latest command of each robot
        self.status = np.zeros(n, dtype=np.int8)
        self.last_cmd_t = np.zeros(n)  # world time of each robot's latest command
        # its lease: from its stamp (never after its arrival), for its lease_s (at most the scenario's)
        self.lease_cap_s = scenario.command_lease_s
        self.lease_from = np.zeros(n)
        self.lease_len = np.full(n, self.lease_cap_s)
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
        self.braked_steps_by_robot = np.zeros(n, dtype=np.int64)
        self.injector = FaultInjector(network_model(scenario.network, scenario.seed), WORLD)
        self.act_delays_ms = Tally()
        self.sent_sense = 0
        self.robot_stats: dict[int, Stats] = {}
        self.stats_expected: set[int] | None = None  # the robots alive at the end (process.collect_stats)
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
        # realtime: the world time at which its clock last slipped (a stall, an overloaded host),
        # and the commands computed before it that reached it too old: they waited out the
        # world's own stall, and are dropped (commands_too_old) but not refused as delayed
        self.slipped_at_t = -np.inf
        self.commands_over_stall = 0
        self.wall_s = 0.0
        # where the result came from (hocbf_swarm/provenance.py), set by whoever starts the world
        self.provenance: dict[str, Any] | None = None
        self.started_mono: float | None = None  # realtime: when the clock started (monotonic)
        self.doorbell: Doorbell | None = None
        # lockstep: ticks at which the world waited past time.deadline_s for a live robot, and
        # robots counted dead by the deadline alone (on another host: liveness unknown)
        self.slow_waits = 0
        self.deadline_deaths = 0
        self.ctl_pub = None  # the control key's publisher (run_world sets it)
        self._outputs_step, self._outputs = -1, None  # robot models: outputs of this step (sensing)
        f = scenario.formation
        self.topology = TopologyMonitor(scenario) if f is not None and f.topology != "distributed" else None
        # Realtime: robots' liveliness tokens (agents/node.py); one seen and then gone is a
        # robot whose session closed: dead at once, not after time.deadline_s of silence.
        self._token_events: collections.deque = collections.deque(maxlen=4 * n + 16)
        self._tokens_seen: set[int] = set()
        self.gone: set[int] = set()
        self._alive_sub = None
        # Scoped shares (geometry/cells.py): each robot's share cell by seq, from its actuation
        # (raw, before faults); seq 0 is the start, which every robot knows.
        self.grid = share_grid(scenario)
        self.implausible_cells = 0  # lockstep, scoped shares: share cells not believed (note_share_cell)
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

    def seq_clock_s(self) -> float:
        """How long robots can have been counting control steps (protocol/windows.py): in
        realtime the wall time since the first sensing went out (robots count periods of the
        wall clock, so a stalled or slipping world clock must not be the measure); in
        lockstep the virtual time."""
        if self.s.time.mode == "lockstep" or self.started_mono is None:
            return self.t
        return time.monotonic() - self.started_mono

    def dims_of(self, i: int) -> Dims:
        """What robot i's actuation carries: its model's number of inputs."""
        return self._dims[i]

    def check_command(self, i: int, u: np.ndarray) -> None:
        """Reject a command outside robot i's input set (Rejected "input_bound"): its model's
        `admissible` (||u|| <= u_max for a double integrator, wheel-speed limits for others)."""
        if not self.fleet.admissible(i, u, ADMISSIBLE_TOL):
            raise Rejected("input_bound", f"u = {np.round(u, 4).tolist()} outside {self.models[i].name}'s input set")

    def check_actuation(self, i: int, msg: Actuation) -> None:
        """Everything the world can check of robot i's actuation from the message alone: its
        input set, its leader, and what it says it assumed of its neighbours (each a robot of
        the run other than itself, listed once, u_hat within that robot's own acceleration
        bound, an age within the run's length: one u_hat of 1e308 made the u_hat error Infinity)."""
        self.check_command(i, msg.u)
        self.check_leader(msg.leader)
        nbrs = Reports.of(msg.nbrs)
        ids = nbrs.ids
        if not ids:
            return
        # Every robot's actuation, every step: a column at a time (no call per neighbour).
        if len(set(ids)) != len(ids) or i in ids or min(ids) < 0 or max(ids) >= self.s.n_robots:
            raise Rejected("bad_value", f"neighbours {list(ids)} listed by robot {i}")
        ages = nbrs.age_s
        # An age may be negative: a peer's share can reach a robot before the world's sensing
        # of the same moment (a robot resumed after a stop lags by the stop). It only feeds
        # the u_hat_age_s statistics; what it may not be is absurd.
        limit = self.max_report_age_s
        if not all([abs(a) <= limit for a in ages]):  # a nan anywhere fails (Python's max skips one)
            raise Rejected("out_of_range", f"age_s in {list(ages)}")
        u_hat = nbrs.u_hat
        squares = np.einsum("kd,kd->k", u_hat, u_hat)  # inf for 1e308 (refused), nan for nan
        within = squares <= self._accel_bounds_sq[list(ids)]
        if not within.all():
            k = int(np.argmin(within))  # the first one beyond its bound, as one by one
            j = ids[k]
            raise Rejected("input_bound", f"neighbour {j}'s u_hat: ||u|| = {math.hypot(*u_hat[k].tolist()):.4g} > "
                           f"{self.models[j].accel_bound}")

    def actuations_pass(self, msgs: list[tuple[int, Actuation]]) -> bool:
        """Whether every one of these actuations (robot, message) passes `check_actuation`,
        checked a column at a time over them all: a tick's actuations at once instead of a
        pass each. True only if each one alone would pass (the same comparisons on the same
        numbers); False says only "check them one by one", which names the fault."""
        if not msgs:
            return True
        model = self.fleet.uniform_model
        if model is None:  # a mixed fleet: its inputs differ in length, checked one by one
            return False
        if not model.admissible(np.array([msg.u for _, msg in msgs], dtype=float), ADMISSIBLE_TOL).all():
            return False
        try:
            for _, msg in msgs:
                self.check_leader(msg.leader)
        except Rejected:
            return False
        n = self.s.n_robots
        reports = []
        for i, msg in msgs:
            nbrs = Reports.of(msg.nbrs)
            ids = nbrs.ids
            if ids:
                if len(set(ids)) != len(ids) or i in ids or min(ids) < 0 or max(ids) >= n:
                    return False
                reports.append(nbrs)
        if not reports:
            return True
        ages = np.abs(np.array([a for r in reports for a in r.age_s], dtype=float))
        if not ages.max() <= self.max_report_age_s:
            return False
        u_hat = np.concatenate([r.u_hat for r in reports])
        bounds_sq = self._accel_bounds_sq[[j for r in reports for j in r.ids]]
        return bool((np.einsum("kd,kd->k", u_hat, u_hat) <= bounds_sq).all())

    def check_leader(self, leader: int) -> None:
        """The leader an actuation reports must be -1 or a robot of the run."""
        if self.topology is not None:
            self.topology.check(leader)
        elif leader != -1:
            raise Rejected("bad_value", f"leader {leader} without a formation topology")

    def apply_commands(self, msgs: list[Actuation]) -> None:
        """Apply the commands released together, then check each one's assumptions against
        what its neighbours now apply (so the order they arrived in does not matter)."""
        applied = self._apply_all(sorted(msgs, key=lambda m: (m.id, m.seq)))
        u_now = self.world_frame_inputs(self.applied_inputs())
        self.assumptions.observe_many(self.t, [(msg.id, msg.nbrs) for msg in applied], u_now)
        self.recorder.add_assumptions(self.assumptions.take_rows())
        if self.topology is not None:
            for msg in applied:
                self.topology.observe(self.t, msg.id, msg.leader, self.dead | self.gone)
            # Only robots that command count: a braked one (timed out) has no say any more.
            self.topology.settle(self.t, self.dead | {int(i) for i in np.nonzero(self.braked)[0]})

    def _apply_all(self, msgs: list[Actuation]) -> list[Actuation]:
        """`_apply` each of `msgs` (sorted by robot, then seq) in turn; the ones applied. One
        command per robot, each newer than its last, of one model (every lockstep tick): a
        column at a time, the same assignments."""
        ids = [m.id for m in msgs]
        uniform = self.fleet.uniform_model is not None
        if len(msgs) < 2 or not uniform or len(set(ids)) != len(ids):
            return [m for m in msgs if self._apply(m)]
        rows = np.array(ids)
        seqs = np.array([m.seq for m in msgs], dtype=np.int64)
        if not (seqs > self.last_seq[rows]).all():
            return [m for m in msgs if self._apply(m)]
        self.last_seq[rows] = seqs
        self.u_cmd[rows] = np.array([m.u for m in msgs], dtype=float)  # one model: every u fills its row
        self.status[rows] = [STATUS_CODES[m.status] for m in msgs]
        self.last_cmd_t[rows] = self.t
        self.lease_from[rows] = np.minimum([m.t for m in msgs], self.t)
        self.lease_len[rows] = np.minimum([m.lease_s for m in msgs], self.lease_cap_s)
        self.commands[rows] += 1
        for m in msgs:
            self.qp_counts[m.status][m.id] += 1
        self.solve_us.add_many(np.array([m.solve_us for m in msgs]))
        return msgs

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
        self.lease_from[i] = min(msg.t, self.t)
        self.lease_len[i] = min(msg.lease_s, self.lease_cap_s)
        self.commands[i] += 1
        self.qp_counts[msg.status][i] += 1
        self.solve_us.add(msg.solve_us)
        return True

    def out_of_lease(self, t: float) -> np.ndarray:
        """The robots whose latest command is out of its lease at world time t (module docstring)."""
        return ((t - self.last_cmd_t) > self.s.world.command_timeout_s) | ((t - self.lease_from) > self.lease_len)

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
        timed_out = self.out_of_lease(self.t)
        for i in np.nonzero(timed_out & ~self.braked)[0]:
            self.timeouts[i] += 1
            log.warning("robot %d: no command in lease at t=%.3f (the last arrived %.3f s ago), braking", i,
                        self.t, self.t - self.last_cmd_t[i])
        self.braked = timed_out
        self.braked_steps += int(timed_out.sum())
        self.braked_steps_by_robot += timed_out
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
        accel = self.fleet.output_accel(self.x, u)
        safe = self.monitor.observe(self.t, self.p, accel, admissible=self.fleet.admissible_all(u))
        min_h = (safe.min_h_robot, safe.min_h_obstacle, safe.min_h_wall)
        self.recorder.append(self.step, self.t, self.p, self.v, accel, self.status, self.braked, min_h,
                             self._record_extra(self.x, u))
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
        if self.braked.any():
            return False
        if self.out_of_lease(t_end).any():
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
            if self.view is not None:  # a view logs what was integrated, never how (it must not move the run)
                for k in range(m):
                    self.view.log(float(ts[k]), P[k], (mins[0][k], mins[1][k], mins[2][k]),
                                  self.fleet.extras_table(X[k]) if self.fleet.extra_names else None)
            if not self.recorder.extra_columns:  # y'' = u for every robot: constant over the batch
                self.recorder.append_many(step0, ts, P, V, U, status, braked, mins)
                return
            for k in range(m):
                self.recorder.append(step0 + k, float(ts[k]), P[k], V[k], self.fleet.output_accel(X[k], u), status,
                                     braked, (mins[0][k], mins[1][k], mins[2][k]), self._record_extra(X[k], u))
        return check_and_record

    def note_share_cell(self, i: int, seq: int, cell: tuple[int, ...]) -> None:
        """Lockstep: where robot i's share of `seq` went (its actuation says). The world's
        promises to the others follow it, so a wrong word here (an insider holding robot i's
        credentials) would have them wait for a share that never comes. Two checks bound that:
        the first cell noted for a seq stands (a later copy cannot move it), and a cell more
        than CELL_TOLERANCE cells from robot i's true one is not believed (the previous one
        stands; counted in `implausible_cells`): an honest robot's share cell is that of the
        position it sensed, which lags the true one by at most its sensing delay."""
        if self.grid is None:
            return
        if len(cell) != self.s.dim:
            raise Rejected("bad_length", f"cell {list(cell)}: shares are scoped to {self.s.dim}-d cells")
        cells = self.share_cells[i]
        if seq in cells:
            return
        true_cell = self.grid.cell(self.p[i])
        if max(abs(a - b) for a, b in zip(cell, true_cell)) > CELL_TOLERANCE:
            self.implausible_cells += 1
            if self.implausible_cells <= 5:
                log.warning("robot %d seq %d: share cell %s is %s cells from its true cell %s; not believed", i,
                            seq, list(cell), max(abs(a - b) for a, b in zip(cell, true_cell)), list(true_cell))
            return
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

    def summary(self, status: str, rejects: RejectCounter, processes: list[dict]) -> dict[str, Any]:
        """summary.json as it stands now (world/summary.py)."""
        return run_summary(self, status, rejects, processes)

    def note_deaths(self, dead: list[int]) -> None:
        for i in dead:
            self.dead.add(i)
            self.dead_at.setdefault(i, self.t)
