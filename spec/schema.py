"""The scenario spec: a tree of frozen dataclasses, one per table of a scenario file.

Each field's type says how its value is checked (hocbf_swarm/spec/build.py: floats must be
finite numbers, vectors have the workspace's dimension, durations take units, ...), each
class's `check` adds the rules between its fields, and unknown keys are errors. Everything
here is decided by the file alone; what depends on an implementation (a model's parameters,
which robots a barrier serves, the physics of the sensing-radius rule) is checked by
`hocbf_swarm.scenario.validate`, above the floors that hold those implementations.

Units: metres, seconds, m/s, m/s^2, Hz, as the key names and comments say.
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hocbf_swarm.geometry.obstacle_kinds import ObstacleError, check_obstacle
from hocbf_swarm.spec import registry
from hocbf_swarm.spec.formation import Formation
from hocbf_swarm.spec.network import Network
from hocbf_swarm.spec.units import (
    Lease,
    Margin,
    ModelParams,
    Points,
    Seconds,
    SpeedLimit,
    Vector,
    check_len,
    check_positive,
    fail,
)

START_JITTER_STREAM = 0x5747  # the start perturbation's own random stream, apart from the faults
SPIN_PROCESSES_PER_CPU = 3  # time.wait = "auto": measured, 6 processes on 2 CPUs gain, 21 lose


@dataclass(frozen=True)
class Workspace:
    lower: Vector  # m, corner of the box W
    upper: Vector  # m
    walls: bool = True  # the box's faces are virtual wall obstacles

    def check(self, path: str, dim: int) -> None:
        check_len(self.lower, dim, path + "lower")
        check_len(self.upper, dim, path + "upper")
        if any(lo >= hi for lo, hi in zip(self.lower, self.upper)):
            fail(path + "upper", f"must exceed workspace.lower={list(self.lower)}", list(self.upper))


@dataclass(frozen=True)
class Robots:
    start: Points = ()  # m, one initial position per robot (at rest); from [formation] if unset
    goal: Points = ()  # m, one goal p_i^des per robot; from [formation] if unset
    d_safe: float = 0.4  # m, minimum centre-to-centre distance (3.29)
    r_safe: float = 0.2  # m, minimum distance to obstacles and walls (3.30), (3.39)
    u_max: float = 2.0  # m/s^2, bound on ||u_i|| (4.21)
    sensing_radius: float = 3.0  # m, R: j is a neighbour of i iff ||p_i - p_j|| <= R
    goal_tolerance: float = 0.1  # m, a robot within this distance of its goal has reached it
    start_jitter: float = 0.0  # m, each start moved by a uniform draw from [-j, j]^d seeded by `seed`
    # The robots' dynamics (models/): every robot's, or one per robot in `models`, with
    # parameters per model name in [robots.model_params.<name>] (models/config.py).
    model: str = "double_integrator"
    models: tuple[str, ...] = ()
    model_params: ModelParams = field(default_factory=ModelParams)

    def check(self, path: str, dim: int) -> None:
        if len(self.start) < 1:
            fail(path + "start", "needs at least one robot", list(self.start))
        if len(self.goal) != len(self.start):
            fail(path + "goal", f"needs one goal per robot ({len(self.start)})", len(self.goal))
        for key in ("start", "goal"):
            for i, point in enumerate(getattr(self, key)):
                check_len(point, dim, f"{path}{key}.{i}")
        for key in ("d_safe", "u_max", "sensing_radius", "goal_tolerance"):
            check_positive(getattr(self, key), path + key)
        if self.r_safe < 0:
            fail(path + "r_safe", "must be >= 0", self.r_safe)
        if self.start_jitter < 0:
            fail(path + "start_jitter", "must be >= 0", self.start_jitter)
        check_apart(self.start, self.d_safe, path + "start", "start")
        check_apart(self.goal, self.d_safe, path + "goal", "have goals")
        check_name("model", path + "model", self.model)
        if self.models and len(self.models) != len(self.start):
            fail(path + "models", f"needs one model per robot ({len(self.start)})", list(self.models))
        for i, name in enumerate(self.models):
            check_name("model", f"{path}models.{i}", name)


def check_apart(points: Points, d_safe: float, path: str, verb: str) -> None:
    for i in range(len(points)):
        for j in range(i + 1, len(points)):
            gap = math.dist(points[i], points[j])
            if gap <= d_safe:
                fail(path, f"robots {i} and {j} {verb} {gap:.3f} m apart, not more than d_safe={d_safe}",
                      [list(points[i]), list(points[j])])


@dataclass(frozen=True)
class Control:
    rate_hz: float = 50.0  # each robot's control loop rate (robots are not synchronised)
    gamma: float = 1.5  # 1/s, alpha_1(s) = alpha_2(s) = gamma*s
    kp: float = 1.0  # 1/s^2, PD gain (3.43)
    kv: float = 2.0  # 1/s, PD gain (3.43); kv = 2 sqrt(kp) is critically damped
    polygon_sides: int = 16  # sides of the polygon inscribed in ||u|| <= u_max
    inter_robot: bool = True  # false switches the pair constraints off (for monitor tests)
    # Pair rows per QP. 0: every robot within R enters the QP. A cap keeps the most urgent
    # (smallest braking-barrier value: nearest and closing fastest), never just the nearest.
    max_neighbours: int = 0
    # when (3.42) is infeasible: "relaxed" (the least-violation input), "brake", or "auto":
    # relaxed for robots that brake over time (double integrators, the dynamic unicycle),
    # brake for robots that stop within a step (kinematic: rest is one admissible input away)
    fallback: str = "auto"
    # the QP solver: "exact" (DAQP's dual active set: the optimum to rounding) or "osqp" (the
    # reference: ADMM at eps 1e-5, within ~1e-3 of it); both see the same problem and the same
    # acceptance rule (agents/qp_exact.py)
    solver: str = "exact"
    # the controller's step: "python" (agents/batch.py, the reference) or "compiled" (numba:
    # agents/compiled.py, for the point masses under the HOCBF it covers; every other robot, and
    # every step it flags, by the Python pipeline). Equal to rounding, not to the bit.
    core: str = "python"
    # "hocbf": psi_2 >= 0 of (3.16) with alpha(s) = gamma s (the thesis). "braking": the
    # braking-distance barrier of Wang, Ames and Egerstedt (2017), agents/braking.py.
    barrier: str = "hocbf"
    braking_gamma: float = 1.0  # s/m^2, kappa(h) = braking_gamma h^3 of the braking barrier (WAE)
    # 1/s, the backup barrier's discrete-time rate: h(x_k+1) >= (1 - backup_gamma T) h(x_k); at
    # most rate_hz. Feasibility comes from braking, not from gamma, so it may be brisk.
    backup_gamma: float = 10.0
    # m, added to d_safe and r_safe in the robots' barriers (not the world's); "auto" derives it
    # per neighbour from the control period, u_max and the age of what is known (agents/margins.py)
    margin: Margin = 0.02
    # m/s, a bound on the speed of each robot's safety output, kept by rows of its own in the QP
    # (agents/speed_limit.py). "auto": the fastest speed at which two robots that first see each
    # other at the sensing radius can still both brake in time (models/rules.py); "off": none
    # (the thesis). A robot's own bound (a kinematic model's speed_bound) is kept either way.
    speed_limit: SpeedLimit = "off"
    # m/s^2, how fast a kinematic robot (relative degree 1) lets its safety output's speed grow:
    # ||y'_k|| <= ||y'_k-1|| + speed_ramp_mps2 T, kept by rows of its own (agents/speed_limit.py).
    # Its neighbours then bound how far it can have moved since its share by the speed it shared,
    # not by its top speed (agents/margins.py). 0: off (its speed jumps with each command).
    speed_ramp_mps2: float = 0.0
    keep_right_gain: float = 0.0  # m/s^2, sidestep added to u_nom near neighbours ahead; 0 = pure (3.43)
    keep_right_radius: float = 1.5  # m, neighbours closer than this (and ahead) trigger the sidestep
    # Deadlock breaking (agents/nominal.py, DeadlockBreaker): a robot slower than deadlock_speed
    # for deadlock_after_s while far from its goal (or that moved < 5 cm in 3 x deadlock_after_s)
    # turns its nominal by detour_angle_deg for detour_s (clockwise; see there for the other hand,
    # boxes, and a doorway's lanes). deadlock_after_s = 0 switches it off.
    deadlock_after_s: float = 0.0  # s
    deadlock_speed: float = 0.05  # m/s
    detour_s: float = 1.5  # s
    detour_angle_deg: float = 90.0  # degrees, clockwise

    def check(self, path: str, dim: int) -> None:
        for key in ("rate_hz", "gamma", "kp", "kv"):
            check_positive(getattr(self, key), path + key)
        if self.polygon_sides < (3 if dim == 2 else 8):
            fail(path + "polygon_sides", f"must be >= {3 if dim == 2 else 8}", self.polygon_sides)
        if self.max_neighbours < 0:
            fail(path + "max_neighbours", "must be >= 0", self.max_neighbours)
        if self.keep_right_gain < 0:
            fail(path + "keep_right_gain", "must be >= 0", self.keep_right_gain)
        if not (math.isfinite(self.speed_ramp_mps2) and self.speed_ramp_mps2 >= 0):
            fail(path + "speed_ramp_mps2", "must be a finite rate >= 0 in m/s^2 (0 switches the ramp off)",
                 self.speed_ramp_mps2)
        check_positive(self.keep_right_radius, path + "keep_right_radius")
        if self.deadlock_after_s < 0:
            fail(path + "deadlock_after_s", "must be >= 0 (0 switches deadlock breaking off)", self.deadlock_after_s)
        for key in ("deadlock_speed", "detour_s"):
            check_positive(getattr(self, key), path + key)
        check_name("barrier", path + "barrier", self.barrier)
        check_positive(self.braking_gamma, path + "braking_gamma")
        check_positive(self.backup_gamma, path + "backup_gamma")
        if self.backup_gamma > self.rate_hz:
            fail(path + "backup_gamma", f"must be at most rate_hz={self.rate_hz} (1 - gamma T >= 0)",
                  self.backup_gamma)
        if self.solver not in ("exact", "osqp"):
            fail(path + "solver", "must be 'exact' or 'osqp'", self.solver)
        if self.core not in ("python", "compiled"):
            fail(path + "core", "must be 'python' or 'compiled'", self.core)
        if self.core == "compiled":
            try:
                import numba  # noqa: F401
            except ImportError:
                fail(path + "core", "needs numba: pip install 'hocbf-swarm[fast]'", self.core)
        if self.fallback not in ("auto", "relaxed", "brake"):
            fail(path + "fallback", "must be 'auto', 'relaxed' or 'brake'", self.fallback)


@dataclass(frozen=True)
class WorldConfig:
    physics_dt_s: float = 0.002  # exact ZOH integration step of the true dynamics
    sensing_rate_hz: float = 100.0  # rate of world -> robot state messages
    command_timeout_s: float = 0.25  # a robot silent this long is braked, and that is logged
    # Every actuation carries a lease: the world applies it at most this long after its stamp
    # (and command_timeout_s after it arrived), then brakes the robot (its model's `brake`).
    # Neighbours bound a silent robot's braking by it (agents/neighbours.py). None: command_timeout_s.
    # At least two control periods, at most command_timeout_s. "auto": two control periods, so a
    # command outlives the period its barrier rows were written for by at most one more, and a
    # robot that misses more is braked (docs/crashes.md, "A command held past its period").
    command_lease_s: Lease | None = None
    connect_timeout_s: float = 60.0  # how long the world waits for every robot to say hello
    progress_period_s: float = 1.0  # wall-clock period of progress lines
    record_period_s: float = 1.0  # simulated seconds between Parquet parts: what a kill -9 can lose
    # realtime: the most the world catches up on by running physics steps back to back when it
    # falls behind the wall clock; beyond it, its clock slips (it slows, and robots, whose clock
    # is the world's sensing stream, follow). Lag and slips are reported in summary.json.
    max_lag_s: float = 0.1
    # realtime: a command that reaches the world more than this after the robot computed it
    # (world time at arrival minus its stamp, before any injected fault) waited in a queue
    # somewhere: it is dropped and counted (`commands_too_old`), never applied; the robot is
    # then braked by command_timeout_s like a silent one. Latest value, not a backlog. One
    # computed before the world's clock last slipped waited for the world itself: dropped and
    # counted, but not refused as delayed (`realtime.commands_over_stall`, world/clock.py).
    max_command_age_s: float = 0.25
    # realtime: how often the world wakes to take in commands and integrate the physics steps
    # that fell due (in one closed-form batch when the inputs hold). At most this long does an
    # arrived command wait to be applied; every wake-up costs the world a pass of its loop.
    # The default wakes for every physics step; 0.01 (the sensing period) serves 50 robots.
    wake_period_s: float = 0.002
    # the run's PNG figures at the end (`swarm plot RUN_DIR` draws them later); sweeps turn
    # them off, as drawing costs more than a short in-process run itself
    figures: bool = True
    # RUN_DIR/recording.rrd at the end, built from the record (world/replay.py; `rerun FILE`
    # opens it; ~1 s for the default run); RERUN=off in the environment turns it off too, and
    # sweeps do (world.recording=false). A run recorded live with --rerun gets no second one.
    recording: bool = True

    def check(self, path: str, dim: int) -> None:
        for key in ("physics_dt_s", "sensing_rate_hz", "command_timeout_s", "connect_timeout_s",
                    "progress_period_s", "record_period_s", "max_lag_s", "max_command_age_s", "wake_period_s"):
            check_positive(getattr(self, key), path + key)
        if self.wake_period_s > self.command_timeout_s / 2:
            fail(path + "wake_period_s", f"must be <= command_timeout_s / 2 = {self.command_timeout_s / 2:g} s",
                  self.wake_period_s)
        if self.physics_dt_s > 0.05:
            fail(path + "physics_dt_s", "must be <= 0.05 s", self.physics_dt_s)


@dataclass(frozen=True)
class Obstacle:
    # One of geometry/obstacle_kinds.py's OBSTACLE_KINDS (the one list of kinds and their keys):
    # "box" (axis-aligned, lower/upper), "circle" (centre/radius; a sphere in 3-D), "segment"
    # (a wall between two `ends`, `radius` its half thickness).
    kind: str
    lower: Vector | None = None  # m, box corner
    upper: Vector | None = None  # m
    centre: Vector | None = None  # m, circle centre
    radius: float | None = None  # m, circle radius; a segment's half thickness
    ends: Points | None = None  # m, a segment's two end points

    def check(self, path: str, dim: int) -> None:
        try:
            check_obstacle(self, dim)
        except ObstacleError as err:
            if err.value is None and err.message.startswith("is required"):
                fail(path + err.key, err.message)
            fail(path + err.key, err.message, err.value)

@dataclass(frozen=True)
class TimeConfig:
    mode: str = "realtime"  # realtime: asynchronous robots on their own clocks; lockstep: virtual clock
    # lockstep: wall-clock wait for a robot's answer before it counts as dead; realtime: the world
    # time a robot's commands may stop before it counts as dead (it counts alive again if they resume)
    deadline_s: Seconds = 2.0
    # lockstep: how a process waits for the next message. "spin" keeps its CPU busy (yielding
    # it to any process with work): on this project's 2-vCPU machines a control step computed
    # after even 0.1 ms idle costs 1.4-1.6x the CPU of one computed hot. "sleep" blocks.
    # "auto" spins while the swarm has at most SPIN_PROCESSES_PER_CPU processes per CPU.
    wait: str = "auto"
    # lockstep: "zenoh" runs the world and every robot as its own process over Zenoh; "inproc"
    # runs the same node code in one process over an in-process bus (hocbf_swarm/inproc.py): the
    # same trajectory bit for bit, without the processes and the network stack.
    transport: str = "zenoh"

    def check(self, path: str, dim: int) -> None:
        if self.mode not in ("realtime", "lockstep"):
            fail(path + "mode", "must be 'realtime' or 'lockstep'", self.mode)
        if self.transport not in ("zenoh", "inproc"):
            fail(path + "transport", "must be 'zenoh' or 'inproc'", self.transport)
        if self.transport == "inproc" and self.mode != "lockstep":
            fail(path + "transport", "'inproc' runs lockstep only (set time.mode = \"lockstep\"): realtime "
                  "needs processes", self.transport)
        if self.wait not in ("auto", "spin", "sleep"):
            fail(path + "wait", "must be 'auto', 'spin' or 'sleep'", self.wait)
        if self.deadline_s <= 0:
            fail(path + "deadline_s", "must be > 0", self.deadline_s)

    def spins(self, n_processes: int) -> bool:
        """Whether lockstep processes of a swarm of n_processes busy-wait (see `wait`)."""
        if self.wait != "auto":
            return self.wait == "spin"
        return n_processes <= SPIN_PROCESSES_PER_CPU * (os.cpu_count() or 1)


@dataclass(frozen=True)
class SecurityConfig:
    """Who may speak as whom (protocol/security.py)."""

    # "auth": per-run credentials, Zenoh usrpwd authentication and a deny-by-default ACL
    # (robot k may speak only as robot k). "off": anyone who reaches the router may speak
    # as anyone, and a warning says so.
    mode: str = "auth"

    def check(self, path: str, dim: int) -> None:
        if self.mode not in ("auth", "off"):
            fail(path + "mode", "must be 'auth' or 'off'", self.mode)


PROCESS_ACTIONS = ("kill", "stop", "cont")  # SIGKILL, SIGSTOP, SIGCONT


@dataclass(frozen=True)
class ProcessFault:
    """A signal sent to one robot's process at a world time (world/process_faults.py)."""

    robot: int
    at_s: Seconds  # world time; in lockstep the signal goes out before the tick of that step
    action: str  # kill | stop | cont

    def check(self, path: str, dim: int) -> None:
        if isinstance(self.robot, bool) or not isinstance(self.robot, int) or self.robot < 0:
            fail(path + "robot", "must be a robot id (an integer >= 0)", self.robot)
        if self.action not in PROCESS_ACTIONS:
            fail(path + "action", f"must be one of {list(PROCESS_ACTIONS)}", self.action)


@dataclass(frozen=True)
class FaultsConfig:
    """Faults other than the network's: `[[faults.process]]` signals robots' processes."""

    process: tuple[ProcessFault, ...] = ()

    def check(self, path: str, dim: int) -> None:
        pass


@dataclass(frozen=True)
class LaunchConfig:
    """How `swarm run` lays the robots out over processes (issue: scale)."""

    # Robot nodes per `swarm agent` process (`--ids a-b`): each with its own Zenoh session,
    # keys, credentials and fault-injected links, so the network between them is the real
    # one; what they share is the interpreter (memory) and its one thread (CPU).
    robots_per_process: int = 1

    def check(self, path: str, dim: int) -> None:
        if self.robots_per_process < 1:
            fail(path + "robots_per_process", "must be >= 1", self.robots_per_process)


@dataclass(frozen=True)
class Scenario:
    """A whole run: the robots, their workspace and obstacles, the control law, the world, the
    network and its faults, time, security and process layout. Frozen; `parse` builds one from
    a tree (TOML or JSON) and checks everything that does not depend on an implementation."""

    robots: Robots
    workspace: Workspace
    name: str = "unnamed"
    description: str = ""
    dim: int = 2  # 2 or 3
    duration_s: float = 30.0  # simulated (and, in realtime mode, wall-clock) duration
    seed: int = 0
    estimator: str = "last"  # how robot i estimates u_j in (3.41): a registered estimator (agents/estimators.py)
    control: Control = field(default_factory=Control)
    world: WorldConfig = field(default_factory=WorldConfig)
    obstacles: tuple[Obstacle, ...] = ()
    network: Network = field(default_factory=Network)
    time: TimeConfig = field(default_factory=TimeConfig)
    formation: Formation | None = None
    security: SecurityConfig = field(default_factory=SecurityConfig)
    faults: FaultsConfig = field(default_factory=FaultsConfig)
    launch: LaunchConfig = field(default_factory=LaunchConfig)

    def check(self, path: str, dim: int) -> None:
        if self.dim not in (2, 3):
            fail("dim", "must be 2 or 3", self.dim)
        check_positive(self.duration_s, "duration_s")
        check_name("estimator", "estimator", self.estimator)
        if self.network.share_scope == "cells":
            if self.formation is not None:
                fail("network.share_scope", "a formation needs its graph's robots heard at any distance: use 'all'",
                     self.network.share_scope)
            if self.network.neighbour_states != "shared":
                fail("network.share_scope", "cells scope the shared states; with neighbour_states = 'sensed' use "
                     "'all'", self.network.share_scope)
        lease = self.world.command_lease_s
        if lease is not None and not 2 * self.control_period_s <= self.command_lease_s <= self.world.command_timeout_s:
            fail("world.command_lease_s", f"must be in [2 control periods = {2 * self.control_period_s:g} s, "
                 f"world.command_timeout_s = {self.world.command_timeout_s:g} s]", lease)
        if self.launch.robots_per_process > 1 and self.faults.process:
            fail("launch.robots_per_process", "faults.process signals processes: with several robots per "
                 "process one signal would hit all of them (use 1)", self.launch.robots_per_process)
        for k, fault in enumerate(self.faults.process):
            where = f"faults.process.{k}."
            if fault.robot >= self.n_robots:
                fail(where + "robot", f"must be below the {self.n_robots} robots", fault.robot)
            if not 0 <= fault.at_s < self.duration_s:
                fail(where + "at_s", f"must be in [0, duration_s={self.duration_s:g})", fault.at_s)

    # -- derived quantities, defined here once -----------------------------------------------
    @property
    def n_robots(self) -> int:
        return len(self.robots.start)

    @property
    def control_period_s(self) -> float:
        """T = 1 / control.rate_hz: how long a robot holds its input."""
        return 1.0 / self.control.rate_hz

    @property
    def clock_lead_s(self) -> float:
        """Realtime: how far past the world's latest tick a robot's clock estimate may run (two
        sensing or control periods, whichever is longer): robots never compute ahead of the world,
        and a command stamped more than this after a tick was computed after it."""
        return 2.0 / min(self.world.sensing_rate_hz, self.control.rate_hz)

    @property
    def command_lease_s(self) -> float:
        """How long after its stamp the world may apply a robot's command: world.command_lease_s,
        two control periods for "auto", or command_timeout_s when that is unset."""
        lease = self.world.command_lease_s
        if lease == "auto":
            return 2 * self.control_period_s
        return self.world.command_timeout_s if lease is None else float(lease)

    @property
    def steps_per_control(self) -> int:
        """Physics steps per control period (at least 1): lockstep's tick spacing."""
        return max(1, int(round(1.0 / (self.control.rate_hz * self.world.physics_dt_s))))

    @property
    def n_steps(self) -> int:
        """Physics steps of the whole run."""
        return int(round(self.duration_s / self.world.physics_dt_s))

    @property
    def model_names(self) -> list[str]:
        """Robot i's model name, for every i."""
        return list(self.robots.models) if self.robots.models else [self.robots.model] * self.n_robots

    @property
    def starts(self) -> np.ndarray:
        """The initial positions the world uses: robots.start moved by `robots.start_jitter`
        (a uniform draw per robot and axis from a generator seeded by `seed` alone)."""
        p = np.asarray(self.robots.start, dtype=float)
        if self.robots.start_jitter == 0:
            return p.copy()
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, START_JITTER_STREAM]))
        return p + rng.uniform(-self.robots.start_jitter, self.robots.start_jitter, size=p.shape)

    def to_dict(self) -> dict[str, Any]:
        """The resolved scenario as a plain tree (valid TOML/JSON input: `parse` takes it back)."""
        return plain(dataclasses.asdict(self))


def plain(value: Any) -> Any:
    """Tuples to lists and None-valued keys dropped, so the dict is valid TOML/JSON input."""
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items() if v is not None}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    return value


def check_name(kind: str, path: str, name: str) -> None:
    """`name` must be registered (spec/registry.py); the message lists the known ones."""
    known = registry.names(kind)
    if name not in known:
        fail(path, f"must be one of {known}", name)
