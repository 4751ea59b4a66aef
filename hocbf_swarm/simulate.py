"""An in-process run of a scenario: no processes, no Zenoh, one thread.

Every robot's controller runs at `control.rate_hz`. By default it is the thesis's ideal:
all robots update together on the true states, with u_hat_j the u_j of the previous
update. `phase_steps` gives each robot its own phase (in physics steps), and
`peer_states="shared"` makes robots see each other's states only as last published
(stale by up to a control period), which is closer to the multi-process runs. It is the
reference the multi-process runs are compared with, and a fast way to tune a scenario.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hocbf_swarm.agents.controller import Controller
from hocbf_swarm.agents.estimators import PeerState
from hocbf_swarm.models.double_integrator import step_double_integrator
from hocbf_swarm.spec import Scenario
from hocbf_swarm.world.monitor import SafetyMonitor


@dataclass
class SimResult:
    t: np.ndarray
    p: np.ndarray  # (T, N, d)
    u: np.ndarray
    monitor: SafetyMonitor
    not_solved: int  # control steps whose QP was not solved (infeasible, failed or backup)
    infeasible: int = 0  # of those, the ones where no input met every row (infeasible or failed)


def simulate(s: Scenario, phase_steps: list[int] | None = None, peer_states: str = "true",
             controller: str = "distributed", network: bool = False,
             initial: tuple[np.ndarray, np.ndarray] | None = None) -> SimResult:
    """`controller="centralized"` solves (4.15)-(4.18) for all robots at once instead.

    `network=True` sends every robot's share through the scenario's share-channel faults
    (one `FaultInjector` per receiver, in virtual time, released strictly before the tick as
    in lockstep): an in-process approximation of a lockstep run with faults, for tuning. It
    is not bit-identical to lockstep (different physics batching, no codec).

    `initial` = (positions, velocities), each (N, d): a start of one's own, which the scenario's
    checks do not see (robots inside d_safe of each other, already moving), for tests of what
    the controller does from there."""
    n, d = s.n_robots, s.dim
    ctrls = [Controller(s, i) for i in range(n)]
    central = None
    if controller == "centralized":
        from hocbf_swarm.agents.centralized import CentralizedController

        central = CentralizedController(s)
    dt = s.world.physics_dt_s
    every = s.steps_per_control
    phase = phase_steps or [0] * n
    n_steps = s.n_steps
    p = s.starts if initial is None else np.array(initial[0], dtype=float).reshape(n, d)
    v = np.zeros((n, d)) if initial is None else np.array(initial[1], dtype=float).reshape(n, d)
    u = np.zeros((n, d))
    shared = [PeerState(j, 0, 0.0, p[j].copy(), v[j].copy(), u[j].copy()) for j in range(n)]
    if network:
        from hocbf_swarm.protocol.faults import FaultInjector, network_model

        model = network_model(s.network, s.seed)
        injectors = [FaultInjector(model, i) for i in range(n)]
        known: list[dict[int, PeerState]] = [{} for _ in range(n)]
    monitor = SafetyMonitor.for_scenario(s)
    ts, ps, us = [], [], []
    not_solved = infeasible = 0
    for k in range(n_steps):
        t = k * dt
        due = [i for i in range(n) if (k - phase[i]) % every == 0 and k >= phase[i]]
        if central is not None and k % every == 0:
            u, status, _ = central.step(p, v, u, t)
            not_solved += status != "solved"
            due = []
        if due:
            if peer_states == "true":
                view = [PeerState(j, k, t, p[j].copy(), v[j].copy(), shared[j].u) for j in range(n)]
            else:
                view = list(shared)
            new_u = u.copy()
            for i in due:
                if network:
                    for _, sender, _, msg in injectors[i].release(t, strictly_before=("share",)):
                        if msg is not None and (sender not in known[i] or msg.seq > known[i][sender].seq):
                            known[i][sender] = msg
                    others = list(known[i].values())
                else:
                    others = [q for q in view if q.id != i]
                out = ctrls[i].step(np.concatenate([p[i], v[i]]), others, t)
                new_u[i] = out.u
                not_solved += out.status.value != "solved"
                infeasible += out.status.value in ("infeasible", "failed")
            for i in due:
                shared[i] = PeerState(i, k, t, p[i].copy(), v[i].copy(), new_u[i].copy())
                if network:
                    for r in range(n):
                        if r != i:
                            injectors[r].receive("share", i, b"share", t, shared[i])
            u = new_u
        monitor.observe(t, p, u)
        ts.append(t), ps.append(p.copy()), us.append(u.copy())
        p, v = step_double_integrator(p, v, u, dt)
    monitor.observe(n_steps * dt, p, u)
    return SimResult(np.array(ts), np.array(ps), np.array(us), monitor, not_solved, infeasible)
