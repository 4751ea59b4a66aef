"""The double integrator (3.35) in R^2 or R^3: x = [p, v], u = the acceleration.

The safety output is the centre p itself, with relative degree 2 (p'' = u), which is why the
thesis needs a HOCBF of degree 2 for it (3.36)-(3.40).

Exact discretisation with zero-order-hold inputs: for p' = v, v' = u with u held over a step
dt, the solution is exactly

    p(t + dt) = p + v dt + u dt^2 / 2,    v(t + dt) = v + u dt,

i.e. x+ = e^{A dt} x + (int_0^dt e^{A s} ds) B u for A = [[0, I], [0, 0]], B = [0; I]
(`step_double_integrator`, vectorised over robots: p, v, u of shape (N, d)).

The input set ||u|| <= u_max (4.21) is a cone, not a QP constraint; the controller uses a
polytope inside it (`input_polytope`): in R^2 the regular M-gon with apothem u_max cos(pi/M);
in R^3 a polytope whose facet normals are a Fibonacci sphere of M points and whose offset is
u_max cos(rho), rho the covering radius of those normals (measured once, with a safety
factor), so every vertex has norm <= u_max.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from hocbf_swarm.models.base import Array, ModelBase

AXES = "xyz"


def step_double_integrator(p: Array, v: Array, u: Array, dt_s: float) -> tuple[Array, Array]:
    """One exact ZOH step of (3.35)."""
    return p + v * dt_s + 0.5 * dt_s**2 * u, v + u * dt_s


def brake_command(v: Array, u_max: float, dt_s: float) -> Array:
    """What the world applies to robots whose commands have timed out: the hardest braking
    within ||u|| <= u_max that does not reverse the velocity within one step."""
    speed = np.linalg.norm(v, axis=-1, keepdims=True)
    magnitude = np.minimum(u_max, speed / dt_s)
    with np.errstate(invalid="ignore", divide="ignore"):
        direction = np.where(speed > 0, v / np.where(speed > 0, speed, 1.0), 0.0)
    return -direction * magnitude


def braked_path(p0: Array, v0: Array, u0: Array, hold_s: float, u_max: float, dt_s: float,
                limit_s: float = 60.0) -> tuple[Array, Array, Array, Array]:
    """The exact path of a robot the world brakes, when its last input is known: u0 held
    from its last state (p0, v0) until the world's command timeout (the first physics step
    more than `hold_s` after it), then the world's braking (`brake_command`)
    until rest. Returns (t, p, v, u) per physics step, t from the state's time; the last row
    is at rest. Lockstep with a fault-free actuation channel knows all of this exactly."""
    ts, ps, vs, us = [], [], [], []
    p, v, t = np.asarray(p0, float)[None, :], np.asarray(v0, float)[None, :], 0.0
    k = 0
    while t <= limit_s:
        u = u0[None, :] if t <= hold_s + 1e-12 else brake_command(v, u_max, dt_s)
        ts.append(t)
        ps.append(p[0])
        vs.append(v[0])
        us.append(u[0])
        if t > hold_s and not np.any(v):
            break
        p, v = step_double_integrator(p, v, u, dt_s)
        k += 1
        t = k * dt_s
    return np.array(ts), np.array(ps), np.array(vs), np.array(us)


def braking_input(v: Array, u_max: float, dt_s: float, shrink: float = 1.0) -> Array:
    """Maximal braking along -v, no harder than stopping within one step dt_s; `shrink` (<= 1)
    keeps the result inside an input polytope of inscribed radius u_max shrink."""
    speed = float(np.linalg.norm(v))
    if speed == 0.0:
        return np.zeros_like(v)
    magnitude = min(u_max * shrink, speed / dt_s)
    return -v / speed * magnitude


def pd_speed_profile(distance_m: Array, kp: float, kv: float, u_max: float, dt_s: float = 0.01,
                     horizon_s: float = 60.0) -> Array:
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


def input_polytope(dim: int, u_max: float, sides: int) -> tuple[Array, float]:
    """Facet normals N (M, dim) and offset a with {u : N u <= a} inside ||u|| <= u_max."""
    if dim not in (2, 3):
        raise ValueError(f"dim must be 2 or 3. Got: {dim}")
    if sides < (3 if dim == 2 else 8):
        raise ValueError(f"polygon sides must be >= {3 if dim == 2 else 8}. Got: {sides}")
    if dim == 2:
        angles = 2.0 * np.pi * np.arange(sides) / sides
        normals = np.stack([np.cos(angles), np.sin(angles)], axis=1)
        return normals, u_max * float(np.cos(np.pi / sides))
    normals = _fibonacci_sphere(sides)
    probes = _fibonacci_sphere(20000)
    covering = float(np.arccos(np.clip((probes @ normals.T).max(axis=1), -1, 1)).max())
    return normals, u_max * float(np.cos(min(1.1 * covering, np.pi / 2 - 1e-3)))


def _fibonacci_sphere(n: int) -> Array:
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    r = np.sqrt(1.0 - z * z)
    phi = np.pi * (3.0 - np.sqrt(5.0)) * k
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


@dataclass(frozen=True)
class DoubleIntegrator(ModelBase):
    """p'' = u, ||u|| <= u_max, in 2-D or 3-D: the thesis's robot."""

    name = "double_integrator"
    relative_degree = 2
    output_offset_m = 0.0
    params = ()  # no robots.model_params: see `takes`
    takes = "its bound is robots.u_max, its dimension the scenario's dim, its polygon control.polygon_sides"
    dims = (2, 3)
    u_max: float = 2.0  # m/s^2
    dim: int = 2
    polygon_sides: int = 16

    @classmethod
    def from_scenario(cls, s, params: dict) -> DoubleIntegrator:
        return cls(u_max=s.robots.u_max, dim=s.dim, polygon_sides=s.control.polygon_sides)

    @functools.cached_property
    def state_names(self) -> tuple[str, ...]:  # asked for at every step: made once
        return tuple(f"p_{a}" for a in AXES[:self.dim]) + tuple(f"v_{a}" for a in AXES[:self.dim])

    @functools.cached_property
    def input_names(self) -> tuple[str, ...]:
        return tuple(f"u_{a}" for a in AXES[:self.dim])

    def split(self, x: Array) -> tuple[Array, Array]:
        return x[:, :self.dim], x[:, self.dim:]

    def step(self, x: Array, u: Array, dt_s: float) -> Array:
        p, v = step_double_integrator(*self.split(x), u, dt_s)
        return np.concatenate([p, v], axis=1)

    def step_many(self, x: Array, u: Array, dt_s: float, m: int) -> Array:
        """States (m + 1, N, 2d) over m steps with u held: the exact ZOH solution in closed
        form at each step's time tau = k dt (not m chained steps: fewer roundings)."""
        p, v = self.split(x)
        tau = (np.arange(m + 1) * dt_s)[:, None, None]
        return np.concatenate([p + v * tau + 0.5 * u * tau**2, v + u * tau], axis=2)

    def state_bytes(self, x: Array) -> bytes:
        """The trajectory hash's bytes of a state: all positions, then all velocities."""
        p, v = self.split(x)
        return p.tobytes() + v.tobytes()

    inputs_are_output_accel = True  # u = p'': the world records it as u_*, nothing more
    brakes_along_velocity = True  # brake_command: -min(u_max, |v|/T) v/|v|

    def input_for_output(self, x: Array, desired: Array) -> Array:
        """u = p'': the desired acceleration is the input (the QP clips it to the polytope)."""
        return desired

    def fallback_brake(self, x: Array, dt_s: float, inscribed: float) -> Array:
        """Maximal braking along -v inside the controller's polygon (its inscribed radius), no
        harder than stopping within one step."""
        return braking_input(x[self.dim:], self.u_max, dt_s, shrink=inscribed / self.u_max)

    def predict(self, x: Array, u: Array, age_s: float) -> Array:
        p, v = x[:self.dim], x[self.dim:]
        return np.concatenate([p + v * age_s + 0.5 * u * age_s**2, v + u * age_s])

    def braked_path(self, p0: Array, v0: Array, u0: Array, hold_s: float, dt_s: float):
        """What the world does with a robot whose commands stop (`braked_path`), from the
        world-frame share of its last state and input."""
        return braked_path(p0, v0, u0, hold_s, self.u_max, dt_s)

    def derivative(self, x: Array, u: Array) -> Array:
        return np.concatenate([x[:, self.dim:], u], axis=1)

    def position(self, x: Array) -> Array:
        return x[:, :self.dim]

    def output(self, x: Array) -> tuple[Array, ...]:
        return self.split(x)

    def output_affine(self, x: Array) -> tuple[Array, Array]:
        n = x.shape[0]
        return np.zeros((n, self.dim)), np.broadcast_to(np.eye(self.dim), (n, self.dim, self.dim)).copy()

    def input_polytope(self) -> tuple[Array, Array]:
        normals, offset = input_polytope(self.dim, self.u_max, self.polygon_sides)
        return normals, np.full(normals.shape[0], offset)

    def admissible(self, u: Array, tol: float = 1e-9) -> Array:
        return np.linalg.norm(u, axis=1) <= self.u_max + tol

    def brake(self, x: Array, dt_s: float) -> Array:
        return brake_command(x[:, self.dim:], self.u_max, dt_s)

    extra_names = ()  # sensing's p and v are the whole state
    speed_bound = float("inf")  # no speed limit of its own: its barriers bound how fast it closes in

    @property
    def braking_accel(self) -> float:
        """The braking the sensing-radius rule counts on: the inscribed radius of the input
        polygon in 2-D (u_max in 3-D)."""
        return self.u_max * math.cos(math.pi / self.polygon_sides) if self.dim == 2 else self.u_max

    def nominal_speed_profile(self, distance_m: Array, control) -> Array:
        """Speeds (N, T) on the PD law (3.43) from rest to goals `distance_m` away (models/rules.py)."""
        return pd_speed_profile(distance_m, control.kp, control.kv, self.u_max)

    @property
    def accel_bound(self) -> float:
        return self.u_max

    def state_from(self, p: Array, v: Array, extra: Array) -> Array:
        return np.concatenate([p, v], axis=-1)

    def extra(self, x: Array) -> Array:
        return x[..., :0]

    def centre_velocity(self, x: Array, u: Array) -> Array:
        return x[:, self.dim:]

    def output_velocity(self, x: Array, u: Array) -> Array:
        return x[:, self.dim:]

    def output_accel(self, x: Array, u: Array) -> Array:
        return u
