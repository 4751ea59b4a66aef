"""What a scenario implies physically: the sensing-radius rule and the grid of scoped shares.

Both depend on how fast the robots will go, which their models say (each model's
`nominal_speed_profile` and `braking_accel`), so they live here, above the spec and beside
the models, and are computed once per scenario object (`derived`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from hocbf_swarm.geometry import cells
from hocbf_swarm.models.config import robot_models
from hocbf_swarm.spec import Scenario
from hocbf_swarm.spec.units import fail

MAX_PAIRS_FOR_PROFILES = 5000  # beyond this the rule uses the two fastest robots head-on
PAIRS_PER_CHUNK = 64  # pairs of speed profiles held at once (64 x 6000 floats: 3 MB)


def derived(s: Scenario, key: str, compute: Callable[[], Any]) -> Any:
    """A quantity derived from a (frozen) scenario, computed at its first use and kept with it."""
    cache = s.__dict__.setdefault("_derived", {})
    if key not in cache:
        cache[key] = compute()
    return cache[key]


def max_safe_speed(radius_m: float, clearance_m: float, reaction_s: float, age_s: float, alpha: float,
                   u_max: float) -> float:
    """The largest speed v at which two robots, each at most v fast, that first come within
    `radius_m` of each other can both still brake to rest `clearance_m` apart, or 0 if none:

        R - 2 v t_r - v^2 / alpha  >=  D + v a + u a^2 / 2 + u a (v + u a) / alpha

    t_r the reaction time (a control period plus the share delay bound: the distance closed
    before the first input that knows the other), alpha the weaker braking capability, D the
    clearance; the right side adds what a state of age a (the share's age when its input is
    replaced) may hide, the bound of agents/margins.py for a state as received: |v| a + u a^2/2
    in position and u a in velocity, which moves the braking path by u a (v + u a) / alpha.
    Head-on is the worst case (the braking paths end at most v^2/alpha nearer than they start,
    whatever the directions). alpha = inf: robots that stop at once (no v^2 / alpha terms)."""
    b = 2.0 * reaction_s + age_s
    c = clearance_m + 0.5 * u_max * age_s * age_s - radius_m
    if math.isfinite(alpha):
        a_coef = 1.0 / alpha
        b += u_max * age_s / alpha
        c += (u_max * age_s) ** 2 / alpha
        if c >= 0.0:
            return 0.0
        return (-b + math.sqrt(b * b - 4.0 * a_coef * c)) / (2.0 * a_coef)
    return max(0.0, -c / b)


def backup_sampling_margin_m(period_s: float, accel_bound: float, alpha: float, jerk_bound: float = 0.0) -> float:
    """The backup barrier's sampling margin at one end of a pair (agents/barriers/backup.py): the
    linearisation in u_i leaves out at most 3 (T (u_max + alpha))^2 / (4 alpha), and the
    sampled braking stops up to alpha T^2 / 8 beyond the continuous stop point; an output whose
    y'' turns under a held input (the dynamic unicycle's, at most `jerk_bound` m/s^3) strays
    up to jerk_bound T^3 / 6 from where a held y'' would take it (0 for a double integrator)."""
    T = period_s
    margin = 3.0 * (T * (accel_bound + alpha)) ** 2 / (4.0 * alpha) + alpha * T**2 / 8
    return margin + jerk_bound * T**3 / 6 if jerk_bound else margin


def speed_limit_mps(s: Scenario) -> float | None:
    """`control.speed_limit` in m/s (None: "off"). "auto": `max_safe_speed` for the swarm's
    weakest brakes, largest acceleration bound and largest two output offsets, the clearance
    d_safe + offsets + margin (with `control.margin = "auto"`, the backup barrier's pair
    sampling margin, the largest of the built-in barriers'), the reaction time T + the share
    delay bound, and the age T + the delay bound + T. Refused, naming the numbers, when the
    delay is unbounded or no positive speed is safe."""
    c = s.control
    if c.speed_limit == "off":
        return None
    if c.speed_limit != "auto":
        return float(c.speed_limit)

    def compute() -> float:
        models = robot_models(s)
        alpha = min(m.braking_accel for m in models)
        u = max(m.accel_bound for m in models)
        offsets = sorted(m.output_offset_m for m in models)[-2:]
        T = s.control_period_s
        if isinstance(c.margin, float):
            margin = c.margin
        elif math.isfinite(alpha):
            jerk = max(float(getattr(m, "output_jerk_bound", 0.0)) for m in models)
            margin = 2.0 * backup_sampling_margin_m(T, u, alpha, jerk)
        else:
            margin = 0.0
        delay = s.network.delay_bound_s("share")
        if delay is None:
            fail("control.speed_limit", "auto needs a bounded share delay; the jitter is unbounded (normal or "
                 "Pareto): set a speed", c.speed_limit)
        clearance = s.robots.d_safe + sum(offsets) + margin
        limit = max_safe_speed(s.robots.sensing_radius, clearance, T + delay, delay + 2.0 * T, alpha, u)
        if limit <= 0.0:
            fail("control.speed_limit", f"no speed is safe: robots first seen at R = {s.robots.sensing_radius} m "
                 f"must brake {clearance:.3f} m apart with {delay + 2 * T:.3f} s old knowledge; raise "
                 "robots.sensing_radius", c.speed_limit)
        return limit
    return derived(s, "speed_limit", compute)


def speed_profiles(s: Scenario) -> np.ndarray:
    """Speeds (N, T) of every robot on its nominal straight-line motion from start to goal,
    started together (each model's `nominal_speed_profile`), capped by `control.speed_limit`."""
    def compute() -> np.ndarray:
        distance = np.linalg.norm(np.asarray(s.robots.goal, dtype=float) - s.starts, axis=1)
        models = robot_models(s)
        groups: dict[int, list[int]] = {}
        for i, m in enumerate(models):  # robots of one model object share one vectorised profile
            groups.setdefault(id(m), []).append(i)
        parts = {tuple(idx): models[idx[0]].nominal_speed_profile(distance[idx], s.control)
                 for idx in groups.values()}
        out = np.empty((s.n_robots, max(part.shape[1] for part in parts.values())))
        for idx, part in parts.items():
            out[list(idx)] = part  # a constant profile (one column) fills its rows
        limit = speed_limit_mps(s)
        return out if limit is None else np.minimum(out, limit)
    return derived(s, "speed_profiles", compute)


def peak_speed_mps(s: Scenario) -> float:
    """The fastest speed any robot reaches on its nominal motion."""
    return float(speed_profiles(s).max())


def sensing_radius_needed(s: Scenario) -> tuple[float, float]:
    """(R needed, closing speed). The fastest closing speed v_c of two robots i, j on their
    nominal straight-line motions must leave room to brake once they see each other:

        R >= d_safe + l_i + l_j + margin + v_c (T + delay) + v_c^2 / (2 (alpha_i + alpha_j)),

    T the control period (a step passes before a robot reacts), `delay` the network's
    configured delay plus jitter (what is heard is that old), alpha a model's braking
    capability (the double integrator's: the inscribed radius of its input polygon; a
    kinematic robot stops at once), l its output offset (models/base.py). The largest over all
    pairs; beyond MAX_PAIRS_FOR_PROFILES pairs, the two fastest robots head-on with the two
    weakest brakes and largest offsets. Avoidance manoeuvres are not in the nominal motion:
    the rule is a floor, stated in docs/crowds.md."""
    r, c = s.robots, s.control
    n = s.n_robots
    if n < 2:
        return 0.0, 0.0
    models = robot_models(s)
    delta = np.asarray(r.goal, dtype=float) - s.starts
    direction = delta / np.maximum(np.linalg.norm(delta, axis=1), 1e-12)[:, None]
    speed = speed_profiles(s)
    brakes = np.array([m.braking_accel for m in models])
    offsets = np.array([m.output_offset_m for m in models])
    margin = c.margin if isinstance(c.margin, float) else 0.0
    reaction = 1.0 / c.rate_hz + s.network.delay + s.network.jitter

    def needed(closing: np.ndarray, brake_sum: np.ndarray, offset_sum: np.ndarray) -> np.ndarray:
        stop = np.where(np.isfinite(brake_sum), closing**2 / (2.0 * brake_sum), 0.0)
        return r.d_safe + offset_sum + margin + closing * reaction + stop

    if n * (n - 1) // 2 > MAX_PAIRS_FOR_PROFILES:
        peak = np.sort(speed.max(axis=1))
        closing = float(peak[-1] + peak[-2])
        value = needed(np.array([closing]), np.array([np.sort(brakes)[:2].sum()]),
                       np.array([np.sort(offsets)[-2:].sum()]))
        return float(value[0]), closing
    i, j = np.triu_indices(n, k=1)
    dot = np.einsum("kd,kd->k", direction[i], direction[j])[:, None]
    best, best_closing = -np.inf, 0.0
    for k in range(0, len(i), PAIRS_PER_CHUNK):  # (pairs x time) in chunks: memory stays small
        first, second = i[k:k + PAIRS_PER_CHUNK], j[k:k + PAIRS_PER_CHUNK]
        rel2 = (speed[first] ** 2 + speed[second] ** 2
                - 2.0 * dot[k:k + PAIRS_PER_CHUNK] * speed[first] * speed[second])
        closing = np.sqrt(np.maximum(rel2.max(axis=1), 0.0))
        value = needed(closing, brakes[first] + brakes[second], offsets[first] + offsets[second])
        top = int(np.argmax(value))
        if value[top] > best:
            best, best_closing = float(value[top]), float(closing[top])
    return best, best_closing


def share_grid(s: Scenario) -> cells.Grid | None:
    """The grid of scoped shares (geometry/cells.py), or None when every robot hears all.

    Cell side s = "auto": (R + v lag) / 2 with a block of 2 cells, v = SPEED_FACTOR x the
    fastest nominal peak speed (a kinematic model's speed bound), lag = 3 control periods
    + the share and sensing delay bounds + SUBSCRIPTION_LAG_S. A set side must satisfy the
    same rule; a robot must cross less than a cell per control period. Refusals name the key."""
    n = s.network
    if n.share_scope != "cells":
        return None

    def compute() -> cells.Grid:
        delays = [n.delay_bound_s(c) for c in ("share", "sense")]
        if None in delays and n.share_cell_m == "auto":
            fail("network.share_cell_m", "the jitter is unbounded (normal or Pareto): set the cell side", "auto")
        speed = cells.SPEED_FACTOR * peak_speed_mps(s)
        period = s.control_period_s
        lag = 3 * period + sum(d or 0.0 for d in delays) + cells.SUBSCRIPTION_LAG_S
        reach = 2
        needed = cells.cell_size_needed(s.robots.sensing_radius, speed, lag, reach)
        size = needed if n.share_cell_m == "auto" else float(n.share_cell_m)
        if size < needed - 1e-12:
            fail("network.share_cell_m", f"must be >= {needed:.3f} m: {reach} cells must cover R = "
                 f"{s.robots.sensing_radius} m plus {speed:.2f} m/s x {lag:.3f} s of lag", n.share_cell_m)
        if speed * period >= size:
            fail("network.share_cell_m", f"a robot at {speed:.2f} m/s crosses more than a cell per control "
                 f"period ({speed * period:.3f} m)", size)
        return cells.Grid(size, reach, s.dim)
    return derived(s, "share_grid", compute)
