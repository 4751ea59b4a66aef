"""The thesis's barrier: HOCBF rows (3.16), (3.40), (3.41) on the safety output of any model.

h is the squared distance form of each constraint on robot i's safety output y (models/base.py):
h_ij = ||y_i - y_j||^2 - D^2 for a neighbour, dist(y, O)^2 - r^2 for an obstacle (3.39),
e|e| - r^2 for the signed distance e to a wall. With alpha_1(s) = alpha_2(s) = gamma s and
y^(r) = drift + G u (r the output's relative degree):

- r = 2 (double integrator, dynamic unicycle): psi_2 = h'' + 2 gamma h' + gamma^2 h >= 0,
  h'' = (the u-free curvature term) + grad h . (drift + G u) [- grad h . u_hat_j for a pair],
  so  A = grad h G,  b = -(curvature + grad h . drift + 2 gamma h' + gamma^2 h) [+ grad h . u_hat_j];
  for the double integrator (G = I, drift = 0) these are agents/hocbf.py's rows exactly;
- r = 1 (kinematic unicycle and differential drive at the look-ahead point, omni at the
  centre): h' + gamma h >= 0, h' = grad h . (drift + G u - y_j'), so
  A = grad h G,  b = -(grad h . (drift - y_j') + gamma h).

`share` scales a pair's u-free part (reciprocal responsibility, agents/estimators.py). Rows
come in one order: walls (the lower ones first), boxes, circles, other obstacle kinds (each
through its kind's closest point, geometry/obstacle_kinds.py), then the neighbours.

Margins (`control.margin = "auto"`): at relative degree 2 with ||y''|| <= a the distance can
drop by A_rel T^2 / 2 over a hold interval T (A_rel = 2a for a pair, a for an obstacle:
agents/margins.py); at relative degree 1 by what the output covers, T max||y'|| (twice for
a pair). The neighbours' stale states widen D by the position error and by the velocity error
over gamma (psi_1 loses 2 d e_v near d ~ D).
"""

from __future__ import annotations

import numpy as np

from hocbf_swarm.agents import hocbf
from hocbf_swarm.agents.barriers.base import Neighbours, RobotSetup, RobotState, flatten, no_rows, split_rows, stack
from hocbf_swarm.agents.hocbf import Barrier as Values
from hocbf_swarm.agents.hocbf import Rows
from hocbf_swarm.agents.margins import knowledge_errors
from hocbf_swarm.geometry.obstacle_kinds import kind_of
from hocbf_swarm.models.base import Array, RobotModel


class HOCBF:
    name = "hocbf"
    obstacle_kinds = None  # every kind: each through its closest point

    def serves(self, model: RobotModel) -> str | None:
        if model.relative_degree in (1, 2):
            return None
        return f"the HOCBF here has relative degree 1 or 2; the {model.name} model's output has {model.relative_degree}"

    def sampling_margins(self, robot: RobotSetup) -> tuple[float, float]:
        """(pair, obstacle) widening of the safety distances (module docstring)."""
        T = robot.period_s
        if robot.model.relative_degree == 2:
            a = robot.accel_bound
            return 0.5 * (2.0 * a) * T**2, 0.5 * a * T**2
        reach = T * float(robot.model.speed_bound)
        return 2.0 * reach, reach

    # -- walls and obstacles (3.40) -------------------------------------------------------
    def static_rows(self, robot: RobotSetup, state: RobotState, walls: Rows | None = None) -> Rows:
        """The rows of the walls (lower ones first) and the obstacles; `walls`: the wall rows
        if the caller has made them already (`static_rows_many`)."""
        if robot.model.relative_degree == 1:
            return self._static_rows_first_order(robot, state)
        y, y_dot = state.y, state.y_dot
        parts = [] if walls is None else [walls]
        if robot.lower is not None and walls is None:
            parts.append(self._rows(robot, state, hocbf.wall_barrier(y, y_dot, robot.lower, robot.upper, robot.r_safe)))
        o = robot.obstacles
        if len(o.box_lower):
            parts.append(self._rows(robot, state, hocbf.box_barrier(y, y_dot, o.box_lower, o.box_upper, robot.r_safe)))
        if len(o.circle_centre):
            parts.append(self._rows(robot, state, hocbf.circle_barrier(y, y_dot, o.circle_centre, o.circle_radius,
                                                                       robot.r_safe)))
        if o.others:
            parts.append(self._rows(robot, state, point_barrier(y, y_dot, *other_kind_points(robot, y))))
        return stack(parts, state.gain.shape[-1])

    def static_rows_many(self, robot: RobotSetup, states: list[RobotState]) -> list[Rows]:
        """`static_rows` of several robots: a double integrator's walls for all of them in one
        pass (their normals are unit axes, so y' through them is exact without BLAS), each
        robot's obstacles robot by robot."""
        if not (robot.model.relative_degree == 2 and robot.model.inputs_are_output_accel and robot.lower is not None):
            return [self.static_rows(robot, s) for s in states]
        walls = hocbf.wall_barrier_many(np.stack([s.y for s in states]), np.stack([s.y_dot for s in states]),
                                        robot.lower, robot.upper, robot.r_safe)
        rows = hocbf.hocbf_rows(walls, robot.gamma)
        return [self.static_rows(robot, st, Rows(rows.A[r], rows.b[r])) for r, st in enumerate(states)]

    def _rows(self, robot: RobotSetup, state: RobotState, values: Values, offset: Array | float = 0.0) -> Rows:
        """psi_2 >= 0 on barrier values of the output (relative degree 2)."""
        if robot.model.inputs_are_output_accel:  # y'' = u: the rows of agents/hocbf.py as they are
            return hocbf.hocbf_rows(values, robot.gamma, offset)
        drift = values.h_ddot_drift + values.grad_u @ state.drift
        b = -(drift + 2.0 * robot.gamma * values.h_dot + robot.gamma**2 * values.h) + offset
        return Rows(values.grad_u @ state.gain, b)

    def _static_rows_first_order(self, robot: RobotSetup, state: RobotState) -> Rows:
        y = state.y
        h_parts, grad_parts = [], []
        if robot.lower is not None:
            e = np.concatenate([y - robot.lower, robot.upper - y])
            h_parts.append(e * np.abs(e) - robot.r_safe**2)
            grad_parts.append(2.0 * np.abs(e)[:, None] * hocbf.wall_directions(len(y)))
        o = robot.obstacles
        if len(o.box_lower):
            e = y[None, :] - np.clip(y[None, :], o.box_lower, o.box_upper)
            h_parts.append(np.einsum("kd,kd->k", e, e) - robot.r_safe**2)
            grad_parts.append(2.0 * e)
        if len(o.circle_centre):
            e = y[None, :] - o.circle_centre
            h_parts.append(np.einsum("kd,kd->k", e, e) - (o.circle_radius + robot.r_safe) ** 2)
            grad_parts.append(2.0 * e)
        if o.others:
            points, radii, _ = other_kind_points(robot, y)
            e = y[None, :] - points
            h_parts.append(np.einsum("kd,kd->k", e, e) - radii**2)
            grad_parts.append(2.0 * e)
        if not h_parts:
            return no_rows(state.gain.shape[-1])
        h, grad = np.concatenate(h_parts), np.concatenate(grad_parts)
        return Rows(grad @ state.gain, -(grad @ state.drift + robot.gamma * h))

    # -- neighbours (3.41) ------------------------------------------------------------------
    def pair_rows(self, robot: RobotSetup, state: RobotState, near: Neighbours) -> Rows:
        clearance = self._clearance(robot, near)
        if robot.model.relative_degree == 1:
            return first_order_pair_rows(robot, state, near, clearance)
        if robot.model.inputs_are_output_accel:
            return hocbf.pair_rows(state.y, state.y_dot, near.p, near.v, near.u_hat, clearance, robot.gamma,
                                   share=near.share)
        values = hocbf.pair_barrier(state.y, state.y_dot, near.p, near.v, clearance)
        neighbour_term = np.einsum("kd,kd->k", values.grad_u, near.u_hat)  # = 2 dy . u_hat_j
        rows = self._rows(robot, state, values)
        return Rows(rows.A, near.share * rows.b + neighbour_term)

    def pair_rows_many(self, robot: RobotSetup, states: list[RobotState], nears: list[Neighbours]) -> list[Rows]:
        """`pair_rows` of several robots: a double integrator's in one pass over all pairs
        (nothing in it goes through BLAS), another model's robot by robot (its gain does)."""
        point_mass = robot.model.relative_degree == 2 and robot.model.inputs_are_output_accel
        flat = flatten(states, nears) if point_mass else None
        if flat is None:
            return [self.pair_rows(robot, s, n) for s, n in zip(states, nears)]
        y, y_dot, near = flat
        rows = hocbf.pair_rows(y, y_dot, near.p, near.v, near.u_hat, self._clearance(robot, near), robot.gamma,
                               share=near.share)
        return split_rows(rows, nears)

    @staticmethod
    def _clearance(robot: RobotSetup, near: Neighbours) -> Array:
        """D of each pair: d_safe widened by what is stale about the neighbour (module docstring)."""
        pos_err, vel_err = knowledge_errors(near, robot.period_s, robot.auto_margin)
        clearance = robot.d_safe + pos_err + vel_err / robot.gamma
        return clearance + near.offsets_m if near.offsets_m is not None else clearance

    def on_infeasible(self, robot: RobotSetup, state: RobotState, qp, status):
        return None  # the controller's fallback (control.fallback)


def first_order_pair_rows(robot: RobotSetup, state: RobotState, near: Neighbours, clearance: Array) -> Rows:
    """h' + gamma h >= 0 for each neighbour at relative degree 1 (module docstring), h with
    the distance `clearance` per pair; y_j' is the neighbour's velocity as estimated."""
    dy = state.y[None, :] - near.p
    h = np.einsum("kd,kd->k", dy, dy) - clearance**2
    grad = 2.0 * dy
    free = np.einsum("kd,kd->k", grad, state.drift[None, :] - near.v)
    return Rows(grad @ state.gain, near.share * -(free + robot.gamma * h))


def other_kind_points(robot: RobotSetup, y: Array) -> tuple[Array, Array, Array]:
    """Obstacles of kinds beyond boxes and circles as the points y is kept from: each kind's
    closest point, the distance to keep (its extra radius + r_safe), and the projection under
    which y - point moves with y (geometry/obstacle_kinds.py)."""
    points, radii, moving = [], [], []
    for _, obstacle in robot.obstacles.others:
        point, extra, projection = kind_of(obstacle.kind).closest(y, obstacle)
        points.append(point)
        radii.append(extra + robot.r_safe)
        moving.append(projection)
    return np.array(points), np.array(radii), np.array(moving)


def point_barrier(y: Array, y_dot: Array, points: Array, radii: Array, moving: Array) -> Values:
    """h = ||y - q||^2 - r^2 against static points q, along the output (relative degree 2):
    y - q moves with y under the projections `moving` (k, d, d), so h'' has 2 ||P y'||^2."""
    dy = y[None, :] - points
    ddy = y_dot - np.zeros_like(points)
    h = np.einsum("kd,kd->k", dy, dy) - np.asarray(radii) ** 2
    h_dot = 2.0 * np.einsum("kd,kd->k", dy, ddy)
    projected = np.einsum("kij,kj->ki", moving, ddy)
    return Values(h, h_dot, 2.0 * np.einsum("kd,kd->k", projected, projected), 2.0 * dy)
