"""The robots of one process stepped together: `step_many`, the controller (3.42) of
agents/controller.py for a batch of robots (all of them in process, the K a robot process hosts
over Zenoh; one robot is a batch of one: `Controller.step` is this with one robot).

The stages of a step, in the order of `Controller`'s module docstring:
the states, the nominal, the rows of walls and obstacles, the neighbours in the QP and their
estimates, the sidestep and the deadlock breaker, the neighbours' rows, then per robot the
model's own rows, the speed limit's, the QP and its fallback (`Controller.finish`).

Bit for bit: a robot's input does not depend on which robots are stepped with it
(tests/test_batch.py), and is the input of the one-robot pipeline before it (the pinned
trajectories). Elementwise arithmetic and row-wise reductions (`einsum("kd,kd->k")`,
`(a * b).sum(axis=1)`) give each row the same bits whatever the rows around it; a BLAS
product (`@`) does not (its result depends on the shape: fused multiply-adds, blocking), so
every such product is made per robot, with the one-robot shapes.
"""

from __future__ import annotations

import numpy as np

from hocbf_swarm.agents.barriers.base import Neighbours, RobotState
from hocbf_swarm.agents.controller import Controller, ControlOutput
from hocbf_swarm.agents.estimators import PeerState
from hocbf_swarm.agents.hocbf import Rows
from hocbf_swarm.agents.nominal import keep_right_biases
from hocbf_swarm.models.base import Array


def step_many(controllers: list[Controller], xs: list[Array], peers: list[list[PeerState]],
              nows: list[float]) -> list[ControlOutput]:
    """Robot k's input at state xs[k], knowing peers[k] of the others, at world time nows[k],
    for every robot k of the batch (module docstring); with `control.core = "compiled"`,
    agents/compiled.py's (the robots it covers through its kernels, the others through this)."""
    if any(c.core_reason is None for c in controllers):
        from hocbf_swarm.agents.compiled import compiled_step_many

        return compiled_step_many(controllers, xs, peers, nows)
    return python_step_many(controllers, xs, peers, nows)


def python_step_many(controllers: list[Controller], xs: list[Array], peers: list[list[PeerState]],
                     nows: list[float]) -> list[ControlOutput]:
    """`step_many` by the Python pipeline, the reference (module docstring)."""
    xs = [np.asarray(x, dtype=float) for x in xs]
    states, positions = robot_states(controllers, xs)
    B = len(controllers)
    wanted, nbs, candidates = [], [], []
    for c, x, st, p, q, now in zip(controllers, xs, states, positions, peers, nows):
        c.book.note_alive(now)
        wanted.append(c.desired(x, st, p, q, now))
        near, count, table = c.select(st.y, st.y_dot, q)
        nbs.append(c.near(near, c.book.estimate_all(near, now, st.y, table)) if near else None)
        candidates.append((near, count))
    steps = sidesteps(controllers, states, nbs)
    desired = [c.adjusted(want, st, p, step, goal, now) for c, (want, goal), st, p, step, now
               in zip(controllers, wanted, states, positions, steps, nows)]
    assumed = [c.assumptions(near, nb, now) for c, (near, _), nb, now in zip(controllers, candidates, nbs, nows)]
    # A guided model's rows are made once, in y'' (Controller.finish maps them into u)
    row_states = [c.point_state(st) if c.guided else st for c, st in zip(controllers, states)]
    statics = static_rows(controllers, row_states)
    pairs = pair_rows(controllers, row_states, nbs)
    return [controllers[k].finish(xs[k], states[k], desired[k], statics[k], pairs[k], nbs[k], assumed[k],
                                  candidates[k][1], controllers[k].guided) for k in range(B)]


def shared_many(controllers: list[Controller], xs: list[Array],
                us: list[Array]) -> list[tuple[Array, Array, Array]]:
    """`Controller.shared` of each robot, (y, y', y'') under its input: one call of each of its
    model's maps for all the robots of one model (row by row the same arithmetic, module
    docstring)."""
    out: list[tuple[Array, Array, Array] | None] = [None] * len(controllers)
    groups: dict[int, list[int]] = {}
    for k, c in enumerate(controllers):
        groups.setdefault(id(c.model), []).append(k)
    for members in groups.values():
        model = controllers[members[0]].model
        X = np.array([xs[k] for k in members], dtype=float)
        U = np.array([us[k] for k in members], dtype=float)
        Y, Yd, Ydd = model.output(X)[0], model.output_velocity(X, U), model.output_accel(X, U)
        for r, k in enumerate(members):
            out[k] = (Y[r], Yd[r], Ydd[r])
    return out  # type: ignore[return-value]


def groups_of(controllers: list[Controller], members: list[int]) -> list[list[int]]:
    """The robots `members` by `Controller.batch_key`: each group has one setup."""
    groups: dict[tuple, list[int]] = {}
    for k in members:
        groups.setdefault(controllers[k].batch_key, []).append(k)
    return list(groups.values())


def sidesteps(controllers: list[Controller], states: list[RobotState],
              nbs: list[Neighbours | None]) -> list[Array | None]:
    """Each robot's keep-right sidestep (agents/nominal.keep_right_biases), None where it has
    none (no neighbours, or control.keep_right_gain = 0): one call per group."""
    out: list[Array | None] = [None] * len(controllers)
    with_sidestep = [k for k, c in enumerate(controllers) if nbs[k] is not None and c.keep_right_gain > 0]
    for members in groups_of(controllers, with_sidestep):
        c = controllers[members[0]]
        biases = keep_right_biases(np.stack([states[k].y for k in members]), [nbs[k].p for k in members],
                                   np.stack([controllers[k].goal for k in members]), c.keep_right_gain,
                                   c.keep_right_radius, c.d_safe)
        for r, k in enumerate(members):
            out[k] = biases[r]
    return out


def static_rows(controllers: list[Controller], states: list[RobotState]) -> list[Rows]:
    """Each robot's rows of walls and obstacles: one `static_rows_many` call per group where
    the barrier has it."""
    out: list[Rows] = [None] * len(controllers)  # type: ignore[list-item]
    for members in groups_of(controllers, list(range(len(controllers)))):
        first = controllers[members[0]]
        many = getattr(first.barrier, "static_rows_many", None)
        rows = (many(first.setup, [states[k] for k in members]) if many is not None
                else [controllers[k].barrier.static_rows(controllers[k].setup, states[k]) for k in members])
        for k, r in zip(members, rows):
            out[k] = r
    return out


def pair_rows(controllers: list[Controller], states: list[RobotState],
              nbs: list[Neighbours | None]) -> list[Rows | None]:
    """Each robot's neighbour rows (None without neighbours): one `pair_rows_many` call per
    group of robots with one setup (`Controller.batch_key`) where the barrier has it."""
    out: list[Rows | None] = [None] * len(controllers)
    for members in groups_of(controllers, [k for k in range(len(controllers)) if nbs[k] is not None]):
        first = controllers[members[0]]
        many = getattr(first.barrier, "pair_rows_many", None)
        if many is None:
            for k in members:
                out[k] = controllers[k].barrier.pair_rows(controllers[k].setup, states[k], nbs[k])
            continue
        for k, rows in zip(members, many(first.setup, [states[k] for k in members], [nbs[k] for k in members])):
            out[k] = rows
    return out


def robot_states(controllers: list[Controller], xs: list[Array]) -> tuple[list[RobotState], list[Array]]:
    """Each robot's `RobotState` and position, one model call per model for all its robots."""
    states: list[RobotState | None] = [None] * len(xs)
    positions: list[Array | None] = [None] * len(xs)
    groups: dict[int, list[int]] = {}
    for k, c in enumerate(controllers):
        groups.setdefault(id(c.model), []).append(k)
    for members in groups.values():
        model = controllers[members[0]].model
        X = np.stack([xs[k] for k in members])
        outs = model.output(X)
        drift, gain = model.output_affine(X)
        P = model.position(X)
        second = model.relative_degree == 2
        for r, k in enumerate(members):
            states[k] = RobotState(xs[k], outs[0][r], outs[1][r] if second else None, drift[r], gain[r])
            positions[k] = P[r]
    return states, positions  # type: ignore[return-value]
