"""The double integrator (3.35) in R^2 or R^3: x = [p, v], u = the acceleration.

Exact ZOH step (world/physics.py); the safety output is the centre p itself, with relative
degree 2 (p'' = u), which is why the thesis needs a HOCBF of degree 2 for it (3.36)-(3.40).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hocbf_swarm.models.base import Array, register
from hocbf_swarm.world.physics import brake_command, step_double_integrator

AXES = "xyz"


@register
@dataclass(frozen=True)
class DoubleIntegrator:
    name = "double_integrator"
    relative_degree = 2
    output_offset_m = 0.0
    u_max: float = 2.0  # m/s^2
    dim: int = 2
    polygon_sides: int = 16

    @property
    def state_names(self) -> tuple[str, ...]:
        return tuple(f"p_{a}" for a in AXES[:self.dim]) + tuple(f"v_{a}" for a in AXES[:self.dim])

    @property
    def input_names(self) -> tuple[str, ...]:
        return tuple(f"u_{a}" for a in AXES[:self.dim])

    def split(self, x: Array) -> tuple[Array, Array]:
        return x[:, :self.dim], x[:, self.dim:]

    def step(self, x: Array, u: Array, dt_s: float) -> Array:
        p, v = step_double_integrator(*self.split(x), u, dt_s)
        return np.concatenate([p, v], axis=1)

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
        from hocbf_swarm.agents.qp import input_polytope

        normals, offset = input_polytope(self.dim, self.u_max, self.polygon_sides)
        return normals, np.full(normals.shape[0], offset)

    def admissible(self, u: Array, tol: float = 1e-9) -> Array:
        return np.linalg.norm(u, axis=1) <= self.u_max + tol

    def brake(self, x: Array, dt_s: float) -> Array:
        return brake_command(x[:, self.dim:], self.u_max, dt_s)

    extra_names = ()  # sensing's p and v are the whole state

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
