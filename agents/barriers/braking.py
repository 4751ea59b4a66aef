"""The braking-distance barrier of Wang, Ames and Egerstedt (2017), for double integrators
(the math and its derivation: agents/braking.py).

Every row is n . u_i >= b with the unit normal n of a distance d: walls, boxes and circles with
robot i's own capability alpha_i (an obstacle does not brake), pairs with A = 2 alpha (both
brake), robot i enforcing its `share` of the pair with u_hat_j (3.41) for the rest. A stale
neighbour is taken at its worst within the bounds of what is known: nearer by the position
error, closing faster by the speed error (`braking.worst_case`).

Margins (`control.margin = "auto"`): h >= 0 gives d' >= -sqrt(2 A (d - D')); the worst
d_k - D' over a hold interval T is A T^2 / 2, whence d >= D' - (A + A_rel) T^2 / 2, A the
barrier's capability, A_rel the relative acceleration (2 u_max for a pair, u_max for an obstacle).
"""

from __future__ import annotations

from hocbf_swarm.agents import braking
from hocbf_swarm.agents.barriers.base import Neighbours, RobotSetup, RobotState, no_rows, point_mass, stack
from hocbf_swarm.agents.hocbf import Rows
from hocbf_swarm.agents.margins import knowledge_errors
from hocbf_swarm.models.base import RobotModel


class BrakingDistance:
    name = "braking"
    obstacle_kinds = ("box", "circle")  # closed forms for these; other kinds need the HOCBF

    def serves(self, model: RobotModel) -> str | None:
        return point_mass(model)

    def sampling_margins(self, robot: RobotSetup) -> tuple[float, float]:
        T, a, alpha = robot.period_s, robot.accel_bound, robot.alpha
        return 0.5 * (2 * alpha + 2.0 * a) * T**2, 0.5 * (alpha + a) * T**2

    def static_rows(self, robot: RobotSetup, state: RobotState) -> Rows:
        """Walls, boxes and circles: an obstacle does not brake, so the robot's own capability
        alpha_i is all there is (A = alpha_i)."""
        p, v = state.y, state.y_dot
        parts = []
        if robot.lower is not None:
            parts.append(braking.wall_distance(p, v, robot.lower, robot.upper))
        o = robot.obstacles
        if len(o.box_lower):
            parts.append(braking.box_distance(p, v, o.box_lower, o.box_upper))
        if len(o.circle_centre):
            parts.append(braking.circle_distance(p, v, o.circle_centre, o.circle_radius))
        if not parts:
            return no_rows(robot.dim)
        return stack([braking.braking_rows(d, robot.r_safe, robot.alpha, robot.braking_gamma) for d in parts],
                     robot.dim)

    def pair_rows(self, robot: RobotSetup, state: RobotState, near: Neighbours) -> Rows:
        pos_err, vel_err = knowledge_errors(near, robot.period_s, robot.auto_margin)
        dist = braking.worst_case(braking.pair_distance(state.y, state.y_dot, near.p, near.v), pos_err, vel_err)
        return braking.braking_rows(dist, robot.d_safe, 2 * robot.alpha, robot.braking_gamma, near.share, near.u_hat)

    def on_infeasible(self, robot: RobotSetup, state: RobotState, qp, status):
        return None  # the controller's fallback (control.fallback)
