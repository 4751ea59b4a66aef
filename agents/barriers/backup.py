"""The backup barrier: safety along the braking trajectory, so every row is feasible in the
safe set (the math, its gradients and why braking meets every row: agents/backup.py).

Rows come from the discrete-time condition h(x_{k+1}) >= (1 - backup_gamma T) h(x_k) over the
exact zero-order-hold step, linearised at the sampled braking input u_b. When the QP finds
nothing, braking is the answer (`on_infeasible`): status "backup" when u_b meets every row.
A row with h < 0 (a pair or a wall already too near) asks for a recovery within reach instead
of the full rate (agents/backup.dcbf_rows), so the QP has an answer and the robot moves out
rather than braking where it is for good.

Margins (`control.margin = "auto"`): the linearisation in u_i leaves out at most
3 (T (u_max + alpha))^2 / (4 alpha) per end, plus alpha T^2 / 8 (the sampled braking stops
within the step, beyond the continuous stop point); a pair has two ends. A stale neighbour
widens the clearance by its position error and by how far a velocity error e_v can shift its
braking path, e_v (|v_j| + e_v) / alpha, taken at the end of the step with the state a period
older and j's speed up by u_max T, so a margin that grows is paid for before it has grown.

Beyond the double integrator (every planar model):
- a model whose output has relative degree 2 and that brakes it along its velocity at
  `braking_accel` (`brakes_along_velocity`: the dynamic unicycle at its centre, braking
  straight with omega = 0) has the same braking paths in y: the rows are made in y'' and
  taken to u through y'' = drift + G u, and braking (`model.brake`) meets them as before.
  Its y'' turns under a held input, which the margin pays for (`output_jerk_bound` T^3 / 6);
- a kinematic model (relative degree 1; unicycle and differential drive at their look-ahead
  point, omni) stops within a step: its braking path is rest, u = 0. The rows are the
  first-order condition h' + gamma h >= 0 on y (agents/barriers/hocbf.py), in which a
  neighbour that keeps its share of the pair (split responsibility) is taken to stop as well,
  so that rest meets every row wherever h >= 0; where it does not (the neighbour's velocity is
  assumed, `last` or `predict`), the QP can be infeasible and the robot stops.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from hocbf_swarm.agents import backup
from hocbf_swarm.agents.barriers.base import Neighbours, RobotSetup, RobotState, flatten, point_mass
from hocbf_swarm.agents.barriers.hocbf import HOCBF, first_order_pair_rows
from hocbf_swarm.agents.hocbf import Rows
from hocbf_swarm.agents.margins import knowledge_errors, state_errors
from hocbf_swarm.agents.qp import QPStatus
from hocbf_swarm.models.base import Array, RobotModel
from hocbf_swarm.models.rules import backup_sampling_margin_m


class Backup:
    name = "backup"
    obstacle_kinds = ("box", "circle")  # closed forms along the braking segment

    def serves(self, model: RobotModel) -> str | None:
        if point_mass(model) is None or stops_within_a_step(model) or brakes_along_velocity(model):
            return None
        return (f"the {model.name} model neither stops within a step nor brakes its output along its velocity "
                "(brakes_along_velocity), as the backup barrier's braking paths assume: use control.barrier = "
                "\"hocbf\"")

    def sampling_margins(self, robot: RobotSetup) -> tuple[float, float]:
        if robot.model.relative_degree == 1:
            return FIRST_ORDER.sampling_margins(robot)  # what the output covers in a step
        one_end = backup_sampling_margin_m(robot.period_s, robot.accel_bound, robot.alpha,
                                           float(getattr(robot.model, "output_jerk_bound", 0.0)))
        return 2.0 * one_end, one_end

    def static_rows(self, robot: RobotSetup, state: RobotState) -> Rows:
        """Walls, boxes and circles along the braking path, now and after a step of braking
        (a kinematic robot's path is rest: the first-order rows, met at rest where h >= 0)."""
        if robot.model.relative_degree == 1:
            return FIRST_ORDER.static_rows(robot, state)
        p, v = state.y, state.y_dot
        o = robot.obstacles

        def barrier(p_: Array, v_: Array) -> backup.Backup:
            return backup.static_backup(p_, v_, robot.alpha, robot.lower, robot.upper, o.box_lower, o.box_upper,
                                        o.circle_centre, o.circle_radius, robot.r_safe)

        u_b = backup.braking_input(v, robot.alpha, robot.period_s)
        now = barrier(p, v)
        after = barrier(*backup.held(p, v, u_b, robot.period_s))
        return in_inputs(robot, state, backup.dcbf_rows(now.h, after, u_b, robot.period_s, robot.backup_gamma,
                                                        alpha=robot.alpha))

    def pair_rows(self, robot: RobotSetup, state: RobotState, near: Neighbours) -> Rows:
        return self.pair_rows_many(robot, [state], [near])[0]

    def pair_rows_many(self, robot: RobotSetup, states: list[RobotState], nears: list[Neighbours]) -> list[Rows]:
        """The neighbours' rows of several robots, in one pass over all their pairs (the
        products through BLAS, robot by robot: agents/batch.py)."""
        if robot.model.relative_degree == 1:
            return [self._stopping_rows(robot, s, n) for s, n in zip(states, nears)]
        flat = flatten(states, nears)
        if flat is None:
            return [self.pair_rows_many(robot, [s], [n])[0] for s, n in zip(states, nears)]
        y, y_dot, near = flat
        if robot.auto_margin:
            now = self._clearance(robot, near, near.age_s, near.speed_mps)
            after = self._clearance(robot, near, near.age_s + robot.period_s,
                                    near.speed_mps + near.accel_bound * robot.period_s)
            if near.fixed_radius_m is not None:  # robots known braked: their discs (agents/topology.braked_disc)
                now, after = now + near.fixed_radius_m, after + near.fixed_radius_m
        else:
            pos_err, _ = knowledge_errors(near, robot.period_s, False)
            now = after = robot.d_safe + pos_err
        if near.offsets_m is not None:  # a mixed swarm: j's output is up to l_j from its centre
            now, after = now + near.offsets_m, after + near.offsets_m
        assert y_dot is not None  # relative degree 2
        rows = self._rows(robot, np.stack([s.y_dot for s in states]), y, y_dot, near, nears, now, after)
        return [in_inputs(robot, st, r) for st, r in zip(states, rows)]

    @staticmethod
    def _stopping_rows(robot: RobotSetup, state: RobotState, near: Neighbours) -> Rows:
        """A kinematic robot's neighbour rows (module docstring). A neighbour that keeps its
        share of the pair stops when it must: its velocity leaves the row, and so does the
        widening for an error in it (the HOCBF's e_v / gamma); what its stale state may hide
        of where it is still widens the distance."""
        pos_err, vel_err = knowledge_errors(near, robot.period_s, robot.auto_margin)
        split = near.share < 1.0
        clearance = robot.d_safe + pos_err + np.where(split, 0.0, vel_err / robot.gamma)
        if near.offsets_m is not None:
            clearance = clearance + near.offsets_m
        if split.any():
            p = near.p
            if near.braking_accel_mps2 is not None:
                # A neighbour that brakes along its velocity (relative degree 2) keeps its share
                # by its braking path, which its own rows keep this robot's rest point from: the
                # pair's barrier is the distance to that path, a segment (agents/backup.py).
                gliding = split & np.isfinite(near.braking_accel_mps2)
                if gliding.any():
                    p = np.where(gliding[:, None], braking_segment_closest(state.y, near.p, near.v,
                                                                             near.braking_accel_mps2), p)
            near = dataclasses.replace(near, p=p, v=np.where(split[:, None], 0.0, near.v))
        return first_order_pair_rows(robot, state, near, clearance)

    @staticmethod
    def _clearance(robot: RobotSetup, near: Neighbours, age: Array, speed: Array) -> Array:
        """d_safe (with its sampling margin) widened by what j's stale state may hide: the
        position error, and the shift of j's braking path that a velocity error e_v can make
        (agents/backup.braking_path_shift_m; none for a kinematic j, which stops where it is)."""
        pos_err, vel_err = state_errors(age, speed, near.accel_bound, near.extrapolation, near.kinematic_speed_mps,
                                        near.kinematic_ramp_mps2)
        shift = backup.braking_path_shift_m(vel_err, speed, _alphas(robot, near),
                                            [k == "input" for k in near.extrapolation])
        if near.kinematic_speed_mps is not None:  # a kinematic neighbour's braking path is where it is: no shift
            shift = np.where(np.isfinite(near.kinematic_speed_mps), 0.0, shift)
        return robot.d_safe + pos_err + shift

    @staticmethod
    def _rows(robot: RobotSetup, v_robots: Array, p: Array, v: Array, near: Neighbours, nears: list[Neighbours],
              now_clearance: Array, after_clearance: Array) -> list[Rows]:
        """The discrete-time rows of the neighbours, now and at the end of the step; p, v are
        each pair's robot's (one row per pair), v_robots each robot's."""
        dt, alpha = robot.period_s, robot.alpha
        counts = [len(n) for n in nears]
        u_robots = backup.braking_input(v_robots, alpha, dt)
        u_b = np.repeat(u_robots, counts, axis=0)
        # Over the step j brakes too when it keeps its share of the pair, else it moves with
        # the estimate's u_hat_j ((3.41) on this barrier).
        share = near.share
        split = share < 1.0
        v_j, alpha_j = near.v, None
        if near.braking_accel_mps2 is not None:  # a mixed swarm: each neighbour brakes as its model does
            at_once = ~np.isfinite(near.braking_accel_mps2)  # a kinematic j keeping its share rests where it is
            v_j = np.where((split & at_once)[:, None], 0.0, near.v)
            alpha_j = _alphas(robot, near)  # a resting or u_hat-moving kinematic j: robot i's, as before
        u_j = np.where(split[:, None], backup.braking_input(v_j, alpha if alpha_j is None else alpha_j, dt), near.u_hat)
        # Now and at the end of the step, in one vectorised evaluation of 2k pairs.
        k = len(near)
        p_next, v_next = backup.held(p, v, u_b, dt)
        pj_next, vj_next = backup.held(near.p, v_j, u_j, dt)
        both = backup.pair_backup(np.concatenate([p, p_next]), np.concatenate([v, v_next]),
                                  np.concatenate([near.p, pj_next]), np.concatenate([v_j, vj_next]), alpha,
                                  np.concatenate([np.broadcast_to(now_clearance, (k,)),
                                                  np.broadcast_to(after_clearance, (k,))]),
                                  None if alpha_j is None else np.concatenate([alpha_j, alpha_j]))
        part = np.where(split, share, 1.0)
        out = []
        bounds = np.cumsum([0] + counts)
        for r, (a, b) in enumerate(zip(bounds[:-1], bounds[1:])):  # G @ u_b: robot by robot
            after = backup.Backup(both.h[k + a:k + b], both.grad_p[k + a:k + b], both.grad_v[k + a:k + b])
            # recovery pushes straight away from j's estimated output (agents/backup.dcbf_rows)
            out.append(backup.dcbf_rows(both.h[a:b], after, u_robots[r], dt, robot.backup_gamma, part[a:b],
                                        floor_slack=split[a:b], alpha=alpha, away=p[a:b] - near.p[a:b]))
        return out

    def on_infeasible(self, robot: RobotSetup, state: RobotState, qp, status):
        """Braking meets every row in the safe set: when the solver finds nothing (rows met
        with zero slack leave a degenerate set), it is the answer; when even braking breaks a
        row, some h < 0 already, and braking still stops the fall. A kinematic robot's braking
        is rest (u = 0, y' = 0 in whichever space the QP was posed)."""
        model = robot.model
        if model.inputs_are_output_accel:
            u_b = backup.braking_input(state.y_dot, robot.alpha, robot.period_s)
            return u_b, (QPStatus.BACKUP if qp.satisfies(u_b) else status), "backup"
        u_b = model.brake(state.x[None, :], robot.period_s)[0]
        seen = np.zeros(qp.dim) if model.relative_degree == 1 else u_b  # the dynamic unicycle's QP is in u
        return u_b, (QPStatus.BACKUP if qp.satisfies(seen) else status), "backup"


def _alphas(robot: RobotSetup, near: Neighbours) -> float | Array:
    """The braking capability of each neighbour's path: its model's in a mixed swarm (a
    kinematic one's, inf, left to the caller), else robot i's own."""
    if near.braking_accel_mps2 is None:
        return robot.alpha
    return np.where(np.isfinite(near.braking_accel_mps2), near.braking_accel_mps2, robot.alpha)


def braking_segment_closest(y: Array, p: Array, v: Array, alpha: Array) -> Array:
    """The point of each braking path p + v t - (alpha/2) e t^2 (a segment from p to its stop
    p + v ||v|| / (2 alpha)) closest to y: (k, d) for k paths."""
    speed = np.sqrt(np.einsum("kd,kd->k", v, v))
    with np.errstate(invalid="ignore", divide="ignore"):
        segment = v * np.where(np.isfinite(alpha), speed / (2.0 * alpha), 0.0)[:, None]
    length2 = np.einsum("kd,kd->k", segment, segment)
    along = np.einsum("kd,kd->k", y[None, :] - p, segment) / np.where(length2 > 0, length2, 1.0)
    return p + np.clip(along, 0.0, 1.0)[:, None] * segment


FIRST_ORDER = HOCBF()  # a kinematic robot's rows: h' + gamma h >= 0 (relative degree 1)


def stops_within_a_step(model: RobotModel) -> bool:
    """A kinematic robot: relative degree 1, rest one admissible input away."""
    return model.relative_degree == 1 and not math.isfinite(model.braking_accel)


def brakes_along_velocity(model: RobotModel) -> bool:
    """A robot whose output (its centre) brakes along its velocity at braking_accel."""
    return (model.relative_degree == 2 and bool(getattr(model, "brakes_along_velocity", False))
            and model.output_offset_m == 0 and math.isfinite(model.braking_accel))


def in_inputs(robot: RobotSetup, state: RobotState, rows: Rows) -> Rows:
    """Rows made in y'' (A y'' >= b) as rows in u, through y'' = drift + G u (as they are for a
    double integrator, whose u is y'')."""
    if robot.model.inputs_are_output_accel:
        return rows
    return Rows(rows.A @ state.gain, rows.b - rows.A @ state.drift)
