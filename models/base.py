"""The `RobotModel` interface, its defaults (`ModelBase`), and finding a model by name.

A model owns:
- its state layout (`state_names`, the time-series columns) and input layout;
- its true dynamics for the world, `step(x, u, dt)`: exact where a closed form exists, else
  a fixed-step integrator whose error against a fine reference is tested;
- its *safety output* y (the point whose distance to others and to obstacles the barriers
  constrain) with y's derivative of order `relative_degree` written affinely in the input,
  `y^(r) = drift(x) + gain(x) u` (the rows of a HOCBF chain of degree r, Definition 3.14);
- its input set, a polytope `A u <= b` (wheel-speed boxes, not discs);
- braking: an admissible input that brings it to rest;
- its bounds (speed, acceleration, braking), which margins, rules and neighbours' estimates use.

A new model is a class with these members (subclass `ModelBase` for the defaults) and an
entry point in the group hocbf_swarm.models (spec/registry.py); the world, the robots and the
barriers then use it by name, with no branch on it anywhere.

Why a safety output and not always the centre: for a kinematic unicycle the centre's
velocity v e(theta) holds v but not omega, so a barrier on the centre can only brake, never
steer. A look-ahead point q = p + l e(theta) has q' = R(theta) diag(1, l) [v, omega]: both
inputs at the first derivative (relative degree 1), at the price of an offset l that the
safety distances absorb (||p_i - p_j|| >= ||q_i - q_j|| - 2 l).
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]


class RobotModel(Protocol):
    name: str
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    relative_degree: int  # of the safety output y in the input
    output_offset_m: float  # max ||y - p||: added to the safety distances when y is not p

    def step(self, x: Array, u: Array, dt_s: float) -> Array:
        """True dynamics: x (N, nx) after dt_s with u (N, nu) held."""
        ...

    def position(self, x: Array) -> Array:
        """The centre p (N, 2 or 3): what the world certifies."""
        ...

    def output(self, x: Array) -> tuple[Array, ...]:
        """y, y', ..., y^(r-1): the safety output and its derivatives below the input's order."""
        ...

    def output_affine(self, x: Array) -> tuple[Array, Array]:
        """(drift (N, d), gain (N, d, nu)) with y^(r) = drift + gain @ u."""
        ...

    def input_polytope(self) -> tuple[Array, Array]:
        """(A (m, nu), b (m,)): the inputs the controller may choose, A u <= b: the true input
        set where it is a polytope (wheel-speed boxes), an inner one where it is not (the
        double integrator's disc ||u|| <= u_max, by an inscribed polygon)."""
        ...

    def admissible(self, u: Array, tol: float = 1e-9) -> Array:
        """Which inputs (N,) lie in the true input set (braking must)."""
        ...

    def brake(self, x: Array, dt_s: float) -> Array:
        """An admissible input that slows the robot towards rest without overshooting in dt_s."""
        ...

    # -- what crosses the network (protocol/messages.py) -----------------------------------
    extra_names: tuple[str, ...]  # state beyond what sensing's p and v carry (theta, s)
    accel_bound: float  # max ||y''|| under an admissible held input: bounds a share's u

    def state_from(self, p: Array, v: Array, extra: Array) -> Array:
        """The full state from sensing: the centre p, its velocity v, the `extra_names`."""
        ...

    def extra(self, x: Array) -> Array:
        """The `extra_names` part of x (..., len(extra_names))."""
        ...

    def centre_velocity(self, x: Array, u: Array) -> Array:
        """p' under u (N, d): what the world reports as v."""
        ...

    def output_velocity(self, x: Array, u: Array) -> Array:
        """y' under u (N, d): what a robot shares as its velocity."""
        ...

    def output_accel(self, x: Array, u: Array) -> Array:
        """y'' under u held (N, d): what a robot shares as its input, the u_j of (3.41) in
        world-frame terms, so that the estimators stay model-agnostic."""
        ...

    # -- bounds, for margins, rules and the neighbours' estimates ---------------------------
    speed_bound: float  # max ||y'|| under an admissible input
    braking_accel: float  # how hard it can brake (m/s^2; inf: it stops within a step)
    params: tuple[str, ...]  # what robots.model_params.<name> may set
    dims: tuple[int, ...]  # the scenario dimensions it exists in
    inputs_are_output_accel: bool  # u is y'' itself (the double integrator)

    # -- defaults in ModelBase; override what the model does better ------------------------
    speed_aware_accel_bound: bool  # True where `accel_bound_within` is below `accel_bound`

    def accel_bound_within(self, speed_mps: Array, horizon_s: Array) -> Array:
        """max ||y''|| over the next `horizon_s` (k,) of robots whose output speed is now
        `speed_mps` (k,): at most `accel_bound`, less where the bound grows with the speed
        (read only where `speed_aware_accel_bound`: agents/neighbours.py)."""
        ...

    def step_many(self, x: Array, u: Array, dt_s: float, m: int) -> Array:
        """States (m + 1, N, nx) over m steps with u held (the world's batches)."""
        ...

    def state_bytes(self, x: Array) -> bytes:
        """What the trajectory hash takes in of a state."""
        ...

    def nominal_speed_profile(self, distance_m: Array, control: Any) -> Array:
        """Speeds (N, T) on the way to goals `distance_m` away (models/rules.py)."""
        ...

    def input_for_output(self, x: Array, desired: Array) -> Array:
        """The input that gives y^(r) = desired (the controller's nominal)."""
        ...

    def fallback_brake(self, x: Array, dt_s: float, inscribed: float) -> Array:
        """The controller's braking fallback, inside its input polytope."""
        ...

    def predict(self, x: Array, u: Array, age_s: float) -> Array:
        """Its own state brought forward by age_s under the input it commanded."""
        ...

    qp_in_output_space: bool  # False where G can be singular (the controller then guides the nominal)

    def own_rows(self, x: Array, gamma: float) -> tuple[Array, Array] | None:
        """Constraints on its own state, A u >= b, or None."""
        ...

    def braked_path(self, p0: Array, v0: Array, u0: Array, hold_s: float, dt_s: float) -> Any:
        """The world-frame path of a dead robot of this model, or None where unknown."""
        ...


class ModelBase:
    """Defaults for a model class: subclass it, give the `RobotModel` members above, and
    override what your model does better (the double integrator its closed forms). A new
    model is this class, an entry point in the group hocbf_swarm.models, and nothing else."""

    params: tuple[str, ...] = ()  # what robots.model_params.<name> may set (its fields)
    dims: tuple[int, ...] = (2,)  # the scenario dimensions the model exists in
    inputs_are_output_accel = False  # u is y'' itself (then the record needs no input_k columns)
    # Relative degree 2: `brake` slows the output along its velocity at braking_accel (or stops
    # it within the step), as the backup barrier's braking paths assume (agents/barriers/backup.py).
    brakes_along_velocity = False
    output_jerk_bound = 0.0  # max ||y^(3)|| under a held admissible input (m/s^3; 0: y'' is constant)

    @classmethod
    def from_scenario(cls, s, params: dict):
        """The model for scenario `s` with robots.model_params.<name> = `params`."""
        return cls(**params)

    speed_aware_accel_bound = False  # True where `accel_bound_within` is below `accel_bound`

    def accel_bound_within(self, speed_mps: Array, horizon_s: Array) -> Array:
        """The constant bound: what the model's acceleration can be at any speed."""
        return np.full(np.shape(speed_mps), float(self.accel_bound))  # type: ignore[attr-defined]

    def step_many(self, x: Array, u: Array, dt_s: float, m: int) -> Array:
        """States (m + 1, N, nx): x, then after each of m steps with u held."""
        out = np.empty((m + 1,) + x.shape)
        out[0] = x
        for k in range(m):
            out[k + 1] = self.step(out[k], u, dt_s)
        return out

    def state_bytes(self, x: Array) -> bytes:
        """What the trajectory hash takes in of a state (N, nx)."""
        return np.ascontiguousarray(x).tobytes()

    def admissible(self, u: Array, tol: float = 1e-9) -> Array:
        """Inputs inside the input polytope (override where the true set is not the polytope)."""
        return in_polytope(self.input_polytope(), u, tol)

    qp_in_output_space = True  # the QP in w = G u where G is square and well conditioned

    def output_to_input(self, x: Array, gain_rhs: Array) -> Array:
        """The input u with G u = gain_rhs: G^-1, or G^+ where G is not square (a model whose
        G can be singular gives its own map)."""
        G = self.output_affine(x[None, :])[1][0]
        if G.shape[0] == G.shape[1]:
            return np.linalg.solve(G, gain_rhs)
        return np.linalg.pinv(G) @ gain_rhs

    def own_rows(self, x: Array, gamma: float) -> tuple[Array, Array] | None:
        """Constraints on the model's own state (the dynamic unicycle's speed limit), A u >= b,
        or None."""
        return None

    def input_for_output(self, x: Array, desired: Array) -> Array:
        """The input that gives y^(r) = `desired` (the nominal's map from what the output should
        do to the input, agents/controller.py): `output_to_input` of desired - drift, scaled (not
        clipped) into the input polytope so that it keeps its direction in y (clipping a
        unicycle's omega alone would turn it the wrong way round an obstacle)."""
        drift = self.output_affine(x[None, :])[0][0]
        u = self.output_to_input(x, desired - drift)
        A, b = self.input_polytope()
        load = A @ u
        return min(1.0, float(np.min(np.where(load > 1e-12, b / np.maximum(load, 1e-12), np.inf)))) * u

    def fallback_brake(self, x: Array, dt_s: float, inscribed: float) -> Array:
        """The controller's braking fallback: `brake`, which the true input set admits
        (`inscribed`: the radius of the ball inside the controller's polytope)."""
        return self.brake(x[None, :], dt_s)[0]

    def predict(self, x: Array, u: Array, age_s: float) -> Array:
        """Robot i's own state brought forward by `age_s` under the input it commanded (derived
        margins: the state it acts on is then as old as the world's tick, not older)."""
        return self.step(x[None, :], u[None, :], age_s)[0]

    def braked_path(self, p0: Array, v0: Array, u0: Array, hold_s: float, dt_s: float):
        """The exact world-frame path (t, y, y', y'') of a robot of this model that the world
        holds at its last input for `hold_s`, then brakes, from the share of its last state;
        None where the share does not determine it (then a neighbour uses the braked disc)."""
        return None

    def nominal_speed_profile(self, distance_m: Array, control) -> Array:
        """Speeds on the way to goals `distance_m` away, for the sensing-radius rule and the
        share grid (models/rules.py): by default the speed bound from the start (one column:
        the same at every time)."""
        return np.full((len(distance_m), 1), float(self.speed_bound))


def model_class(name: str) -> type:
    """The class registered as robot model `name` (spec/registry.py: entry points in the group
    hocbf_swarm.models); unknown names list the known ones."""
    from hocbf_swarm.spec import registry

    try:
        return registry.load("model", name)
    except registry.RegistryError as exc:
        raise ValueError(str(exc)) from None


def model_named(name: str, **params: float) -> RobotModel:
    """A model by its registered name, with its parameters."""
    return model_class(name)(**params)


def model_fields(name: str) -> tuple[str, ...]:
    """The parameters a model takes from robots.model_params (its `params`)."""
    return tuple(model_class(name).params)


def box_polytope(lower: Array, upper: Array) -> tuple[Array, Array]:
    """lower <= u <= upper as A u <= b."""
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    n = lower.size
    return np.vstack([np.eye(n), -np.eye(n)]), np.concatenate([upper, -lower])


def in_polytope(polytope: tuple[Array, Array], u: Array, tol: float) -> Array:
    A, b = polytope
    return np.all(u @ A.T <= b + tol, axis=1)


def rk4(f, x: Array, u: Array, dt_s: float, substeps: int) -> Array:
    """Classical Runge-Kutta, `substeps` steps over dt_s with u held."""
    h = dt_s / substeps
    for _ in range(substeps):
        k1 = f(x, u)
        k2 = f(x + 0.5 * h * k1, u)
        k3 = f(x + 0.5 * h * k2, u)
        k4 = f(x + h * k3, u)
        x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x
