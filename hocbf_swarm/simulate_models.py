"""An in-process swarm of any robot models: the model seam end to end, without a network.

Like hocbf_swarm/simulate.py's ideal mode (one thread, no network): every robot runs its
`Controller` (agents/controller.py) at control.rate_hz on the true states. What
it knows of neighbour j is what j would share: its safety output y_j and velocity y_j' now,
and y_j'' of j's previous update (the u_hat_j of (3.41), one step old as over the network).
The world's monitor checks the centres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hocbf_swarm.agents.controller import Controller
from hocbf_swarm.agents.estimators import PeerState
from hocbf_swarm.agents.qp import QPStatus
from hocbf_swarm.models.base import Array
from hocbf_swarm.models.config import robot_models
from hocbf_swarm.models.fleet import Fleet
from hocbf_swarm.spec import Scenario
from hocbf_swarm.world.monitor import SafetyMonitor


@dataclass
class ModelSimResult:
    t: Array
    x: Array  # (T, N, nx_max) states, zero-padded past each model's own
    p: Array  # (T, N, 2) centres
    monitor: SafetyMonitor
    not_solved: int
    inadmissible: int  # inputs outside the true input set (must stay 0)


def initial_state(model, start: Array, goal: Array) -> Array:
    """At rest at `start`, facing the goal (theta where the model has one)."""
    return Fleet([model] * len(start)).initial_state(np.asarray(start, float), np.asarray(goal, float))


def simulate_models(s: Scenario, model=None, duration_s: float | None = None) -> ModelSimResult:
    """Run scenario `s` with every robot of `model`, or each of its own (robot_models(s))."""
    n = s.n_robots
    models = [model] * n if model is not None else robot_models(s)
    fleet = Fleet(models)
    controllers = [Controller(s, i, models) for i in range(n)]
    dt = s.world.physics_dt_s
    per_control = s.steps_per_control
    steps = int(round((duration_s or s.duration_s) / dt))
    monitor = SafetyMonitor.for_scenario(s)
    x = fleet.initial_state(np.asarray(s.starts, float), np.asarray(s.robots.goal, float))
    u = np.zeros((n, fleet.nu_max))
    accel_prev = np.zeros((n, 2))  # each robot's y'' of its last update
    ts, xs = [], []
    not_solved = inadmissible = 0
    for k in range(steps):
        if k % per_control == 0:
            t = k * dt
            y, y_dot = fleet.output(x), fleet.output_velocity(x, u)
            new_u = np.zeros_like(u)
            for i in range(n):
                peers = [PeerState(j, k, t, y[j], y_dot[j], accel_prev[j]) for j in range(n) if j != i]
                nx, nu = fleet.nx[i], fleet.nu[i]
                out = controllers[i].step(x[i, :nx], peers, t)
                not_solved += out.status is not QPStatus.SOLVED
                new_u[i, :nu] = out.u
                inadmissible += not fleet.admissible(i, out.u, 1e-9)
            u = new_u
            accel_prev = fleet.output_accel(x, u)
        p = fleet.centre(x)
        monitor.observe(k * dt, p, np.zeros_like(p))  # the input bound is the model's (admissible)
        ts.append(k * dt)
        xs.append(x.copy())
        x = fleet.step(x, u, dt)
    X = np.asarray(xs)
    return ModelSimResult(np.asarray(ts), X, X[:, :, :2], monitor, not_solved, inadmissible)
