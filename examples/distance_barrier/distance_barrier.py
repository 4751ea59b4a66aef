"""An example of a user's barrier: the HOCBF on the distance itself.

    h_ij = ||p_i - p_j|| - D

instead of the thesis's squared form ||p_i - p_j||^2 - D^2. With n = (p_i - p_j) / d and
dv = v_i - v_j, h' = n . dv and h'' = (||dv||^2 - (n . dv)^2) / d + n . (u_i - u_j), so with
alpha_1(s) = alpha_2(s) = gamma s the condition psi_2 >= 0 is the row

    n . u_i >= -(curvature + 2 gamma h' + gamma^2 h) + n . u_hat_j        (3.41 on this h)

for a point mass (the double integrator). Walls and obstacles keep the thesis's rows (the
built-in HOCBF, composed). The rows grow linearly with the distance where the squared form
grows quadratically: the same safe set, a different approach to its boundary.

Install it beside hocbf-swarm (`pip install examples/distance_barrier`) and run with
`--set control.barrier=distance_hocbf`.
"""

from __future__ import annotations

import numpy as np

from hocbf_swarm.agents.barriers.base import Neighbours, RobotSetup, RobotState, point_mass
from hocbf_swarm.agents.barriers.hocbf import HOCBF
from hocbf_swarm.agents.hocbf import Rows
from hocbf_swarm.agents.margins import knowledge_errors


class DistanceHOCBF:
    name = "distance_hocbf"
    obstacle_kinds = None  # walls and obstacles as the built-in HOCBF has them: every kind

    def __init__(self) -> None:
        self.static = HOCBF()

    def serves(self, model) -> str | None:
        return point_mass(model)

    def sampling_margins(self, robot: RobotSetup) -> tuple[float, float]:
        return self.static.sampling_margins(robot)

    def static_rows(self, robot: RobotSetup, state: RobotState) -> Rows:
        return self.static.static_rows(robot, state)

    def pair_rows(self, robot: RobotSetup, state: RobotState, near: Neighbours) -> Rows:
        pos_err, vel_err = knowledge_errors(near, robot.period_s, robot.auto_margin)
        clearance = robot.d_safe + pos_err + vel_err / robot.gamma
        dp = state.y[None, :] - near.p
        dv = state.y_dot[None, :] - near.v
        d = np.maximum(np.sqrt(np.einsum("kd,kd->k", dp, dp)), 1e-9)
        n = dp / d[:, None]
        h = d - clearance
        h_dot = np.einsum("kd,kd->k", n, dv)
        curvature = (np.einsum("kd,kd->k", dv, dv) - h_dot**2) / d
        g = robot.gamma
        b = near.share * -(curvature + 2.0 * g * h_dot + g**2 * h) + np.einsum("kd,kd->k", n, near.u_hat)
        return Rows(n, b)

    def on_infeasible(self, robot, state, qp, status):
        return None  # the controller's fallback
