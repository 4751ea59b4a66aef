"""Monitors on the true states, fed once per physics step; pure apart from their tallies.

SafetyMonitor: min h_ij over pairs (3.29), min h over obstacles (3.39) and walls, steps and
time with any violation (h < 0), and collision events: a robot pair closer than d_safe, or
a robot closer than r_safe to an obstacle or wall, counted once per contact episode. An
episode ends only when h has recovered to `REARM_FRACTION` of the safety distance squared,
so a robot grazing h = 0 for a while is one collision, not hundreds.
It also tracks distance to goal and time to goal, control effort and input-bound breaches.

AssumptionMonitor: for each actuation of robot i, the error ||u_j - u_hat_j|| between the
input j really had applied at that moment and the estimate i used in (3.41), in constant memory.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from hocbf_swarm.geometry.obstacles import ObstacleArrays, obstacle_h, pair_h, wall_h
from hocbf_swarm.protocol.messages import Reports
from hocbf_swarm.protocol.stats import LogHistogram
from hocbf_swarm.spec import Scenario

Array = npt.NDArray[np.float64]
MAX_EVENTS = 200
REARM_FRACTION = 0.01


@dataclass(frozen=True)
class StepSafety:
    min_h_robot: float
    min_h_obstacle: float
    min_h_wall: float


@dataclass
class SafetyMonitor:
    n: int
    d_safe: float
    r_safe: float
    u_max: float
    goals: Array
    goal_tolerance: float
    obstacles: ObstacleArrays
    lower: Array
    upper: Array
    walls: bool
    dt_s: float
    min_h_robot: float = np.inf
    min_h_obstacle: float = np.inf
    min_h_wall: float = np.inf
    violation_steps: int = 0
    steps: int = 0
    input_bound_breaches: int = 0
    events: list[dict] = field(default_factory=list)
    robot_collisions: int = 0
    obstacle_collisions: int = 0
    wall_collisions: int = 0

    def __post_init__(self) -> None:
        self._pair_i, self._pair_j = np.triu_indices(self.n, k=1)
        self._in_pair = np.zeros(len(self._pair_i), dtype=bool)
        self._in_obs = np.zeros((self.n, len(self.obstacles)), dtype=bool)
        self._in_wall = np.zeros((self.n, 2 * len(self.lower)), dtype=bool)
        self.goal_since = np.full(self.n, np.nan)  # time of the last entry into the goal ball
        # Below this lowest re-arm level (robot pairs, or obstacles and walls) a contact may
        # begin or go on; above it with no episode open, `_contacts` would change nothing.
        self._rearm_min = REARM_FRACTION * min(self.d_safe, max(self.r_safe, 1e-3)) ** 2
        self.effort_integral = np.zeros(self.n)  # int ||u||^2 dt

    @classmethod
    def for_scenario(cls, s: Scenario) -> SafetyMonitor:
        return cls(
            n=s.n_robots, d_safe=s.robots.d_safe, r_safe=s.robots.r_safe, u_max=s.robots.u_max,
            goals=np.asarray(s.robots.goal, dtype=float), goal_tolerance=s.robots.goal_tolerance,
            obstacles=ObstacleArrays.from_obstacles(s.obstacles, s.dim),
            lower=np.asarray(s.workspace.lower, dtype=float),
            upper=np.asarray(s.workspace.upper, dtype=float),
            walls=s.workspace.walls, dt_s=s.world.physics_dt_s,
        )

    def observe(self, t: float, p: Array, u: Array, admissible: Array | None = None) -> StepSafety:
        """Check the true positions p (N, d) at time t; u (N, d) is the input held from t, as
        the safety output's acceleration y'' (the input itself for a double integrator), whose
        norm the control effort integrates. `admissible` (N,): whether each robot's own input
        lies in its model's input set (a breach where not); without it, ||u|| <= u_max is the
        bound checked (a record replayed by `swarm summarize`)."""
        h_pair = pair_h(p, self.d_safe)
        h_obs = obstacle_h(p, self.obstacles, self.r_safe) if len(self.obstacles) else np.zeros((self.n, 0))
        h_wall = wall_h(p, self.lower, self.upper, self.r_safe) if self.walls else np.zeros((self.n, 0))
        step = StepSafety(
            float(h_pair.min()) if h_pair.size else np.inf,
            float(h_obs.min()) if h_obs.size else np.inf,
            float(h_wall.min()) if h_wall.size else np.inf,
        )
        self.min_h_robot = min(self.min_h_robot, step.min_h_robot)
        self.min_h_obstacle = min(self.min_h_obstacle, step.min_h_obstacle)
        self.min_h_wall = min(self.min_h_wall, step.min_h_wall)
        self.steps += 1
        lowest = min(step.min_h_robot, step.min_h_obstacle, step.min_h_wall)
        if lowest < 0:
            self.violation_steps += 1
        if lowest < self._rearm_min or self._in_contact():
            self._contacts(t, h_pair, h_obs, h_wall)  # nothing to book while every h is past its re-arm level
        self._goals(t, p)
        norms = _row_norms(u)
        self.effort_integral += norms**2 * self.dt_s
        self.input_bound_breaches += self._breaches(norms, admissible)
        return step

    def _breaches(self, norms: Array, admissible: Array | None) -> int:
        if admissible is not None:
            return int(np.count_nonzero(~admissible))
        return int(np.count_nonzero(norms > self.u_max * (1 + 1e-9)))

    def observe_batch(self, ts: Array, P: Array, u: Array,
                      admissible: Array | None = None) -> tuple[Array, Array, Array]:
        """`observe` for T consecutive physics steps with one held input u: positions P of
        shape (T, N, d) at times ts (T,). Returns the per-step min h (robot, obstacle, wall)."""
        T = len(ts)
        h_pair = pair_h(P, self.d_safe)
        h_obs = obstacle_h(P, self.obstacles, self.r_safe) if len(self.obstacles) else np.zeros((T, self.n, 0))
        h_wall = wall_h(P, self.lower, self.upper, self.r_safe) if self.walls else np.zeros((T, self.n, 0))
        inf = np.full(T, np.inf)
        mins = (h_pair.min(axis=1) if h_pair.shape[1] else inf,
                h_obs.reshape(T, -1).min(axis=1) if h_obs.size else inf,
                h_wall.reshape(T, -1).min(axis=1) if h_wall.size else inf)
        self.min_h_robot = min(self.min_h_robot, float(mins[0].min()))
        self.min_h_obstacle = min(self.min_h_obstacle, float(mins[1].min()))
        self.min_h_wall = min(self.min_h_wall, float(mins[2].min()))
        self.steps += T
        self.violation_steps += int(np.count_nonzero(np.minimum(np.minimum(mins[0], mins[1]), mins[2]) < 0))
        if min(m.min() for m in mins) < self._rearm_min or self._in_contact():
            for k in range(T):  # contact bookkeeping is sequential; needed only near contact
                self._contacts(float(ts[k]), h_pair[k], h_obs[k], h_wall[k])
        dist = np.linalg.norm(P - self.goals, axis=2)
        if np.any(dist <= self.goal_tolerance) or not np.all(np.isnan(self.goal_since)):
            self._goals_over(ts, dist <= self.goal_tolerance)
        norms = _row_norms(u)
        self.effort_integral += norms**2 * self.dt_s * T
        self.input_bound_breaches += T * self._breaches(norms, admissible)
        return mins

    def _in_contact(self) -> bool:
        """Whether any contact episode is open (it ends once h is back past its re-arm level)."""
        return bool(self._in_pair.any() or self._in_obs.any() or self._in_wall.any())

    def _contacts(self, t: float, h_pair: Array, h_obs: Array, h_wall: Array) -> None:
        rearm_pair = REARM_FRACTION * self.d_safe**2
        rearm_obs = REARM_FRACTION * max(self.r_safe, 1e-3) ** 2
        new = (h_pair < 0) & ~self._in_pair
        for k in np.nonzero(new)[0]:
            self.robot_collisions += 1
            self._event(t, "robot", int(self._pair_i[k]), int(self._pair_j[k]), float(h_pair[k]))
        self._in_pair = (self._in_pair | new) & (h_pair < rearm_pair)
        if h_obs.size:
            new = (h_obs < 0) & ~self._in_obs
            for i, k in zip(*np.nonzero(new)):
                self.obstacle_collisions += 1
                self._event(t, "obstacle", int(i), int(k), float(h_obs[i, k]))
            self._in_obs = (self._in_obs | new) & (h_obs < rearm_obs)
        if h_wall.size:
            new = (h_wall < 0) & ~self._in_wall
            for i, k in zip(*np.nonzero(new)):
                self.wall_collisions += 1
                self._event(t, "wall", int(i), int(k), float(h_wall[i, k]))
            self._in_wall = (self._in_wall | new) & (h_wall < rearm_obs)

    def _event(self, t: float, kind: str, i: int, other: int, h: float) -> None:
        if len(self.events) < MAX_EVENTS:
            self.events.append({"t_s": round(t, 4), "kind": kind, "robot": i, "other": other, "h": h})

    def _goals_over(self, ts: Array, inside: Array) -> None:
        """`_goals` at each of T steps in turn, at once: inside (T, N). A robot inside at the
        last step has been since the first step of its last run inside (since before the
        batch, if that run began before it); one outside at the last step, not at all."""
        T = len(ts)
        outside = ~inside
        last_out = np.where(outside.any(axis=0), T - 1 - np.argmax(outside[::-1], axis=0), -1)  # (N,)
        since = np.where(last_out >= 0, ts[np.minimum(last_out + 1, T - 1)],
                         np.where(np.isnan(self.goal_since), ts[0], self.goal_since))
        self.goal_since = np.where(inside[-1], since, np.nan)

    def _goals(self, t: float, p: Array) -> None:
        inside = _row_norms(p - self.goals) <= self.goal_tolerance
        self.goal_since = np.where(inside, np.where(np.isnan(self.goal_since), t, self.goal_since), np.nan)

    @property
    def collisions(self) -> int:
        return self.robot_collisions + self.obstacle_collisions + self.wall_collisions

    @property
    def violation_time_s(self) -> float:
        return self.violation_steps * self.dt_s


def _row_norms(a: Array) -> Array:
    """np.linalg.norm(a, axis=1) of a real (N, d) array, the same arithmetic (its sum of squares
    by np.add.reduce, then the square root) without its checks: the monitor asks it every step."""
    return np.sqrt(np.add.reduce(a * a, axis=1))


class AssumptionMonitor:
    """Errors ||u_j - u_hat_j|| of the estimates used in (3.41), against the world's truth.

    In constant memory: quantiles come from log-spaced histograms (to within 3.7 %; the max is
    exact), and the rows (t, i, j, error, age) wait in `pending` only until the recorder
    writes them out with the next part of the time series."""

    def __init__(self) -> None:
        self.errors = LogHistogram(1e-6, 1e2)
        self.ages = LogHistogram(1e-4, 1e2)
        self.pending: list[tuple[float, int, int, float, float]] = []

    def observe(self, t: float, i: int, assumed, applied: Array) -> None:
        """Robot i's actuation at t assumed `assumed` (its `Assumed` list) of its neighbours,
        whose inputs were `applied` (N, d)."""
        self.observe_many(t, [(i, assumed)], applied)

    def observe_many(self, t: float, commands: list[tuple[int, tuple]], applied: Array) -> None:
        """`observe` of the actuations applied together at t, (robot, assumed) each, in one
        array pass over all their neighbours (the rows in the order of the commands)."""
        n = len(applied)
        owner_list: list[int] = []
        id_list: list[int] = []
        age_list: list[float] = []
        blocks = []
        for i, assumed in commands:
            r = Reports.of(assumed)
            if r.ids:
                owner_list += [i] * len(r.ids)
                id_list += r.ids
                age_list += r.age_s
                blocks.append(r.u_hat)
        if not id_list:
            return
        owners, ids = np.array(owner_list, dtype=np.int64), np.array(id_list, dtype=np.int64)
        u_hats, ages = np.concatenate(blocks), np.array(age_list, dtype=float)
        keep = (ids >= 0) & (ids < n) & (ids != owners)  # the world's own checks refuse the others
        if not keep.all():
            owners, ids, u_hats, ages = owners[keep], ids[keep], u_hats[keep], ages[keep]
            if not len(ids):
                return
        diff = applied[ids] - u_hats
        errors = np.sqrt(np.einsum("kd,kd->k", diff, diff))  # row by row: as one command's alone
        self.errors.add_many(errors)
        self.ages.add_many(ages)
        self.pending.extend(zip([t] * len(ids), owners.tolist(), ids.tolist(), errors.tolist(), ages.tolist()))

    def take_rows(self) -> list[tuple[float, int, int, float, float]]:
        rows, self.pending = self.pending, []
        return rows

    def summary(self) -> dict[str, float | int | None]:
        e = self.errors
        if e.count == 0:
            return {"samples": 0, "p50": None, "p95": None, "max": None}
        return {"samples": e.count, "p50": e.quantile(0.5), "p95": e.quantile(0.95), "max": e.max}

    def age_summary(self) -> dict[str, float | None]:
        a = self.ages
        if a.count == 0:
            return {"p50": None, "p95": None, "max": None}
        return {"p50": a.quantile(0.5), "p95": a.quantile(0.95), "max": a.max}
