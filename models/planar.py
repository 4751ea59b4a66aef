"""Planar wheeled robots: the kinematic unicycle (3.28), differential drive (2.4), the
three-wheeled omnidirectional robot (2.6)-(2.7), and the dynamic unicycle.

State x = [p_x, p_y, theta] (the dynamic unicycle adds the forward speed s).

Relative degrees (h_ij = ||y_i - y_j||^2 - d^2 on the safety output y), and why:
- kinematic unicycle, u = [v, omega]: at the centre p' = v e(theta) already holds v, so the
  relative degree in v is 1, and omega enters only through theta at the second derivative.
  The thesis's "r = 3" under (3.31) is wrong for this model. A first-order barrier at the
  centre can only brake; so the safety output is the look-ahead point q = p + l e(theta),
  q' = R(theta) diag(1, l) u: relative degree 1 in both inputs, offset l.
- differential drive, u = [w_L, w_R] (rad/s): v = r (w_R + w_L) / 2, omega = r (w_R - w_L) / L,
  the unicycle through a constant invertible map, so the same: relative degree 1 at q. (The
  thesis's (2.4) has omega = r (w_L - w_R) / l: with that sign a faster right wheel turns the
  robot clockwise; we use the usual counter-clockwise-positive convention.)
- omnidirectional (kiwi drive), u = wheel rim speeds [v_1, v_2, v_3] (m/s), wheels at body
  angles a_k = 0, 2pi/3, 4pi/3 at radius l, each rolling perpendicular to its axle. Each wheel's
  speed is the robot's velocity along its rolling direction plus l omega:
  v_k = -sin(theta + a_k) x' + cos(theta + a_k) y' + l theta', i.e. u = W(theta) [x', y', theta'].
  The forward kinematics is W^-1 = (2/3) [[-sin], [cos], [1/(2l)]] (rows over k), not W^T as
  (2.6) has it (that overstates the speed by 3/2 and the turn rate by 3). The centre itself has
  relative degree 1 in every wheel: p' = G(theta) u. Offset 0.
- dynamic unicycle, x = [p, theta, s], u = [a, omega]: p'' = a e(theta) + s omega e_perp(theta):
  relative degree 2 at the centre, both inputs (omega drops out at s = 0, where only braking
  and accelerating act; the look-ahead point q = p + l e then gives q'' with both inputs).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hocbf_swarm.models.base import Array, ModelBase, box_polytope, rk4


def heading(theta: Array) -> tuple[Array, Array]:
    """e(theta) and e_perp(theta) = e(theta + pi/2), each (N, 2)."""
    c, s = np.cos(theta), np.sin(theta)
    e, e_perp = np.empty(c.shape + (2,)), np.empty(c.shape + (2,))  # (np.stack costs more than this)
    e[..., 0], e[..., 1] = c, s
    e_perp[..., 0], e_perp[..., 1] = -s, c
    return e, e_perp


def unicycle_step(x: Array, v: Array, omega: Array, dt_s: float) -> Array:
    """Exact: constant v and omega trace an arc (a line when omega = 0)."""
    p, theta = x[:, :2], x[:, 2]
    theta1 = theta + omega * dt_s
    small = np.abs(omega * dt_s) < 1e-9
    safe_w = np.where(small, 1.0, omega)
    arc = np.stack([(np.sin(theta1) - np.sin(theta)) / safe_w, (np.cos(theta) - np.cos(theta1)) / safe_w], axis=-1)
    mid = theta + 0.5 * omega * dt_s  # the omega -> 0 limit, second order accurate
    line = dt_s * np.stack([np.cos(mid), np.sin(mid)], axis=-1)
    disp = np.where(small[:, None], line, arc) * v[:, None]
    return np.concatenate([p + disp, theta1[:, None]], axis=1)


def _lookahead_affine(x: Array, lookahead_m: float) -> tuple[Array, Array]:
    e, e_perp = heading(x[:, 2])
    gain = np.empty((x.shape[0], 2, 2))  # q' = [e, l e_perp] [v, omega]
    gain[:, :, 0], gain[:, :, 1] = e, lookahead_m * e_perp
    return np.zeros((x.shape[0], 2)), gain


class PlanarBody(ModelBase):
    """What every planar model here shares: x = [p_x, p_y, theta, ...], the centre first,
    the `extra_names` after it (what sensing carries beyond p and v), a box input set."""

    extra_names: tuple[str, ...] = ("theta",)

    @classmethod
    def from_scenario(cls, s, params: dict):
        """The model with robots.model_params.<name> (substeps an integer, the rest floats)."""
        return cls(**{k: (int(v) if k == "substeps" else float(v)) for k, v in params.items()})

    def position(self, x: Array) -> Array:
        return x[:, :2]

    def centre_velocity(self, x: Array, u: Array) -> Array:
        return self.derivative(x, u)[:, :2]

    def state_from(self, p: Array, v: Array, extra: Array) -> Array:
        """The full state from what sensing carries: the centre and the `extra_names`."""
        return np.concatenate([p, extra], axis=-1)

    def extra(self, x: Array) -> Array:
        return x[..., 2:2 + len(self.extra_names)]



@dataclass(frozen=True)
class Unicycle(PlanarBody):
    """Kinematic unicycle (3.28): p' = v e(theta), theta' = omega; |v| <= v_max, |omega| <= omega_max."""

    name = "unicycle"
    state_names = ("p_x", "p_y", "theta")
    input_names = ("v", "omega")
    relative_degree = 1
    params = ("v_max", "omega_max", "lookahead_m")  # what robots.model_params may set
    v_max: float = 1.0  # m/s
    omega_max: float = 4.0  # rad/s
    lookahead_m: float = 0.1  # m, the safety output q = p + l e(theta)

    @property
    def output_offset_m(self) -> float:
        return self.lookahead_m

    def speed_bounds(self) -> tuple[float, float]:
        """(|v| max, |omega| max) the input set allows."""
        return self.v_max, self.omega_max

    @property
    def speed_bound(self) -> float:
        """max ||q'||: |v| and l |omega| at their limits together (a box's corner)."""
        v, w = self.speed_bounds()
        return float(np.hypot(v, self.lookahead_m * w))

    @property
    def accel_bound(self) -> float:
        """max ||q''|| under a held input: q'' = omega J q' (see `output_accel`)."""
        return self.speed_bounds()[1] * self.speed_bound

    braking_accel = float("inf")  # kinematic: rest is one admissible input away

    def turn_rate(self, x: Array, u: Array) -> Array:
        return self.twist(x, u)[1]

    def twist(self, x: Array, u: Array) -> tuple[Array, Array]:
        return u[:, 0], u[:, 1]

    def step(self, x: Array, u: Array, dt_s: float) -> Array:
        return unicycle_step(x, *self.twist(x, u), dt_s)

    def derivative(self, x: Array, u: Array) -> Array:
        v, omega = self.twist(x, u)
        e, _ = heading(x[:, 2])
        return np.concatenate([v[:, None] * e, omega[:, None]], axis=1)

    def output(self, x: Array) -> tuple[Array, ...]:
        return (x[:, :2] + self.lookahead_m * heading(x[:, 2])[0],)

    def output_affine(self, x: Array) -> tuple[Array, Array]:
        return _lookahead_affine(x, self.lookahead_m)

    def input_polytope(self) -> tuple[Array, Array]:
        return box_polytope([-self.v_max, -self.omega_max], [self.v_max, self.omega_max])

    def brake(self, x: Array, dt_s: float) -> Array:
        return np.zeros((x.shape[0], 2))  # kinematic: zero input is rest

    def output_velocity(self, x: Array, u: Array) -> Array:
        drift, gain = self.output_affine(x)
        return drift + np.einsum("nij,nj->ni", gain, u)

    def output_accel(self, x: Array, u: Array) -> Array:
        """y'' while u is held: y' = G(theta) u turns with theta, y'' = omega J y'."""
        return _turn(self.output_velocity(x, u), self.turn_rate(x, u))


def _turn(velocity: Array, omega: Array) -> Array:
    """omega J velocity, J the rotation by +pi/2."""
    return omega[:, None] * np.stack([-velocity[:, 1], velocity[:, 0]], axis=-1)


@dataclass(frozen=True)
class DiffDrive(Unicycle):
    """Differential drive (2.4), u = [w_L, w_R] wheel speeds (rad/s), |w| <= wheel_max.

    Defaults: a metre-class robot for the case-study arena (v up to 1 m/s). The Robotarium's
    GRITSbot is scenarios/robotarium_like.toml, with the parameters its simulator publishes
    (robotarium/robotarium_python_simulator at b23069e, rps/robotarium_abc.py: WHEEL_RADIUS =
    0.016, BASE_LENGTH = 0.11, MAX_LINEAR_VELOCITY = 0.2, MAX_WHEEL_VELOCITY = 0.2 / 0.016 =
    12.5 rad/s, COLLISION_OFFSET = 0.025 as the look-ahead; its _diff_to_uni has
    omega = r / l (w_R - w_L), as here)."""

    name = "diff_drive"
    input_names = ("w_L", "w_R")
    params = ("wheel_radius_m", "track_m", "wheel_max", "lookahead_m")  # v and omega limits follow from the wheels
    wheel_radius_m: float = 0.05
    track_m: float = 0.3  # distance between the wheels (the thesis's l)
    wheel_max: float = 20.0  # rad/s
    lookahead_m: float = 0.1

    def speed_bounds(self) -> tuple[float, float]:
        r, L, w = self.wheel_radius_m, self.track_m, self.wheel_max
        return r * w, 2 * r * w / L

    def wheel_map(self) -> Array:
        """M with [v, omega] = M [w_L, w_R]."""
        r, L = self.wheel_radius_m, self.track_m
        return np.array([[r / 2, r / 2], [-r / L, r / L]])

    def twist(self, x: Array, u: Array) -> tuple[Array, Array]:
        vw = u @ self.wheel_map().T
        return vw[:, 0], vw[:, 1]

    def output_affine(self, x: Array) -> tuple[Array, Array]:
        drift, gain = _lookahead_affine(x, self.lookahead_m)
        return drift, gain @ self.wheel_map()

    def input_polytope(self) -> tuple[Array, Array]:
        return box_polytope([-self.wheel_max] * 2, [self.wheel_max] * 2)


WHEEL_ANGLES = np.array([0.0, 2 * np.pi / 3, 4 * np.pi / 3])


@dataclass(frozen=True)
class Omni(PlanarBody):
    """Three-wheeled omnidirectional robot (2.6)-(2.7), corrected (module docstring)."""

    name = "omni"
    state_names = ("p_x", "p_y", "theta")
    input_names = ("v_1", "v_2", "v_3")
    relative_degree = 1
    output_offset_m = 0.0
    wheel_radius_m: float = 0.15  # l: centre to wheel
    wheel_speed_max: float = 1.0  # m/s, rim speed
    braking_accel = float("inf")
    params = ("wheel_radius_m", "wheel_speed_max")

    @property
    def speed_bound(self) -> float:
        """max ||p'||: ||(2/3) sum_k v_k r_k|| over |v_k| <= v_max, r_k unit rolling directions
        120 degrees apart: at most (2/3) v_max (1 + 2 cos 60deg) = (4/3) v_max."""
        return 4.0 / 3.0 * self.wheel_speed_max

    @property
    def omega_bound(self) -> float:
        return self.wheel_speed_max / self.wheel_radius_m  # (2/3)(3 v_max)/(2 l)

    @property
    def accel_bound(self) -> float:
        return self.omega_bound * self.speed_bound

    def turn_rate(self, x: Array, u: Array) -> Array:
        return self.derivative(x, u)[:, 2]

    def output_velocity(self, x: Array, u: Array) -> Array:
        return self.centre_velocity(x, u)

    def output_accel(self, x: Array, u: Array) -> Array:
        """p'' while the wheel speeds are held: the body velocity turns with theta."""
        return _turn(self.output_velocity(x, u), self.turn_rate(x, u))

    def inverse_kinematics(self, theta: Array) -> Array:
        """W(theta) (N, 3, 3): wheel speeds = W [x', y', theta']."""
        a = theta[:, None] + WHEEL_ANGLES[None, :]
        ones = np.full_like(a, self.wheel_radius_m)
        return np.stack([-np.sin(a), np.cos(a), ones], axis=-1)

    def forward_kinematics(self, theta: Array) -> Array:
        """W(theta)^-1 (N, 3, 3), in closed form: (2/3) [[-sin a_k], [cos a_k], [1/(2l)]]."""
        a = theta[:, None] + WHEEL_ANGLES[None, :]
        return (2.0 / 3.0) * np.stack([-np.sin(a), np.cos(a), np.full_like(a, 0.5 / self.wheel_radius_m)], axis=1)

    def derivative(self, x: Array, u: Array) -> Array:
        return np.einsum("nij,nj->ni", self.forward_kinematics(x[:, 2]), u)

    def step(self, x: Array, u: Array, dt_s: float) -> Array:
        """Exact: constant wheel speeds are a constant body twist (W(theta)^-1 rotates with
        theta), so the robot moves along an arc: the SE(2) exponential of that twist."""
        body = np.einsum("nij,nj->ni", self.forward_kinematics(np.zeros(x.shape[0])), u)  # at theta = 0
        speed_fwd, speed_side, omega = body[:, 0], body[:, 1], body[:, 2]
        theta = x[:, 2]
        # In the world frame the body velocity [sx, sy] turns with theta: integrate like a
        # unicycle whose velocity points at theta + atan2(sy, sx).
        speed = np.hypot(speed_fwd, speed_side)
        offset = np.arctan2(speed_side, speed_fwd)
        shifted = np.stack([x[:, 0], x[:, 1], theta + offset], axis=1)
        out = unicycle_step(shifted, speed, omega, dt_s)
        out[:, 2] -= offset
        return out

    def output(self, x: Array) -> tuple[Array, ...]:
        return (x[:, :2],)

    def output_affine(self, x: Array) -> tuple[Array, Array]:
        g = self.forward_kinematics(x[:, 2])[:, :2, :]  # p' = G(theta) u
        return np.zeros((x.shape[0], 2)), g

    def input_polytope(self) -> tuple[Array, Array]:
        return box_polytope([-self.wheel_speed_max] * 3, [self.wheel_speed_max] * 3)

    def brake(self, x: Array, dt_s: float) -> Array:
        return np.zeros((x.shape[0], 3))


@dataclass(frozen=True)
class DynamicUnicycle(PlanarBody):
    """x = [p, theta, s], u = [a, omega]: p' = s e(theta), theta' = omega, s' = a.

    No elementary closed form (constant a and omega give Fresnel-type integrals), so the
    world integrates it with RK4 at `substeps` per step; tests bound its error against a
    fine reference."""

    name = "unicycle_dynamic"
    state_names = ("p_x", "p_y", "theta", "s")
    input_names = ("a", "omega")
    relative_degree = 2
    output_offset_m = 0.0
    a_max: float = 1.0  # m/s^2
    omega_max: float = 4.0  # rad/s
    s_max: float = 1.0  # m/s, |s| <= s_max: a barrier row of its own (`own_rows`)
    substeps: int = 4
    extra_names = ("theta", "s")

    params = ("a_max", "omega_max", "s_max", "substeps", "turn_speed_floor")

    @property
    def speed_bound(self) -> float:
        return self.s_max

    @property
    def braking_accel(self) -> float:
        return self.a_max

    @property
    def accel_bound(self) -> float:
        """||p''|| = ||[a, s omega]|| at the limits."""
        return float(np.hypot(self.a_max, self.s_max * self.omega_max))

    speed_aware_accel_bound = True

    def accel_bound_within(self, speed_mps: Array, horizon_s: Array) -> Array:
        """||p''|| = ||[a, s omega]|| <= hypot(a_max, omega_max |s|), and over a horizon t from
        speed s_0, |s| <= min(s_max, |s_0| + a_max t) (not below s_0 if a robot already runs
        faster than s_max): a robot slow now cannot turn its velocity fast. At rest this is
        hypot(1, 4 a_max t) instead of 4.1 m/s^2 at the defaults, which is what lets slow
        robots stand closer under a stale state (agents/margins.py)."""
        s0 = np.abs(np.asarray(speed_mps, dtype=float))
        reach = np.minimum(np.maximum(self.s_max, s0), s0 + self.a_max * np.maximum(np.asarray(horizon_s, float), 0.0))
        return np.hypot(self.a_max, self.omega_max * reach)

    # `brake`: a = -sign(s) min(a_max, |s|/T), omega = 0: straight along the velocity
    brakes_along_velocity = True

    @property
    def output_jerk_bound(self) -> float:
        """||p^(3)|| for p'' = a e + s omega e_perp held: ||2 a omega e_perp - s omega^2 e||
        <= 2 a_max omega_max + s_max omega_max^2."""
        return 2.0 * self.a_max * self.omega_max + self.s_max * self.omega_max**2

    def output_velocity(self, x: Array, u: Array) -> Array:
        return self.output(x)[1]

    def output_accel(self, x: Array, u: Array) -> Array:
        drift, gain = self.output_affine(x)
        return drift + np.einsum("nij,nj->ni", gain, u)

    turn_speed_floor: float = 0.1  # m/s, the nominal's steering below this speed (`output_to_input`)
    qp_in_output_space = False  # G is singular at rest: the controller guides the nominal (agents/controller.py)

    def output_to_input(self, x: Array, desired: Array) -> Array:
        """[a, omega] for a desired p'': a = e . p''; omega = e_perp . p'' / max(|s|, floor).
        G = [e, s e_perp] is singular at rest, where G^+ would never turn the robot: stopped
        in front of an obstacle it would stay stopped; the floor turns it towards p''."""
        e, e_perp = heading(x[2:3])
        s = float(x[3])
        return np.array([float(e[0] @ desired), float(e_perp[0] @ desired) / max(abs(s), self.turn_speed_floor)])

    def own_rows(self, x: Array, gamma: float) -> tuple[Array, Array]:
        """The speed limit as a first-order CBF: h = s_max^2 - s^2, h' = -2 s a >= -gamma h."""
        s = float(x[3])
        return np.array([[-2.0 * s, 0.0]]), np.array([-gamma * (self.s_max**2 - s**2)])

    def derivative(self, x: Array, u: Array) -> Array:
        e, _ = heading(x[:, 2])
        return np.concatenate([x[:, 3:4] * e, u[:, 1:2], u[:, 0:1]], axis=1)

    def step(self, x: Array, u: Array, dt_s: float) -> Array:
        return rk4(self.derivative, x, u, dt_s, self.substeps)

    def output(self, x: Array) -> tuple[Array, ...]:
        e, _ = heading(x[:, 2])
        return x[:, :2], x[:, 3:4] * e

    def output_affine(self, x: Array) -> tuple[Array, Array]:
        e, e_perp = heading(x[:, 2])
        gain = np.stack([e, x[:, 3:4] * e_perp], axis=-1)  # p'' = [e, s e_perp] [a, omega]
        return np.zeros((x.shape[0], 2)), gain

    def input_polytope(self) -> tuple[Array, Array]:
        return box_polytope([-self.a_max, -self.omega_max], [self.a_max, self.omega_max])

    def brake(self, x: Array, dt_s: float) -> Array:
        s = x[:, 3]
        a = -np.sign(s) * np.minimum(self.a_max, np.abs(s) / dt_s)
        return np.stack([a, np.zeros_like(a)], axis=1)
