"""`control.core = "compiled"`: the robots a compiled step can answer, answered by it.

Which robots: under the thesis's HOCBF (`control.barrier = "hocbf"`) or the backup barrier
(`"backup"`) with a built-in estimator, a fixed or derived `control.margin`, with or without
`control.speed_limit`, no formation, walls, boxes and circles only (`compiled_reason` names
what stops one), either
- double integrators (a point-mass output, no offset, no rows of their own) in a swarm with no
  kinematic robot: stage 2 is agents/compiled_core.rows_and_qp, or under the backup barrier
  agents/compiled_backup.py's; or
- kinematic robots (relative degree 1 at a planar output, rest one step away, the base class's
  map from the nominal to an input: the unicycle, the differential drive, the omni robot) in a
  swarm of kinematic robots: stage 2 is agents/compiled_kinematic.py's; or
- the dynamic unicycle, a guided model, in a swarm with no kinematic robot: the point masses'
  stage 2 makes its rows in y'' and solves the guide's QP, agents/compiled_guided.py the QP in
  u (and under the backup barrier its braking where that QP has no answer).
Robots of one setup (`Controller.batch_key`) go through stage 1 (agents/compiled_core.py's
`neighbours_and_nominal`) and their stage 2 together; between them the deadlock breaker turns
each nominal (Python: it keeps state).

A robot the kernels flag, and every robot the core does not cover, is answered by the Python
pipeline (agents/batch.python_step_many), which is the reference: a robot that knows a dead,
braked or gone neighbour, one whose neighbour cap is in effect, one with a neighbour silent
beyond network.neighbour_timeout (all before the QP), and one whose QP and least-violation
fallback both had no answer, or whose fallback is not "relaxed", and under the backup barrier
one whose QP had no answer, as every kinematic robot whose QP had none (its rows are made again
in Python from the kernel's estimates, and the Python fallback, or the barrier's braking or
rest, acts).
numba is an optional dependency (`pip install 'hocbf-swarm[fast]'`); its kernels are compiled
on first use and cached next to the source (numba's `cache=True`), and loaded when a robot's
controller is made (`warm`), before any clock runs. (numba checks a cached kernel against its
own file only: after an edit of agents/compiled_qp.py or compiled_core.py, delete
agents/__pycache__/*.nb[ci], or the kernels that call them keep the old code.) A robot answered by the kernels leaves
`Controller.last_rows` as it was (the Python pipeline's inspection aid).
"""

from __future__ import annotations

import functools
import itertools
import time
import weakref

import numpy as np

from hocbf_swarm.agents import compiled_backup, compiled_guided, compiled_kinematic
from hocbf_swarm.agents import compiled_core as core
from hocbf_swarm.agents.barriers.backup import Backup
from hocbf_swarm.agents.barriers.base import Neighbours
from hocbf_swarm.agents.barriers.hocbf import HOCBF
from hocbf_swarm.agents.controller import Controller, ControlOutput
from hocbf_swarm.agents.estimators import (
    LastInput,
    PeerState,
    PredictState,
    RobustInput,
    SplitPredict,
    SplitResponsibility,
    ZeroInput,
)
from hocbf_swarm.agents.qp import QPStatus
from hocbf_swarm.models.base import Array, ModelBase
from hocbf_swarm.models.planar import DynamicUnicycle, heading
from hocbf_swarm.protocol.messages import EMPTY_REPORTS, Reports

ESTIMATOR_CODES = {LastInput: core.LAST, ZeroInput: core.ZERO, SplitResponsibility: core.SPLIT,
                   RobustInput: core.ROBUST, PredictState: core.PREDICT, SplitPredict: core.SPLIT_PREDICT}
STATUSES = {core.SOLVED: QPStatus.SOLVED, core.INFEASIBLE: QPStatus.INFEASIBLE, core.FAILED: QPStatus.FAILED,
            compiled_guided.BACKUP: QPStatus.BACKUP}
EXTRAPOLATION = {core.PREDICT: "velocity", core.SPLIT_PREDICT: "velocity"}  # the others: "none"


def compiled_reason(c: Controller) -> str | None:
    """Why robot c's step is not one the compiled core makes (None: it is)."""
    m = c.model
    kinematic = kinematic_reason(c)
    point_mass = (m.relative_degree == 2 and m.inputs_are_output_accel and m.output_offset_m == 0.0
                  and m.own_rows(np.zeros(len(m.state_names)), c.gamma) is None)
    guided = type(m) is DynamicUnicycle and c.guided  # its maps are compiled_guided.py's
    if kinematic is not None and not point_mass and not guided:
        return f"its model ({m.name}) is neither a point mass, nor kinematic ({kinematic}), nor the dynamic unicycle"
    if type(c.barrier) not in (HOCBF, Backup):
        return f"control.barrier = {c.barrier.name!r} (the compiled core has the HOCBF and the backup barrier)"
    if type(c.book.estimator) not in ESTIMATOR_CODES:
        return f"the estimator {c.book.estimator.name!r} is not a built-in"
    if c.formation_law is not None:
        return "a formation"
    if c.obstacles.others:
        return "obstacles other than boxes and circles"
    if not c.inter_robot:
        return "control.inter_robot = false"
    if kinematic is None:
        if not np.isfinite(c.book.kinematic_speeds).all():  # type: ignore[arg-type]
            return "a swarm of kinematic robots and robots that are not"
    elif c.book.kinematic_speeds is not None or c.neighbour_offsets is not None:
        return "a swarm with kinematic robots or output offsets"
    if c.book.braking_accels is not None:  # e.g. double integrators beside dynamic unicycles
        return "a swarm whose robots brake differently"
    return None


def kinematic_reason(c: Controller) -> str | None:
    """Why robot c is not a kinematic robot agents/compiled_kinematic.py answers (None: it
    is): a planar output of relative degree 1 whose input is one admissible step from rest,
    mapped from the nominal by models/base.ModelBase's own maps, with no rows of its own."""
    m = c.model
    if m.relative_degree != 1 or np.isfinite(m.braking_accel):
        return "not of relative degree 1 with rest one step away"
    if c.dim != 2 or len(m.input_names) not in (2, 3):
        return "not a planar output with 2 or 3 inputs"
    if (getattr(type(m), "input_for_output", None) is not ModelBase.input_for_output
            or getattr(type(m), "output_to_input", None) is not ModelBase.output_to_input):
        return "its own map from the nominal to an input"
    if m.own_rows(np.zeros(len(m.state_names)), c.gamma) is not None:
        return "rows of its own"
    return None


def compiled_step_many(controllers: list[Controller], xs: list[Array], peers: list[list[PeerState]],
                       nows: list[float]) -> list[ControlOutput]:
    """agents/batch.step_many for robots of `control.core = "compiled"` (module docstring)."""
    from hocbf_swarm.agents.batch import python_step_many

    outs: list[ControlOutput | None] = [None] * len(controllers)
    groups: dict[tuple, list[int]] = {}
    python: list[int] = []
    for k, c in enumerate(controllers):
        book = c.book
        book.note_alive(nows[k])  # again in the Python pipeline, where it changes nothing
        if c.core_reason is None and not (book.dead_since or book.braked_since or book.gone):
            groups.setdefault((c.batch_key, type(book.estimator)), []).append(k)
        else:
            python.append(k)
    for members in groups.values():
        python += _step_group(controllers, xs, peers, nows, members, outs)
    if python:
        python.sort()
        for k, out in zip(python, python_step_many([controllers[k] for k in python], [xs[k] for k in python],
                                                   [peers[k] for k in python], [nows[k] for k in python])):
            outs[k] = out
    return outs  # type: ignore[return-value]


def _step_group(controllers: list[Controller], xs: list[Array], peers: list[list[PeerState]], nows: list[float],
                members: list[int], outs: list[ControlOutput | None]) -> list[int]:
    """The robots `members` (one setup) through the kernels, into `outs`; returns those flagged
    before the QP, for the Python pipeline."""
    cs = [controllers[k] for k in members]
    c0 = cs[0]
    d, B = c0.dim, len(members)
    # np.array, not np.stack, where rows of one length are stacked: the same array, at a
    # fraction of the cost (a robot process steps a group of one every period)
    X = np.array([xs[k] for k in members], dtype=float)
    goals = np.array([c.goal for c in cs], dtype=float)
    kinematic = c0.model.relative_degree == 1
    if kinematic:  # y' = drift + G u; the PD's first-order form towards the goal of the centre
        Y = np.ascontiguousarray(c0.model.output(X)[0], dtype=float)
        V = np.zeros((B, d))
        centre = c0.model.position(X)
        targets = goals + (Y - centre)
        kinematic_speeds = c0.book.kinematic_speeds
    else:
        Y, V = (np.ascontiguousarray(a, dtype=float) for a in c0.model.output(X)[:2])
        centre, targets, kinematic_speeds = Y, goals, _no_kinematic(c0)
    flat = [q for k in members for q in peers[k]]
    lens = [len(peers[k]) for k in members]
    seg = np.zeros(B + 1, dtype=np.int64)
    seg[1:] = list(itertools.accumulate(lens))
    M = len(flat)
    if M:
        # One peer state is often every robot's (in process a share's is one object for all its
        # receivers: agents/board.py): each distinct one is gathered once, then indexed.
        distinct = {id(q): q for q in flat}
        uniq = list(distinct.values())
        take = None
        if len(uniq) < M:
            pos = {key: k for k, key in enumerate(distinct)}
            take = np.fromiter(map(pos.__getitem__, map(id, flat)), dtype=np.int64, count=M)
        G = len(uniq)
        ids_l, _, stamps, ps, vs, us, u_stamps, wholes = zip(*uniq)
        # [p, v, u] of every peer: one concatenation of the shares' arrays where each has one
        # (PeerState.pvu), else of the three
        try:
            PVU = np.concatenate(wholes).reshape(G, 3, d)
        except ValueError:  # some peer has none (a None, or another size)
            PVU = np.concatenate([a for q in uniq for a in (q.p, q.v, q.u)]).reshape(G, 3, d)
        PVU = PVU.astype(float, copy=False)
        stamp = np.array(stamps, dtype=float)
        input_stamp = (stamp if u_stamps.count(None) == G
                       else np.array([t if ut is None else ut for t, ut in zip(stamps, u_stamps)], dtype=float))
        ids = np.array(ids_l, dtype=np.int64)
        if take is not None:
            PVU, stamp, input_stamp, ids = PVU[take], stamp[take], input_stamp[take], ids[take]
        P, PV, PU = (np.ascontiguousarray(PVU[:, i]) for i in range(3))
    else:
        P = PV = PU = np.zeros((0, d))
        stamp = input_stamp = np.zeros(0)
        ids = np.zeros(0, dtype=np.int64)
    now = np.array([nows[k] for k in members], dtype=float)
    estimator = ESTIMATOR_CODES[type(c0.book.estimator)]
    order, n_near, candidates, flags = (np.zeros(M, np.int64), np.zeros(B, np.int64), np.zeros(B, np.int64),
                                        np.zeros(B, np.int64))
    Pe, Ve, Uh = np.zeros((M, d)), np.zeros((M, d)), np.zeros((M, d))
    margin, share, age, bound = np.zeros(M), np.zeros(M), np.zeros(M), np.zeros(M)
    nominal, sidestep = np.zeros((B, d)), np.zeros((B, d))
    start = time.perf_counter()
    ramps = c0.book.kinematic_ramps if c0.book.kinematic_ramps is not None else _infinite_speeds(c0.n_others + 1)
    core.neighbours_and_nominal(Y, V, goals, targets, seg, P, PV, PU, stamp, ids, c0.accel_bounds, kinematic_speeds,
                                ramps, now,
                                float(c0.sensing_radius), float(c0.book.neighbour_timeout_s), estimator,
                                -1 if c0.cap is None else int(c0.cap), float(c0.kp), float(c0.kv),
                                float(c0.keep_right_gain), float(c0.keep_right_radius), float(c0.d_safe), order, n_near,
                                candidates, flags, Pe, Ve, Uh, margin, share, age, bound, nominal, sidestep)
    ok = (flags == core.OK).tolist()
    counts, starts = n_near.tolist(), seg.tolist()
    flagged = [members[r] for r in range(B) if not ok[r]]
    desired = nominal.copy()
    sidestepping = c0.keep_right_gain > 0
    for r, c in enumerate(cs):
        if not ok[r]:
            continue
        if sidestepping and counts[r]:
            desired[r] = nominal[r] + sidestep[r]
        if c.deadlock is not None:
            velocity = c.last_output_velocity if kinematic else V[r]
            desired[r] = c.deadlock.nominal(nows[members[r]], centre[r], velocity, desired[r], c.goal, nominal[r])
    U, status, n_rows, relaxed = np.zeros((B, d)), np.zeros(B, np.int64), np.zeros(B, np.int64), np.zeros(B, bool)
    U_nom = desired
    if kinematic:
        nu = len(c0.model.input_names)
        U, U_nom, Y_dot = np.zeros((B, nu)), np.zeros((B, nu)), np.zeros((B, d))
        drift, gain = (np.ascontiguousarray(a, dtype=float) for a in c0.model.output_affine(X))
        row_ids = ids[order]
        offsets = (np.zeros(M) if c0.neighbour_offsets is None
                   else np.ascontiguousarray(c0.neighbour_offsets[row_ids], dtype=float))
        compiled_kinematic.first_order_rows_and_qp(
            Y, drift, gain, desired, seg, n_near, Pe, Ve, share, age, margin,
            np.ascontiguousarray(kinematic_speeds[row_ids], dtype=float),
            np.ascontiguousarray(ramps[row_ids], dtype=float), offsets, float(c0.d_safe), float(c0.r_safe),
            float(c0.gamma), bool(c0.auto_margin), type(c0.barrier) is Backup, float(c0.dt_s),
            (np.full(B, -1.0 if c0.speed_limit is None else float(c0.speed_limit)) if c0.speed_ramp is None
             else np.array([-1.0 if cap is None else float(cap) for cap in (c.speed_cap_mps() for c in cs)])),
            int(c0.polygon_sides),
            bool(c0.model.qp_in_output_space), *setup_arrays(c0, "kinematic"), ~np.asarray(ok), U, U_nom, Y_dot,
            status, n_rows)
    elif c0.guided:  # the rows in y'' and the guide's QP (the point masses' stage 2), then the QP in u
        bound = c0.book.accel_bounds_within(ids[order], np.sqrt((Ve * Ve).sum(axis=1)), age + c0.dt_s)
        n_walls = 2 * d if c0.walls else 0
        width = n_walls + len(c0.obstacles.box_lower) + len(c0.obstacles.circle_centre) + max(counts, default=0)
        rows_A, rows_b, n_rows_w = np.zeros((B, width, d)), np.zeros((B, width)), np.zeros(B, np.int64)
        W = np.zeros((B, d))
        skip = ~np.asarray(ok)
        _point_rows_and_qp(c0, Y, V, desired, seg, n_near, Pe, Ve, Uh, margin, share, age, bound, estimator, -1.0,
                           setup_arrays(c0, "guide"), False, skip, W, status, n_rows_w, relaxed, rows_A, rows_b)
        W = np.where(((status == core.SOLVED) & (n_rows_w > 0))[:, None], W, desired)  # Controller.guided_nominal
        U_nom, status, m = np.zeros((B, d)), np.zeros(B, np.int64), c0.model
        e, e_perp = heading(X[:, 2])
        gain = np.ascontiguousarray(m.output_affine(X)[1], dtype=float)
        compiled_guided.guided_qp(X, np.ascontiguousarray(np.stack([e, e_perp], axis=1)), gain, W, rows_A, rows_b,
                                  n_rows_w, float(c0.gamma), float(m.s_max), float(m.turn_speed_floor),
                                  -1.0 if c0.speed_limit is None else float(c0.speed_limit), float(c0.accel_bound),
                                  float(c0.dt_s), float(c0.alpha), type(c0.barrier) is Backup, V,
                                  *setup_arrays(c0, "box"), skip, U, U_nom, status, n_rows)
    else:
        _point_rows_and_qp(c0, Y, V, desired, seg, n_near, Pe, Ve, Uh, margin, share, age, bound, estimator,
                           -1.0 if c0.speed_limit is None else float(c0.speed_limit), static_arrays(c0),
                           c0.fallback == "relaxed", ~np.asarray(ok), U, status, n_rows, relaxed, *NO_ROWS[d])
    solve_s = (time.perf_counter() - start) / B
    # the neighbour reports of every robot at once: ids, u_hat rows and ages in rank order
    report_ids = ids[order].tolist()
    report_ages = (now.repeat(lens) - input_stamp[order]).tolist()
    braked = c0.guided and type(c0.barrier) is Backup  # the kernel braked where the QP was infeasible
    answered = (relaxed | (status == core.SOLVED)
                | (braked & ((status == compiled_guided.BACKUP) | (status == core.INFEASIBLE)))).tolist()
    statuses, rows_l, candidates_l = status.tolist(), n_rows.tolist(), candidates.tolist()
    U_rows, nominal_rows = list(U), list(U_nom)
    speed = None if all(answered[r] or not ok[r] for r in range(B)) else np.sqrt((Ve * Ve).sum(axis=1))
    for r, (k, c) in enumerate(zip(members, cs)):
        if not ok[r]:
            continue
        a, n = starts[r], counts[r]
        # as the actuation carries them: a column each (protocol/messages.Reports)
        assumed = (Reports(tuple(report_ids[a:a + n]), Uh[a:a + n], tuple(report_ages[a:a + n])) if n
                   else EMPTY_REPORTS)
        if answered[r]:
            solved = statuses[r] == core.SOLVED
            if kinematic:  # what the deadlock breaker takes for y' at relative degree 1
                c.last_output_velocity = Y_dot[r]
            elif c0.guided and solved:
                c.last_output_velocity = V[r]
            outs[k] = ControlOutput(U_rows[r], nominal_rows[r], STATUSES[statuses[r]], solve_s, assumed,
                                    None if solved else ("backup" if braked else "relaxed"),
                                    candidates=candidates_l[r], rows=rows_l[r])
            if c.speed_ramp is not None:  # y' under U[r] is the kernel's Y_dot[r]
                outs[k] = c.keep_ramp(xs[k], outs[k], float(np.linalg.norm(Y_dot[r])))
            continue
        chosen = ids[order[a:a + n]]
        nb = None if n == 0 else Neighbours(
            p=Pe[a:a + n], v=Ve[a:a + n], u_hat=Uh[a:a + n], share=share[a:a + n], margin_m=margin[a:a + n],
            age_s=age[a:a + n], speed_mps=speed[a:a + n],
            extrapolation=("none" if kinematic else EXTRAPOLATION.get(estimator, "none"),) * n,
            accel_bound=c._accel_bounds(chosen, speed[a:a + n], age[a:a + n]), fixed_radius_m=None,
            offsets_m=None if c.neighbour_offsets is None else c.neighbour_offsets[chosen],
            kinematic_speed_mps=None if c.book.kinematic_speeds is None else c.book.kinematic_speeds[chosen],
            kinematic_ramp_mps2=None if c.book.kinematic_ramps is None else c.book.kinematic_ramps[chosen])
        outs[k] = _python_finish(c, xs[k], desired[r], nb, assumed, candidates_l[r])
    return flagged


def _point_rows_and_qp(c0: Controller, Y, V, desired, seg, n_near, Pe, Ve, Uh, margin, share, age, bound, estimator,
                       speed_limit, static: tuple, relax: bool, skip, U, status, n_rows, relaxed, rows_A,
                       rows_b) -> None:
    """Stage 2 of point masses (in y''): compiled_backup.backup_rows_and_qp under the backup
    barrier (no relaxed fallback: the barrier's own answer, braking, is made in Python), else
    compiled_core.rows_and_qp."""
    forward = estimator in EXTRAPOLATION
    if type(c0.barrier) is Backup:
        compiled_backup.backup_rows_and_qp(
            Y, V, desired, seg, n_near, Pe, Ve, Uh, margin, share, age, bound, float(c0.d_safe), float(c0.r_safe),
            float(c0.setup.backup_gamma), bool(c0.auto_margin), forward, float(c0.dt_s), speed_limit,
            float(c0.accel_bound), float(c0.alpha), *static, skip, U, status, n_rows, rows_A, rows_b)
        return
    core.rows_and_qp(Y, V, desired, seg, n_near, Pe, Ve, Uh, margin, share, age, bound, float(c0.d_safe),
                     float(c0.r_safe), float(c0.gamma), bool(c0.auto_margin), forward, float(c0.dt_s), speed_limit,
                     float(c0.accel_bound), float(c0.alpha), *static, relax, skip, U, status, n_rows, relaxed, rows_A,
                     rows_b)


NO_ROWS = {d: (np.zeros((0, 0, d)), np.zeros((0, 0))) for d in (2, 3)}  # the kernels keep their rows to themselves
_ARRAYS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # controller -> {kind: arrays}


def setup_arrays(c: Controller, kind: str) -> tuple:
    """What a stage 2 takes of robot c's setup that does not change, as contiguous arrays, made
    once per controller and kind: walls, boxes and circles, then
    - "qp": the QP's input polygon at unit normals (the point masses' kernels);
    - "guide": the guide's polygon instead (a guided model's bound on y'', Controller.guide_qp);
    - "kinematic": the input set as the model gives it, A u <= b (compiled_kinematic.py);
    - "box": no obstacles, only the QP's input set at unit normals (compiled_guided.py);
    and the acceptance tolerance last."""
    kinds = _ARRAYS.setdefault(c, {})
    out = kinds.get(kind)
    if out is None:
        d, o = c.dim, c.obstacles

        def rows(a) -> Array:
            return np.ascontiguousarray(np.asarray(a, dtype=float).reshape(-1, d))

        def unit(poly) -> tuple:
            return (rows(poly.normals),
                    np.array(np.broadcast_to(poly.polytope_offset, (len(poly.normals),)), dtype=float))  # writeable

        obstacles = (bool(c.walls), np.ascontiguousarray(c.lower, dtype=float),
                     np.ascontiguousarray(c.upper, dtype=float), rows(o.box_lower), rows(o.box_upper),
                     rows(o.circle_centre), np.ascontiguousarray(np.asarray(o.circle_radius, dtype=float).reshape(-1)))
        if kind == "kinematic":
            box, box_b = c.polytope
            inputs = (np.ascontiguousarray(box, dtype=float), np.ascontiguousarray(box_b, dtype=float))
        else:
            inputs = unit(c.guide_qp if kind == "guide" else c.qp)
        tol = (c.guide_qp if kind == "guide" else c.qp).feasibility_tol
        out = (inputs if kind == "box" else obstacles + inputs) + (float(tol),)
        kinds[kind] = out
    return out


def static_arrays(c: Controller) -> tuple:
    """`setup_arrays` of the point masses' kernels."""
    return setup_arrays(c, "qp")


@functools.lru_cache(maxsize=16)
def _infinite_speeds(n: int) -> Array:
    return np.full(n, np.inf)  # writeable, as the kernel's one signature has it (never written)


def _no_kinematic(c: Controller) -> Array:
    """A swarm without kinematic robots: every speed bound infinite (stage 1's placement),
    one array per swarm size rather than one per step."""
    return _infinite_speeds(c.n_others + 1)


def warm(c: Controller) -> None:
    """Load (or compile, the first time on this machine) both kernels for robot c's arrays, so
    that a run's first step does not pay for it: the types are those `_step_group` passes."""
    d = c.dim
    f2, i1, f1 = np.zeros((1, d)), np.zeros(1, np.int64), np.zeros(1)
    seg = np.array([0, 1], dtype=np.int64)
    core.neighbours_and_nominal(f2, f2, f2, f2.copy(), seg, f2 + 1.0, f2.copy(), f2.copy(), f1, i1, np.ones(1),
                                np.full(1, np.inf), np.full(1, np.inf), f1, 1.0, 1.0, 0, -1, 1.0, 1.0, 0.0, 1.0, 0.1,
                                i1.copy(), i1.copy(),
                                i1.copy(), i1.copy(), f2.copy(), f2.copy(), f2.copy(), f1.copy(), f1.copy(), f1.copy(),
                                f1.copy(), f2.copy(), f2.copy())
    if c.model.relative_degree == 1:
        nu = len(c.model.input_names)
        g = np.zeros((1, 2, nu))
        g[0, 0, 0] = g[0, 1, 1] = 1.0
        compiled_kinematic.first_order_rows_and_qp(
            f2, f2.copy(), g, f2.copy(), seg, i1.copy(), f2 + 1.0, f2.copy(), np.ones(1), f1.copy(), f1.copy(),
            np.ones(1), np.full(1, np.inf), f1.copy(), 0.1, 0.1, 1.0, False, False, 0.02, np.full(1, -1.0), 16, True,
            *setup_arrays(c, "kinematic"),
            np.zeros(1, dtype=bool), np.zeros((1, nu)), np.zeros((1, nu)), f2.copy(), i1.copy(), i1.copy())
        return
    if c.guided:
        g = np.zeros((1, 2, 2))
        g[0, 0, 0] = g[0, 1, 1] = 1.0
        compiled_guided.guided_qp(np.zeros((1, 4)), np.zeros((1, 2, 2)), g, f2.copy(), np.zeros((1, 1, 2)),
                                  np.zeros((1, 1)), i1.copy(), 1.0, 1.0, 0.1, -1.0, 1.0, 0.02, 1.0, False, f2.copy(),
                                  *setup_arrays(c, "box"), np.zeros(1, dtype=bool), f2.copy(), f2.copy(), i1.copy(),
                                  i1.copy())
    if type(c.barrier) is Backup:
        compiled_backup.backup_rows_and_qp(f2, f2, f2, seg, i1, f2 + 1.0, f2.copy(), f2.copy(), f1.copy(), np.ones(1),
                                           f1.copy(), np.ones(1), 0.1, 0.1, 1.0, False, False, 0.02, -1.0, 1.0, 1.0,
                                           *static_arrays(c), np.zeros(1, dtype=bool), f2.copy(), i1.copy(), i1.copy(),
                                           *NO_ROWS[d])
        return
    core.rows_and_qp(f2, f2, f2, seg, i1, f2 + 1.0, f2.copy(), f2.copy(), f1.copy(), np.ones(1), f1.copy(),
                     np.ones(1), 0.1, 0.1, 1.0, False, False, 0.02, -1.0, 1.0, 1.0, *static_arrays(c), True,
                     np.zeros(1, dtype=bool), f2.copy(), i1.copy(), i1.copy(), np.zeros(1, dtype=bool), *NO_ROWS[d])


def _python_finish(c: Controller, x: Array, desired: Array, nb: Neighbours | None,
                   assumed: Reports, candidates: int) -> ControlOutput:
    """A robot whose compiled QP had no answer: its rows made in Python from the same estimates,
    then `Controller.finish` (the QP again, and the fallback)."""
    from hocbf_swarm.agents.batch import robot_states

    st = robot_states([c], [np.asarray(x, dtype=float)])[0][0]
    static = c.barrier.static_rows(c.setup, st)
    pairs = c.barrier.pair_rows(c.setup, st, nb) if nb is not None else None
    return c.finish(np.asarray(x, dtype=float), st, desired, static, pairs, nb, assumed, candidates)
