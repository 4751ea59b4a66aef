"""Scenario files: TOML, validated on load, every error naming the key and the bad value.

A scenario is a tree of frozen dataclasses. Each field's type says how its value is checked
(floats must be finite numbers, vectors have the workspace's dimension, ...), each class's
`check` adds the rules between fields, and unknown keys are errors. `--set KEY=VALUE`
overrides any key by its dotted path before validation (`robots.d_safe=0.4`,
`obstacles.0.upper=[5, 7]`); VALUE is read as a TOML value, or as a string if it is not one.

Units: metres, seconds, m/s, m/s^2, Hz, as the key names and comments in
`scenarios/case_study.toml` say.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import os
import sys
import types
import typing
import warnings
from dataclasses import dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any, Union, get_args, get_origin, get_type_hints

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

import numpy as np

from hocbf_swarm.agents.estimators import ESTIMATORS
from hocbf_swarm.geometry.obstacles import obstacle_h, wall_h

DEFAULT_SCENARIO = "case_study"
BARRIERS = ("hocbf", "braking", "backup")
START_JITTER_STREAM = 0x5747  # the start perturbation's own random stream, apart from the faults
SPIN_PROCESSES_PER_CPU = 3  # time.wait = "auto": measured, 6 processes on 2 CPUs gain, 21 lose
Vector = tuple[float, ...]
Points = tuple[Vector, ...]
IdGroups = tuple[tuple[int, ...], ...]


class Seconds(float):
    """A duration: a number of seconds, or a string with a unit: "50ms", "0.2s", "1500us"."""


class Fraction(float):
    """A probability in [0, 1]: a number, or a percentage string: "20%"."""


class ModelParams(dict):
    """robots.model_params: a table of parameter tables by model name (models/config.py)."""


class Margin(float):
    """A safety margin in metres (a number >= 0), or "auto": derived from the bounds
    (agents/margins.py). Stored as a float, or as the string "auto"."""


def parse_margin(value: Any, path: str) -> float | str:
    if value == "auto":
        return "auto"
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
        _fail(path, 'must be a distance >= 0 in metres, or "auto"', value)
    return float(value)


_TIME_UNITS = {"us": 1e-6, "ms": 1e-3, "s": 1.0, "min": 60.0}


def parse_seconds(value: Any, path: str) -> float:
    if isinstance(value, str):
        text = value.strip().lower()
        for unit in sorted(_TIME_UNITS, key=len, reverse=True):
            if text.endswith(unit):
                try:
                    number = float(text[: -len(unit)])
                except ValueError:
                    break
                return _finite_nonnegative(number * _TIME_UNITS[unit], path, value)
        _fail(path, "must be a duration such as 50ms, 0.2s or 0.05", value)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        _fail(path, "must be a duration such as 50ms, 0.2s or 0.05", value)
    return _finite_nonnegative(float(value), path, value)


def parse_fraction(value: Any, path: str) -> float:
    original = value
    if isinstance(value, str) and value.strip().endswith("%"):
        try:
            value = float(value.strip()[:-1]) / 100.0
        except ValueError:
            _fail(path, "must be a probability such as 0.2 or 20%", original)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= value <= 1.0:
        _fail(path, "must be a probability in [0, 1], such as 0.2 or 20%", original)
    return float(value)


def _finite_nonnegative(x: float, path: str, original: Any) -> float:
    if not math.isfinite(x) or x < 0:
        _fail(path, "must be a finite duration >= 0", original)
    return x


class ScenarioError(ValueError):
    """A scenario file or override is invalid; the message names the key and the value."""


class ScenarioWarning(UserWarning):
    """A scenario that runs but may not do what it seems to promise."""


def _fail(path: str, message: str, value: Any = dataclasses.MISSING) -> typing.NoReturn:
    got = "" if value is dataclasses.MISSING else f" (got {value!r})"
    raise ScenarioError(f"{path}: {message}{got}")


@dataclass(frozen=True)
class Workspace:
    lower: Vector  # m, corner of the box W
    upper: Vector  # m
    walls: bool = True  # the box's faces are virtual wall obstacles

    def check(self, path: str, dim: int) -> None:
        _check_len(self.lower, dim, path + "lower")
        _check_len(self.upper, dim, path + "upper")
        if any(lo >= hi for lo, hi in zip(self.lower, self.upper)):
            _fail(path + "upper", f"must exceed workspace.lower={list(self.lower)}", list(self.upper))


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
            _fail(path + "start", "needs at least one robot", list(self.start))
        if len(self.goal) != len(self.start):
            _fail(path + "goal", f"needs one goal per robot ({len(self.start)})", len(self.goal))
        for key in ("start", "goal"):
            for i, point in enumerate(getattr(self, key)):
                _check_len(point, dim, f"{path}{key}.{i}")
        for key in ("d_safe", "u_max", "sensing_radius", "goal_tolerance"):
            _check_positive(getattr(self, key), path + key)
        if self.r_safe < 0:
            _fail(path + "r_safe", "must be >= 0", self.r_safe)
        if self.start_jitter < 0:
            _fail(path + "start_jitter", "must be >= 0", self.start_jitter)
        _check_apart(self.start, self.d_safe, path + "start", "start")
        _check_apart(self.goal, self.d_safe, path + "goal", "have goals")


def _check_apart(points: Points, d_safe: float, path: str, verb: str) -> None:
    for i in range(len(points)):
        for j in range(i + 1, len(points)):
            gap = math.dist(points[i], points[j])
            if gap <= d_safe:
                _fail(path, f"robots {i} and {j} {verb} {gap:.3f} m apart, not more than d_safe={d_safe}",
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
    fallback: str = "relaxed"  # when (3.42) is infeasible: "relaxed" (least violation) or "brake"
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
    keep_right_gain: float = 0.0  # m/s^2, sidestep added to u_nom near neighbours ahead; 0 = pure (3.43)
    keep_right_radius: float = 1.5  # m, neighbours closer than this (and ahead) trigger the sidestep
    # Deadlock breaking (agents/nominal.py, DeadlockBreaker): a robot slower than deadlock_speed
    # for deadlock_after_s while far from its goal turns its nominal by detour_angle_deg
    # clockwise for detour_s. deadlock_after_s = 0 switches it off.
    deadlock_after_s: float = 0.0  # s
    deadlock_speed: float = 0.05  # m/s
    detour_s: float = 1.5  # s
    detour_angle_deg: float = 90.0  # degrees, clockwise

    def check(self, path: str, dim: int) -> None:
        for key in ("rate_hz", "gamma", "kp", "kv"):
            _check_positive(getattr(self, key), path + key)
        if self.polygon_sides < (3 if dim == 2 else 8):
            _fail(path + "polygon_sides", f"must be >= {3 if dim == 2 else 8}", self.polygon_sides)
        if self.max_neighbours < 0:
            _fail(path + "max_neighbours", "must be >= 0", self.max_neighbours)
        if self.keep_right_gain < 0:
            _fail(path + "keep_right_gain", "must be >= 0", self.keep_right_gain)
        _check_positive(self.keep_right_radius, path + "keep_right_radius")
        if self.deadlock_after_s < 0:
            _fail(path + "deadlock_after_s", "must be >= 0 (0 switches deadlock breaking off)", self.deadlock_after_s)
        for key in ("deadlock_speed", "detour_s"):
            _check_positive(getattr(self, key), path + key)
        if self.barrier not in BARRIERS:
            _fail(path + "barrier", f"must be one of {list(BARRIERS)}", self.barrier)
        _check_positive(self.braking_gamma, path + "braking_gamma")
        _check_positive(self.backup_gamma, path + "backup_gamma")
        if self.backup_gamma > self.rate_hz:
            _fail(path + "backup_gamma", f"must be at most rate_hz={self.rate_hz} (1 - gamma T >= 0)",
                  self.backup_gamma)
        if self.fallback not in ("relaxed", "brake"):
            _fail(path + "fallback", "must be 'relaxed' or 'brake'", self.fallback)


@dataclass(frozen=True)
class WorldConfig:
    physics_dt_s: float = 0.002  # exact ZOH integration step of the true dynamics
    sensing_rate_hz: float = 100.0  # rate of world -> robot state messages
    command_timeout_s: float = 0.25  # a robot silent this long is braked, and that is logged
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
    # then braked by command_timeout_s like a silent one. Latest value, not a backlog.
    max_command_age_s: float = 0.25
    # realtime: how often the world wakes to take in commands and integrate the physics steps
    # that fell due (in one closed-form batch when the inputs hold). At most this long does an
    # arrived command wait to be applied; every wake-up costs the world a pass of its loop.
    # The default wakes for every physics step; 0.01 (the sensing period) serves 50 robots.
    wake_period_s: float = 0.002
    # the run's PNG figures at the end (`swarm plot RUN_DIR` draws them later); sweeps turn
    # them off, as drawing costs more than a short in-process run itself
    figures: bool = True

    def check(self, path: str, dim: int) -> None:
        for key in ("physics_dt_s", "sensing_rate_hz", "command_timeout_s", "connect_timeout_s",
                    "progress_period_s", "record_period_s", "max_lag_s", "max_command_age_s", "wake_period_s"):
            _check_positive(getattr(self, key), path + key)
        if self.wake_period_s > self.command_timeout_s / 2:
            _fail(path + "wake_period_s", f"must be <= command_timeout_s / 2 = {self.command_timeout_s / 2:g} s",
                  self.wake_period_s)
        if self.physics_dt_s > 0.05:
            _fail(path + "physics_dt_s", "must be <= 0.05 s", self.physics_dt_s)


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
        from hocbf_swarm.geometry.obstacle_kinds import ObstacleError, check_obstacle

        try:
            check_obstacle(self, dim)
        except ObstacleError as err:
            if err.value is None and err.message.startswith("is required"):
                _fail(path + err.key, err.message)
            _fail(path + err.key, err.message, err.value)


@dataclass(frozen=True)
class ShapeConfig:
    """A formation shape (geometry/formation.py): robots spread on it, centred on its mean."""

    kind: str = "circle"  # circle | polygon | line | triangle | rectangle | points
    radius: float = 2.0  # m: circle, polygon, triangle (circumradius)
    length: float = 4.0  # m: line
    width: float = 4.0  # m: rectangle
    height: float = 2.0  # m: rectangle
    angle: float = 0.0  # rad, rotates the shape
    points: Points | None = None  # m, kind = "points": one per robot

    def check(self, path: str, dim: int) -> None:
        from hocbf_swarm.geometry.formation import SHAPES

        if self.kind not in SHAPES:
            _fail(path + "kind", f"must be one of {list(SHAPES)}", self.kind)
        for key in ("radius", "length", "width", "height"):
            _check_positive(getattr(self, key), path + key)
        if self.kind == "points" and not self.points:
            _fail(path + "points", "is required for kind = points")


@dataclass(frozen=True)
class DeformationConfig:
    """Gamma(t) = s(t) R(theta(t)) (4.24)."""

    kind: str = "none"  # none | linear (s = 1 + scale_rate t, theta = turn_rate t) | sigmoid | obstacles
    scale_rate: float = 0.0  # 1/s, linear
    turn_rate: float = 0.0  # rad/s, linear
    rate: float = 1.0  # 1/s, sigmoid steepness
    midpoint_s: float = 5.0  # s, sigmoid midpoint t0
    s0: float = 1.0  # sigmoid: scale before ...
    s1: float = 1.0  # ... and after
    theta0: float = 0.0  # rad, sigmoid: angle before
    turn: float = 0.0  # rad, sigmoid: added angle after
    lookahead_s: float = 1.5  # obstacles: clearance looked up along the centre's next lookahead_s
    min_scale: float = 0.25  # obstacles: never shrink below this
    clearance_margin: float = 0.4  # m, obstacles: kept between the shrunk formation and obstacles

    def check(self, path: str, dim: int) -> None:
        if self.kind not in ("none", "linear", "sigmoid", "obstacles"):
            _fail(path + "kind", "must be none, linear, sigmoid or obstacles", self.kind)
        if not 0 < self.min_scale <= 1:
            _fail(path + "min_scale", "must be in (0, 1]", self.min_scale)
        if self.kind == "sigmoid" and (self.s0 <= 0 or self.s1 <= 0):
            _fail(path + "s1", "scales must stay > 0 (Gamma invertible, Remark 4.3)", [self.s0, self.s1])


@dataclass(frozen=True)
class MorphConfig:
    """Shape morphing (4.25): from the formation's shape to `to`, with beta(t) of Remark 4.4."""

    to: ShapeConfig | None = None  # the target shape; unset = no morph
    transition: str = "linear"  # linear: min{1, t / duration_s}; sigmoid: between start_s and end_s
    duration_s: float = 5.0
    rate: float = 1.0  # 1/s, sigmoid
    midpoint_s: float = 5.0
    start_s: float = 0.0
    end_s: float = 10.0

    def check(self, path: str, dim: int) -> None:
        if self.transition not in ("linear", "sigmoid"):
            _fail(path + "transition", "must be linear or sigmoid", self.transition)
        _check_positive(self.duration_s, path + "duration_s")
        if self.end_s <= self.start_s:
            _fail(path + "end_s", f"must exceed start_s={self.start_s}", self.end_s)


@dataclass(frozen=True)
class TopologySwitch:
    """A scheduled change of sigma(t) (topology = "switched"): at `at_s` every robot switches
    to `topology` (distributed or leader_follower), led by `leader` (default: the current one)."""

    at_s: Seconds
    topology: str
    leader: int | None = None

    def check(self, path: str, dim: int) -> None:
        if self.topology not in ("distributed", "leader_follower"):
            _fail(path + "topology", "must be distributed or leader_follower", self.topology)
        if self.leader is not None and self.leader < 0:
            _fail(path + "leader", "must be a robot id >= 0", self.leader)


@dataclass(frozen=True)
class Formation:
    """A formation travelling from centre_start to centre_goal (thesis ch. 4), in one of the
    topologies of §2.4 (agents/topology.py)."""

    count: int  # number of robots
    centre_start: Vector  # m
    centre_goal: Vector  # m
    graph: str = "complete"  # complete | ring | edges (then `edges`)
    edges: IdGroups = ()  # explicit formation graph, pairs of robot ids
    shape: ShapeConfig = field(default_factory=ShapeConfig)
    deformation: DeformationConfig = field(default_factory=DeformationConfig)
    morph: MorphConfig = field(default_factory=MorphConfig)
    weight: float = 5.0  # lambda of (4.19), on the predicted edge errors
    horizon_s: float = 0.5  # tau: (4.19) is evaluated on p + v tau + u tau^2 / 2
    tolerance: float = 0.3  # m, epsilon of (4.20), enforced softly
    relaxed_weight: float = 50.0  # lambda on an edge whose error exceeds epsilon
    topology: str = "distributed"  # distributed | leader_follower | hierarchical | switched
    leader: int = 0  # leader_follower, switched: the robot that tracks the goal
    parents: tuple[int, ...] = ()  # hierarchical: each robot's supervisor, -1 for the root
    succession: tuple[int, ...] = ()  # switched: who leads next (first not failed); default all ids
    on_leader_failure: str = "succession"  # switched: succession | distributed
    switches: tuple[TopologySwitch, ...] = ()  # switched: [[formation.switches]] at_s, topology, leader

    def check(self, path: str, dim: int) -> None:
        from hocbf_swarm.geometry import graph as g

        if self.count < 1:
            _fail(path + "count", "must be >= 1", self.count)
        self._check_topology(path)
        _check_len(self.centre_start, dim, path + "centre_start")
        _check_len(self.centre_goal, dim, path + "centre_goal")
        if self.graph not in ("complete", "ring", "edges"):
            _fail(path + "graph", "must be complete, ring or edges", self.graph)
        if self.shape.kind == "points" and len(self.shape.points or ()) != self.count:
            _fail(path + "shape.points", f"needs {self.count} points", self.shape.points)
        try:
            A = g.adjacency(self.count, self.edge_list())
        except ValueError as exc:
            _fail(path + "edges", str(exc), [list(e) for e in self.edges])
        if self.count > 1 and not g.is_connected(A):
            _fail(path + ("edges" if self.graph == "edges" else "graph"),
                  f"the formation graph must be connected (lambda_2 = {g.algebraic_connectivity(A):.3g}, "
                  "Theorem 2.1)", [list(e) for e in self.edge_list()])
        self._warn_if_flexible(path, dim)
        for key in ("weight", "relaxed_weight"):
            if getattr(self, key) < 0:
                _fail(path + key, "must be >= 0", getattr(self, key))
        for key in ("horizon_s", "tolerance"):
            _check_positive(getattr(self, key), path + key)

    def _check_topology(self, path: str) -> None:
        from hocbf_swarm.geometry import graph as g
        from hocbf_swarm.agents.topology import FAILURE_RULES, TOPOLOGIES

        if self.topology not in TOPOLOGIES:
            _fail(path + "topology", f"must be one of {list(TOPOLOGIES)}", self.topology)
        if not 0 <= self.leader < self.count:
            _fail(path + "leader", f"must be a robot id in 0..{self.count - 1}", self.leader)
        if self.topology == "hierarchical":
            if len(self.parents) != self.count:
                _fail(path + "parents", f"needs one supervisor per robot ({self.count}), -1 for the root",
                      list(self.parents))
            try:
                g.tree_levels(self.parents)
            except ValueError as exc:
                _fail(path + "parents", str(exc), list(self.parents))
            if list(self.parents).count(-1) != 1:
                _fail(path + "parents", "must have exactly one root (-1)", list(self.parents))
        elif self.parents:
            _fail(path + "parents", "is for topology = \"hierarchical\"", list(self.parents))
        for j in self.succession:
            if not 0 <= j < self.count:
                _fail(path + "succession", f"ids must be in 0..{self.count - 1}", list(self.succession))
        if len(set(self.succession)) != len(self.succession):
            _fail(path + "succession", "lists a robot twice", list(self.succession))
        if self.on_leader_failure not in FAILURE_RULES:
            _fail(path + "on_leader_failure", f"must be one of {list(FAILURE_RULES)}", self.on_leader_failure)
        if self.topology != "switched" and (self.switches or self.succession):
            _fail(path + ("switches" if self.switches else "succession"), "is for topology = \"switched\"",
                  self.topology)
        for k, s in enumerate(self.switches):
            if s.leader is not None and s.leader >= self.count:
                _fail(f"{path}switches.{k}.leader", f"must be a robot id in 0..{self.count - 1}", s.leader)

    @property
    def initial_leader(self) -> int:
        """The robot that tracks the goal at the start: the hierarchy's root, else `leader`."""
        return list(self.parents).index(-1) if self.topology == "hierarchical" else self.leader

    def tracking_arcs(self) -> list[tuple[int, int]]:
        """The arcs (reference, follower) of the initial structure: leader to every follower,
        or supervisor to robot; the formation graph's edges for the distributed topology."""
        from hocbf_swarm.geometry import graph as g

        if self.topology in ("leader_follower", "switched"):
            return [(self.leader, i) for i in range(self.count) if i != self.leader]
        if self.topology == "hierarchical":
            return g.tree_arcs(self.parents)
        return self.edge_list()

    def _warn_if_flexible(self, path: str, dim: int) -> None:
        """Offsets delta_ij fix a shape on any connected graph, but the same graph with
        distances only ||p_i - p_j|| = ||delta_ij|| fixes it only if the framework is
        infinitesimally rigid (rank 2n - 3, §2.4.3): say so when it is not."""
        from hocbf_swarm.geometry import graph as g
        from hocbf_swarm.geometry.formation import shape_points

        if self.count < 3 or self.shape.kind == "line" or self.topology != "distributed":
            return  # a follower holds a full offset to its reference: rigidity is not the question
        pts = shape_points(self.shape.kind, self.count, self.shape.radius, self.shape.length, self.shape.width,
                           self.shape.height, self.shape.points, self.shape.angle)
        if not g.is_infinitesimally_rigid(pts, self.edge_list()):
            rank = g.rigidity_rank(pts, self.edge_list())
            warnings.warn(f"{path}graph: as a distance-only specification this formation graph is not "
                          f"infinitesimally rigid (rigidity rank {rank} < 2n - 3 = {2 * self.count - 3}); "
                          "the displacement offsets used here still define the shape", stacklevel=2)

    def edge_list(self) -> list[tuple[int, int]]:
        from hocbf_swarm.geometry import graph as g

        if self.graph == "complete":
            return g.complete_edges(self.count)
        if self.graph == "ring":
            return g.ring_edges(self.count)
        return [tuple(e) for e in self.edges]


_CHANNELS = ("share", "sense", "act")


def _check_channels(channels: tuple[str, ...], path: str) -> None:
    for c in channels:
        if c not in _CHANNELS:
            _fail(path, f"channels must be among {list(_CHANNELS)}", list(channels))


def _check_fault_choices(obj: Any, path: str) -> None:
    if getattr(obj, "jitter_distribution", None) not in (None, "uniform", "normal", "pareto"):
        _fail(path + "jitter_distribution", "must be uniform, normal or pareto", obj.jitter_distribution)
    if getattr(obj, "loss_model", None) not in (None, "bernoulli", "gilbert_elliott"):
        _fail(path + "loss_model", "must be bernoulli or gilbert_elliott", obj.loss_model)


@dataclass(frozen=True)
class PartitionConfig:
    start_s: Seconds  # the links are cut from start_s ...
    end_s: Seconds  # ... until end_s (world time)
    groups: IdGroups  # robot ids; links between different groups are cut (-1 is the world)
    channels: tuple[str, ...] = ("share",)

    def check(self, path: str, dim: int) -> None:
        if self.end_s <= self.start_s:
            _fail(path + "end_s", f"must exceed start_s={self.start_s}", self.end_s)
        if len(self.groups) < 2:
            _fail(path + "groups", "needs at least two groups", [list(g) for g in self.groups])
        _check_channels(self.channels, path + "channels")


@dataclass(frozen=True)
class LinkConfig:
    """Faults for one directed link (or all links from `src`, or to `dst`); unset keys
    take the [network] values."""

    src: int | None = None  # sender id (-1 = the world); unset = any
    dst: int | None = None  # receiver id (-1 = the world); unset = any
    channels: tuple[str, ...] | None = None
    delay: Seconds | None = None
    jitter: Seconds | None = None
    jitter_distribution: str | None = None
    loss: Fraction | None = None
    loss_model: str | None = None
    ge_p: Fraction | None = None
    ge_r: Fraction | None = None
    ge_1_h: Fraction | None = None
    ge_1_k: Fraction | None = None
    duplicate: Fraction | None = None
    reorder: Fraction | None = None
    corrupt: Fraction | None = None

    def check(self, path: str, dim: int) -> None:
        if self.channels is not None:
            _check_channels(self.channels, path + "channels")
        _check_fault_choices(self, path)


@dataclass(frozen=True)
class Network:
    """Faults injected on receipt (protocol/faults.py), and how robots know neighbours."""

    delay: Seconds = 0.0  # constant one-way delay
    jitter: Seconds = 0.0  # jitter amplitude (uniform: +-jitter; normal: sigma; pareto: mean)
    jitter_distribution: str = "uniform"  # uniform | normal | pareto
    loss: Fraction = 0.0  # Bernoulli loss probability
    loss_model: str = "bernoulli"  # bernoulli | gilbert_elliott (netem gemodel p r 1-h 1-k)
    ge_p: Fraction = 0.0  # P(good -> bad)
    ge_r: Fraction = 1.0  # P(bad -> good)
    ge_1_h: Fraction = 1.0  # loss probability in the bad state
    ge_1_k: Fraction = 0.0  # loss probability in the good state
    duplicate: Fraction = 0.0
    reorder: Fraction = 0.0  # probability a message skips its delay
    corrupt: Fraction = 0.0  # probability one byte is flipped
    channels: tuple[str, ...] = ("share",)  # where the faults above apply: share, sense, act
    neighbour_states: str = "shared"  # "shared": from peer messages; "sensed": fresh, from the world
    neighbour_timeout: Seconds = 0.5  # a neighbour silent longer is treated by its reachable set
    partitions: tuple[PartitionConfig, ...] = ()
    links: tuple[LinkConfig, ...] = ()
    # Who hears a share (geometry/cells.py): "all" robots, or only those whose grid cells of
    # side share_cell_m lie near the sender's ("cells": deliveries grow with the neighbourhood,
    # not with the swarm); "auto" derives the side from R, the speeds and the delays.
    share_scope: str = "all"
    share_cell_m: Margin = "auto"
    # realtime: Zenoh `express` for sense, act and share (each message written at once, its
    # own system call and router wake-up); false lets Zenoh batch them (less CPU under load:
    # 30 robots, command age p99 109 -> 43 ms, README "Scale")
    express: bool = True

    def check(self, path: str, dim: int) -> None:
        _check_channels(self.channels, path + "channels")
        _check_fault_choices(self, path)
        if self.neighbour_states not in ("shared", "sensed"):
            _fail(path + "neighbour_states", "must be 'shared' or 'sensed'", self.neighbour_states)
        if self.neighbour_timeout <= 0:
            _fail(path + "neighbour_timeout", "must be > 0", self.neighbour_timeout)
        if self.share_scope not in ("all", "cells"):
            _fail(path + "share_scope", "must be 'all' or 'cells'", self.share_scope)
        if self.share_cell_m != "auto" and not self.share_cell_m > 0:
            _fail(path + "share_cell_m", 'must be a cell side > 0 in metres, or "auto"', self.share_cell_m)

    def act_delay_bound_s(self) -> float | None:
        """The longest the network can hold a robot's actuation on its way to the world
        (delay + jitter on every link whose channels include "act"), or None when that is
        unbounded (normal or Pareto jitter). A robot known dead may have commands in flight
        this long (agents/topology.braked_disc)."""
        return self.delay_bound_s("act")

    def delay_bound_s(self, channel: str) -> float | None:
        """The longest the injected faults can hold a message of `channel` (delay + jitter on
        every link that carries it), or None when that is unbounded (normal or Pareto jitter)."""
        bound = 0.0
        configs = [(self.channels, self.delay, self.jitter, self.jitter_distribution)]
        for link in self.links:
            if channel == "act" and link.dst is not None and link.dst != -1:
                continue  # a link to a robot never carries actuation
            configs.append((link.channels if link.channels is not None else self.channels,
                            self.delay if link.delay is None else link.delay,
                            self.jitter if link.jitter is None else link.jitter,
                            link.jitter_distribution or self.jitter_distribution))
        for channels, delay, jitter, distribution in configs:
            if channel not in channels:
                continue
            if jitter > 0 and distribution != "uniform":
                return None
            bound = max(bound, delay + jitter)
        return bound

    def act_faultless(self) -> bool:
        """Whether no fault of the scenario touches actuation (no "act" in the channels of
        [network], its links or its partitions): every command reaches the world at once."""
        return ("act" not in self.channels and all("act" not in (link.channels or self.channels) for link in self.links)
                and all("act" not in part.channels for part in self.partitions))

    def model(self, seed: int):
        """The protocol.faults.NetworkModel this configuration describes."""
        from hocbf_swarm.protocol.faults import Faults, LinkRule, NetworkModel, Partition

        def faults(source: Any, base: Network | None = None) -> Faults:
            def get(key: str) -> Any:
                value = getattr(source, key)
                return getattr(base, key) if value is None and base is not None else value
            return Faults(delay_s=get("delay"), jitter_s=get("jitter"),
                          jitter_distribution=get("jitter_distribution"), loss=get("loss"),
                          loss_model=get("loss_model"), ge_p=get("ge_p"), ge_r=get("ge_r"),
                          ge_1_h=get("ge_1_h"), ge_1_k=get("ge_1_k"), duplicate=get("duplicate"),
                          reorder=get("reorder"), corrupt=get("corrupt"))

        rules = [LinkRule(faults(self), None, None, self.channels)]
        rules += [LinkRule(faults(link, self), link.src, link.dst,
                           link.channels if link.channels is not None else self.channels)
                  for link in self.links]
        partitions = tuple(Partition(p.start_s, p.end_s, p.groups, p.channels) for p in self.partitions)
        return NetworkModel(tuple(rules), partitions, seed)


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
            _fail(path + "mode", "must be 'realtime' or 'lockstep'", self.mode)
        if self.transport not in ("zenoh", "inproc"):
            _fail(path + "transport", "must be 'zenoh' or 'inproc'", self.transport)
        if self.transport == "inproc" and self.mode != "lockstep":
            _fail(path + "transport", "'inproc' runs lockstep only (set time.mode = \"lockstep\"): realtime "
                  "needs processes", self.transport)
        if self.wait not in ("auto", "spin", "sleep"):
            _fail(path + "wait", "must be 'auto', 'spin' or 'sleep'", self.wait)
        if self.deadline_s <= 0:
            _fail(path + "deadline_s", "must be > 0", self.deadline_s)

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
            _fail(path + "mode", "must be 'auth' or 'off'", self.mode)


PROCESS_ACTIONS = ("kill", "stop", "cont")  # SIGKILL, SIGSTOP, SIGCONT


@dataclass(frozen=True)
class ProcessFault:
    """A signal sent to one robot's process at a world time (world/process_faults.py)."""

    robot: int
    at_s: Seconds  # world time; in lockstep the signal goes out before the tick of that step
    action: str  # kill | stop | cont

    def check(self, path: str, dim: int) -> None:
        if isinstance(self.robot, bool) or not isinstance(self.robot, int) or self.robot < 0:
            _fail(path + "robot", "must be a robot id (an integer >= 0)", self.robot)
        if self.action not in PROCESS_ACTIONS:
            _fail(path + "action", f"must be one of {list(PROCESS_ACTIONS)}", self.action)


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
            _fail(path + "robots_per_process", "must be >= 1", self.robots_per_process)


@dataclass(frozen=True)
class Scenario:
    robots: Robots
    workspace: Workspace
    name: str = "unnamed"
    description: str = ""
    dim: int = 2  # 2 or 3
    duration_s: float = 30.0  # simulated (and, in realtime mode, wall-clock) duration
    seed: int = 0
    estimator: str = "last"  # how robot i estimates u_j in (3.41); see agents/estimators.py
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
        from hocbf_swarm.models import config as model_config

        if self.dim not in (2, 3):
            _fail("dim", "must be 2 or 3", self.dim)
        if self.control.barrier != "hocbf":  # braking, backup: closed forms for boxes and circles
            for k, o in enumerate(self.obstacles):
                if o.kind not in ("box", "circle"):
                    _fail(f"obstacles.{k}.kind", f"the {self.control.barrier} barrier knows boxes and circles; "
                          f"a {o.kind} needs control.barrier = \"hocbf\"", o.kind)
        try:
            model_config.check(self.robots, self.n_robots, self.dim, self.control.barrier)
        except model_config.ModelConfigError as err:
            _fail(err.path, err.message, err.value)
        _check_positive(self.duration_s, "duration_s")
        if self.formation is not None and self.formation.topology != "distributed" and not self.all_double_integrators:
            _fail("formation.topology", "leader-follower, hierarchical and switched formations are built for "
                  "double integrators so far", self.formation.topology)
        if self.estimator not in ESTIMATORS:
            _fail("estimator", f"must be one of {sorted(ESTIMATORS)}", self.estimator)
        if self.network.share_scope == "cells":
            self.share_grid()  # its own checks, naming the key
        if self.launch.robots_per_process > 1 and self.faults.process:
            _fail("launch.robots_per_process", "faults.process signals processes: with several robots per "
                  "process one signal would hit all of them (use 1)", self.launch.robots_per_process)
        for k, fault in enumerate(self.faults.process):
            where = f"faults.process.{k}."
            if fault.robot >= self.n_robots:
                _fail(where + "robot", f"must be below the {self.n_robots} robots", fault.robot)
            if not 0 <= fault.at_s < self.duration_s:
                _fail(where + "at_s", f"must be in [0, duration_s={self.duration_s:g})", fault.at_s)

    def share_grid(self):
        """The grid of scoped shares (geometry/cells.py), or None when every robot hears all.

        Cell side s = "auto": (R + v lag) / 2 with a block of 2 cells, v = SPEED_FACTOR x the
        fastest nominal peak speed (a kinematic model's speed bound), lag = 3 control periods
        + the share and sensing delay bounds + SUBSCRIPTION_LAG_S. A set side must satisfy the
        same rule; a robot must cross less than a cell per control period."""
        from hocbf_swarm.geometry import cells

        n = self.network
        if n.share_scope != "cells":
            return None
        cached = self.__dict__.get("_share_grid")
        if cached is not None:  # a frozen scenario's grid does not change; it costs a speed profile
            return cached
        where = "network.share_scope"
        if self.formation is not None:
            _fail(where, "a formation needs its graph's robots heard at any distance: use 'all'", n.share_scope)
        if n.neighbour_states != "shared":
            _fail(where, "cells scope the shared states; with neighbour_states = 'sensed' use 'all'", n.share_scope)
        delays = [n.delay_bound_s(c) for c in ("share", "sense")]
        if None in delays and n.share_cell_m == "auto":
            _fail("network.share_cell_m", "the jitter is unbounded (normal or Pareto): set the cell side", "auto")
        speed = cells.SPEED_FACTOR * self.peak_speed_mps()
        period = 1.0 / self.control.rate_hz
        lag = 3 * period + sum(d or 0.0 for d in delays) + cells.SUBSCRIPTION_LAG_S
        reach = 2
        needed = cells.cell_size_needed(self.robots.sensing_radius, speed, lag, reach)
        size = needed if n.share_cell_m == "auto" else float(n.share_cell_m)
        if size < needed - 1e-12:
            _fail("network.share_cell_m", f"must be >= {needed:.3f} m: {reach} cells must cover R = "
                  f"{self.robots.sensing_radius} m plus {speed:.2f} m/s x {lag:.3f} s of lag", n.share_cell_m)
        if speed * period >= size:
            _fail("network.share_cell_m", f"a robot at {speed:.2f} m/s crosses more than a cell per control "
                  f"period ({speed * period:.3f} m)", size)
        grid = cells.Grid(size, reach, self.dim)
        object.__setattr__(self, "_share_grid", grid)
        return grid

    def peak_speed_mps(self) -> float:
        """The fastest speed any robot reaches on its nominal motion (a double integrator's
        PD (3.43) peak from start to goal; a kinematic model's speed bound)."""
        r, c = self.robots, self.control
        distance = np.linalg.norm(np.asarray(r.goal, dtype=float) - self.starts, axis=1)
        peaks = nominal_speed_profile(distance, c.kp, c.kv, r.u_max).max(axis=1)
        models = self.robot_models()
        return float(max(peaks[i] if m.name == "double_integrator" else m.speed_bound
                         for i, m in enumerate(models)))

    @property
    def n_robots(self) -> int:
        return len(self.robots.start)

    def robot_models(self) -> list:
        """Robot i's model object (models/), for every i."""
        from hocbf_swarm.models import config as model_config

        return model_config.build(self.robots, self.n_robots, self.dim, self.control.polygon_sides)

    @property
    def all_double_integrators(self) -> bool:
        from hocbf_swarm.models import config as model_config

        return set(model_config.model_names(self.robots, self.n_robots)) == {model_config.DOUBLE_INTEGRATOR}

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
        return _plain(dataclasses.asdict(self))


def _plain(value: Any) -> Any:
    """Tuples to lists and None-valued keys dropped, so the dict is valid TOML/JSON input."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items() if v is not None}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def _check_len(vector: Vector | None, dim: int, path: str) -> None:
    if vector is None or len(vector) != dim:
        _fail(path, f"must have {dim} components (dim = {dim})", None if vector is None else list(vector))


def _check_positive(value: float | None, path: str) -> None:
    if value is None or not value > 0:
        _fail(path, "must be > 0", value)


def _coerce(tp: Any, value: Any, path: str, dim: int) -> Any:
    origin = get_origin(tp)
    if origin in (Union, types.UnionType):
        options = [a for a in get_args(tp) if a is not type(None)]
        return None if value is None else _coerce(options[0], value, path, dim)
    if tp is Seconds:
        return parse_seconds(value, path)
    if tp is Fraction:
        return parse_fraction(value, path)
    if tp is Margin:
        return parse_margin(value, path)
    if tp is ModelParams:
        if not isinstance(value, dict) or not all(isinstance(v, dict) for v in value.values()):
            _fail(path, "must be a table of tables: [robots.model_params.<model>]", value)
        return ModelParams({k: dict(v) for k, v in value.items()})
    if tp is bool:
        if not isinstance(value, bool):
            _fail(path, "must be true or false", value)
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            _fail(path, "must be an integer", value)
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            _fail(path, "must be a number", value)
        if not math.isfinite(value):
            _fail(path, "must be finite", value)
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            _fail(path, "must be a string", value)
        return value
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            _fail(path, "must be an array", value)
        item_type = get_args(tp)[0]
        return tuple(_coerce(item_type, v, f"{path}.{i}", dim) for i, v in enumerate(value))
    if dataclasses.is_dataclass(tp):
        return _build(tp, value, path + ".", dim)
    raise TypeError(f"unsupported scenario field type {tp!r} at {path}")  # a bug, not input


def _build(cls: type, data: Any, prefix: str, dim: int) -> Any:
    where = prefix.rstrip(".") or "scenario"
    if not isinstance(data, dict):
        _fail(where, "must be a table", data)
    hints = get_type_hints(cls)
    names = [f.name for f in fields(cls)]
    for key in data:
        if key not in names:
            _fail(prefix + key, f"unknown key; known keys here: {', '.join(names)}", data[key])
    kwargs = {}
    for f in fields(cls):
        if f.name in data:
            kwargs[f.name] = _coerce(hints[f.name], data[f.name], prefix + f.name, dim)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            _fail(prefix + f.name, "missing required key")
    obj = cls(**kwargs)
    obj.check(prefix, dim)
    return obj


def from_dict(data: dict[str, Any]) -> Scenario:
    """Validate a scenario tree (as read from TOML or JSON) into a `Scenario`."""
    dim = data.get("dim", 2)
    if isinstance(dim, bool) or dim not in (2, 3):
        _fail("dim", "must be 2 or 3", dim)
    if isinstance(data.get("formation"), dict):
        data = _with_formation_slots(data, dim)
    scenario = _build(Scenario, data, "", dim)
    _check_clear(scenario, scenario.starts, "start")
    _check_clear(scenario, np.asarray(scenario.robots.goal, dtype=float), "goal")
    if scenario.robots.start_jitter > 0:
        _check_apart(tuple(map(tuple, scenario.starts)), scenario.robots.d_safe, "robots.start_jitter",
                     f"start (jittered with seed={scenario.seed})")
    _warn_if_blind(scenario)
    return scenario


def _with_formation_slots(data: dict[str, Any], dim: int) -> dict[str, Any]:
    """Fill robots.start / robots.goal from [formation] when the file leaves them out: the
    shape at the start centre, and the final shape (deformed and morphed) at the goal."""
    from hocbf_swarm.geometry.formation import formation_slots

    formation = _build(Formation, data["formation"], "formation.", dim)
    robots = dict(data.get("robots", {}))
    if "start" not in robots:
        robots["start"] = (np.asarray(formation.centre_start) + formation_slots(formation, 0.0, dim)).tolist()
    if "goal" not in robots:
        end = float(data.get("duration_s", 30.0))
        robots["goal"] = (np.asarray(formation.centre_goal) + formation_slots(formation, end, dim)).tolist()
    if len(robots["start"]) != formation.count:
        _fail("formation.count", f"robots.start has {len(robots['start'])} robots", formation.count)
    return {**data, "robots": robots}


def _check_clear(s: Scenario, p: np.ndarray, key: str) -> None:
    """Starts must lie strictly inside the safe set, or no HOCBF can hold (Theorem 3.4), and
    goals too, or a robot is sent where it may not go. Positions outside the workspace are
    refused even without walls: the world's records and figures are drawn over it."""
    jitter = " (after robots.start_jitter)" if key == "start" and s.robots.start_jitter > 0 else ""
    lower, upper = np.asarray(s.workspace.lower), np.asarray(s.workspace.upper)
    for i in np.nonzero(np.any((p < lower) | (p > upper), axis=1))[0]:
        _fail(f"robots.{key}.{i}", f"is outside the workspace {list(lower)} - {list(upper)}{jitter}",
              p[i].round(4).tolist())
    h_obs = obstacle_h(p, s.obstacles, s.robots.r_safe)
    for i, k in zip(*np.nonzero(h_obs <= 0)):
        _fail(f"robots.{key}.{i}", f"is within r_safe={s.robots.r_safe} of obstacles.{k}{jitter}",
              p[i].round(4).tolist())
    if s.workspace.walls:
        h_wall = wall_h(p, lower, upper, s.robots.r_safe)
        for i, _ in zip(*np.nonzero(h_wall <= 0)):
            _fail(f"robots.{key}.{i}", f"is within r_safe={s.robots.r_safe} of a workspace wall{jitter}",
                  p[i].round(4).tolist())


def nominal_speed_profile(distance_m: np.ndarray, kp: float, kv: float, u_max: float,
                          dt_s: float = 0.01, horizon_s: float = 60.0) -> np.ndarray:
    """Speeds (N, T) of free robots driven by the PD law (3.43), saturated at u_max, from rest
    towards goals `distance_m` away along straight lines (exact ZOH steps of dt_s)."""
    x = np.asarray(distance_m, dtype=float).copy()
    v = np.zeros_like(x)
    out = np.empty((len(x), int(horizon_s / dt_s)))
    for k in range(out.shape[1]):
        u = np.clip(kp * x - kv * v, -u_max, u_max)  # x is the distance still to go
        x, v = x - v * dt_s - 0.5 * u * dt_s**2, v + u * dt_s
        out[:, k] = v
    return out


MAX_PAIRS_FOR_PROFILES = 5000  # beyond this the rule uses the two fastest robots head-on
PAIRS_PER_CHUNK = 64  # pairs of speed profiles held at once (64 x 6000 floats: 3 MB)


def sensing_radius_needed(s: Scenario) -> tuple[float, float]:
    """(R needed, closing speed). The fastest closing speed v_c of any two robots on their
    nominal straight-line motions (each PD (3.43) from its start to its goal, started
    together) must leave room to brake once they see each other:

        R >= d_safe + margin + v_c (T + delay) + v_c^2 / (2 (alpha_i + alpha_j)),

    T the control period (a step passes before a robot reacts), `delay` the network's
    configured delay plus jitter (what is heard is that old), alpha the braking capability
    (the inscribed radius of the input polygon). Avoidance manoeuvres are not in the nominal
    motion; the rule is a floor, stated in the README."""
    r, c = s.robots, s.control
    n = s.n_robots
    if n < 2:
        return 0.0, 0.0
    delta = np.asarray(r.goal, dtype=float) - s.starts
    distance = np.linalg.norm(delta, axis=1)
    direction = delta / np.maximum(distance, 1e-12)[:, None]
    speed = nominal_speed_profile(distance, c.kp, c.kv, r.u_max)
    if n * (n - 1) // 2 <= MAX_PAIRS_FOR_PROFILES:
        i, j = np.triu_indices(n, k=1)
        dot = np.einsum("kd,kd->k", direction[i], direction[j])[:, None]
        closing = 0.0
        for k in range(0, len(i), PAIRS_PER_CHUNK):  # (pairs x time) in chunks: memory stays small
            first, second = i[k:k + PAIRS_PER_CHUNK], j[k:k + PAIRS_PER_CHUNK]
            rel2 = (speed[first] ** 2 + speed[second] ** 2
                    - 2.0 * dot[k:k + PAIRS_PER_CHUNK] * speed[first] * speed[second])
            closing = max(closing, float(np.sqrt(max(float(rel2.max()), 0.0))))
    else:
        peak = np.sort(speed.max(axis=1))
        closing = float(peak[-1] + peak[-2])
    alpha = r.u_max * math.cos(math.pi / c.polygon_sides) if s.dim == 2 else r.u_max
    margin = c.margin if isinstance(c.margin, float) else 0.0
    reaction = 1.0 / c.rate_hz + s.network.delay + s.network.jitter
    if not s.all_double_integrators:
        return _needed_with_models(s, speed.max(axis=1), alpha, margin, reaction)
    return r.d_safe + margin + closing * reaction + closing**2 / (4.0 * alpha), closing


def _needed_with_models(s: Scenario, di_peaks: np.ndarray, alpha: float, margin: float,
                        reaction: float) -> tuple[float, float]:
    """The same floor for robot models (models/): the two fastest robots head-on at their
    speed limits (a double integrator at its nominal peak), braking at the two weakest
    capabilities (a kinematic robot stops at once), the safety distance grown by the two
    largest output offsets."""
    models = s.robot_models()
    caps = np.array([di_peaks[i] if m.name == "double_integrator" else m.speed_bound for i, m in enumerate(models)])
    brakes = np.sort([alpha if m.name == "double_integrator" else m.braking_accel for m in models])
    offsets = np.sort([m.output_offset_m for m in models])
    closing = float(np.sort(caps)[-2:].sum())
    brake = closing**2 / (2.0 * float(brakes[:2].sum())) if np.isfinite(brakes[:2]).all() else 0.0
    return s.robots.d_safe + float(offsets[-2:].sum()) + margin + closing * reaction + brake, closing


def _warn_if_blind(s: Scenario) -> None:
    if not s.control.inter_robot:
        return
    needed, closing = sensing_radius_needed(s)
    if s.robots.sensing_radius < needed:
        warnings.warn(
            f"robots.sensing_radius={s.robots.sensing_radius} m is below the {needed:.2f} m that two robots "
            f"closing head-on at their nominal peak speeds ({closing:.2f} m/s) need to brake in time; a "
            "neighbour first seen nearer may be unavoidable (the rule: README, 'Safety in crowds')",
            ScenarioWarning, stacklevel=3)


def read_file(path: str | Path) -> dict[str, Any]:
    """Read a scenario tree from TOML (or JSON, as written into run directories)."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read scenario file ({exc.strerror})") from None
    try:
        return json.loads(text) if path.suffix == ".json" else tomllib.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as exc:
        raise ScenarioError(f"{path}: not valid {path.suffix.lstrip('.').upper() or 'TOML'}: {exc}") from None


def builtin_path(name: str) -> Path:
    return Path(str(resources.files("hocbf_swarm.scenarios").joinpath(f"{name}.toml")))


def apply_overrides(data: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Apply `KEY=VALUE` overrides by dotted path; numeric parts index arrays."""
    data = copy.deepcopy(data)
    for item in overrides:
        if "=" not in item:
            raise ScenarioError(f"--set {item!r}: expected KEY=VALUE")
        key, raw = item.split("=", 1)
        key = key.strip()
        parts = key.split(".")
        if not key or not all(parts):
            raise ScenarioError(f"--set {item!r}: bad key {key!r}")
        value = _parse_value(raw.strip())
        node: Any = data
        for depth, part in enumerate(parts[:-1]):
            node = _child(node, part, ".".join(parts[: depth + 1]), create=True)
        last = parts[-1]
        if isinstance(node, list):
            index = _index(node, last, key)
            node[index] = value
        elif isinstance(node, dict):
            node[last] = value
        else:
            raise ScenarioError(f"--set {key}: {'.'.join(parts[:-1])} is not a table")
    return data


def _child(node: Any, part: str, path: str, create: bool) -> Any:
    if isinstance(node, list):
        return node[_index(node, part, path)]
    if not isinstance(node, dict):
        raise ScenarioError(f"--set {path}: parent is not a table")
    if part not in node and create:
        node[part] = {}
    return node[part]


def _index(node: list, part: str, path: str) -> int:
    if not part.isdigit() or int(part) >= len(node):
        raise ScenarioError(f"--set {path}: index {part!r} out of range (the array has {len(node)} items)")
    return int(part)


def _parse_value(raw: str) -> Any:
    try:
        return tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        return raw


def load(source: str | Path | None = None, overrides: list[str] | None = None) -> Scenario:
    """Load a scenario file (or the built-in default when `source` is None), apply
    overrides, validate. A bare name such as `crossing` finds a built-in scenario."""
    if source is None:
        path = builtin_path(DEFAULT_SCENARIO)
    else:
        path = Path(source)
        if not path.exists() and builtin_path(str(source)).exists():
            path = builtin_path(str(source))
    data = read_file(path)
    return from_dict(apply_overrides(data, overrides or []))
