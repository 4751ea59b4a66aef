"""A swarm's robots by model: one state array for the world, stepped group by group.

The world holds every robot's full state in one (N, nx_max) array, zero-padded past each
model's own state, and every command in one (N, nu_max) array. Robots of one model are a
group (same parameters, same model object) stepped together in one vectorised call. What
the world reports (sensing, the record, the monitor) is in world-frame terms for every
model: the centre p, its velocity p', the safety output y and its velocity y', and the
output's acceleration under the held input y'' (the u of a share, the u_j of (3.41)).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hocbf_swarm.models.base import Array, RobotModel


def _group_key(model: RobotModel) -> tuple:
    return (model.name, tuple(sorted(vars(model).items())))


@dataclass
class Fleet:
    models: list[RobotModel]  # robot i's model

    def __post_init__(self) -> None:
        groups: dict[tuple, list[int]] = {}
        for i, m in enumerate(self.models):
            groups.setdefault(_group_key(m), []).append(i)
        self.groups = [(self.models[idx[0]], np.array(idx)) for idx in groups.values()]
        self.nx = np.array([len(m.state_names) for m in self.models])
        self.nu = np.array([len(m.input_names) for m in self.models])
        self.nx_max, self.nu_max = int(self.nx.max()), int(self.nu.max())
        # a fleet of one model: its arrays need no slicing per group (`_each`)
        self._whole = self.groups[0][0] if len(self.groups) == 1 else None
        self.uniform_model = self._whole  # every robot's model, when they all have the same one
        self.dim = self.models[0].position(np.zeros((1, self.nx[0]))).shape[1]
        self.names = [m.name for m in self.models]
        self.extra_names = tuple(dict.fromkeys(n for m in self.models for n in m.extra_names))

    @property
    def records_inputs(self) -> bool:
        """Whether the record needs each model's own inputs (input_k columns): not when every
        robot's input is its output's acceleration (double integrators), which u_* holds."""
        return not all(m.inputs_are_output_accel for m in self.models)

    def state_bytes(self, x: Array) -> bytes:
        """The bytes of a state that the trajectory hash takes in: a fleet of one model in that
        model's layout (`state_bytes`: the double integrator's positions, then velocities, as
        its hash has always been taken), a mixed fleet as its padded state array."""
        if len(self.groups) == 1:
            return self.groups[0][0].state_bytes(x)
        return x.tobytes()

    def step_many(self, x: Array, u: Array, dt_s: float, m: int) -> Array:
        """States (m + 1, N, nx_max): x, then after each of m steps with u held. A fleet of one
        model takes that model's `step_many` (the double integrator's closed form at every step);
        a mixed fleet m `step`s."""
        if len(self.groups) == 1:
            return self.groups[0][0].step_many(x, u, dt_s, m)
        out = np.empty((m + 1,) + x.shape)
        out[0] = x
        for k in range(m):
            out[k + 1] = self.step(out[k], u, dt_s)
        return out

    def admissible_all(self, u: Array, tol: float = 1e-9) -> Array:
        """Which robots' inputs (N,) lie in their models' input sets."""
        out = np.empty(len(self.models), dtype=bool)
        for model, idx in self.groups:
            out[idx] = model.admissible(u[idx, :len(model.input_names)], tol)
        return out

    def initial_state(self, start: Array, goal: Array, heading: Array | None = None) -> Array:
        """At rest at `start`; a robot with a heading faces its goal (or `heading`, rad)."""
        x = np.zeros((len(self.models), self.nx_max))
        x[:, :self.dim] = start
        for model, idx in self.groups:
            if "theta" in model.state_names:
                k = model.state_names.index("theta")
                d = goal[idx] - start[idx]
                x[idx, k] = np.arctan2(d[:, 1], d[:, 0]) if heading is None else heading[idx]
        return x

    def _each(self, fn, x: Array, u: Array | None, width: int) -> Array:
        if self._whole is not None:  # one model, every robot in order, no padding: one call
            res = fn(self._whole, x) if u is None else fn(self._whole, x, u)
            if res.shape == (len(self.models), width):
                return np.array(res)  # a copy, as below: a model may hand back a view of x
        out = np.zeros((len(self.models), width))
        for model, idx in self.groups:
            nx, nu = len(model.state_names), len(model.input_names)
            args = (x[idx, :nx],) if u is None else (x[idx, :nx], u[idx, :nu])
            res = fn(model, *args)
            out[idx, :res.shape[1]] = res
        return out

    def step(self, x: Array, u: Array, dt_s: float) -> Array:
        return self._each(lambda m, xi, ui: m.step(xi, ui, dt_s), x, u, self.nx_max)

    def centre(self, x: Array) -> Array:
        return x[:, :self.dim].copy()

    def centre_velocity(self, x: Array, u: Array) -> Array:
        return self._each(lambda m, xi, ui: m.centre_velocity(xi, ui), x, u, self.dim)

    def output(self, x: Array) -> Array:
        return self._each(lambda m, xi: m.output(xi)[0], x, None, self.dim)

    def output_velocity(self, x: Array, u: Array) -> Array:
        return self._each(lambda m, xi, ui: m.output_velocity(xi, ui), x, u, self.dim)

    def output_accel(self, x: Array, u: Array) -> Array:
        return self._each(lambda m, xi, ui: m.output_accel(xi, ui), x, u, self.dim)

    def brake(self, x: Array, dt_s: float) -> Array:
        return self._each(lambda m, xi: m.brake(xi, dt_s), x, None, self.nu_max)

    def extra(self, x: Array, i: int) -> Array:
        """Robot i's state beyond p and v (what its sensing message carries as x)."""
        m = self.models[i]
        return m.extra(x[i, :len(m.state_names)])

    def extras_table(self, x: Array) -> Array:
        """(N, len(extra_names)) of every robot's extra state, NaN where a model has none."""
        out = np.full((len(self.models), len(self.extra_names)), np.nan)
        for model, idx in self.groups:
            for k, name in enumerate(model.extra_names):
                out[idx, self.extra_names.index(name)] = model.extra(x[idx, :len(model.state_names)])[:, k]
        return out

    def admissible(self, i: int, u: Array, tol: float = 1e-6) -> bool:
        return bool(self.models[i].admissible(np.asarray(u, float)[None, :], tol)[0])
