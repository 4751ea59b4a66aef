"""Building one robot's barrier rows by hand, for the tests that check them against finite
differences (tests/test_models.py, tests/test_obstacle_kinds.py)."""

from __future__ import annotations

import numpy as np

from hocbf_swarm.agents.barriers.base import Neighbours, RobotSetup, RobotState
from hocbf_swarm.agents.barriers.hocbf import HOCBF
from hocbf_swarm.agents.hocbf import Rows
from hocbf_swarm.geometry.obstacles import ObstacleArrays


def setup_for(model, gamma: float, d_safe: float = 0.0, r_safe: float = 0.0, obstacles=()) -> RobotSetup:
    return RobotSetup(model, 2, 0.02, gamma, 1.0, 10.0, 1.0, float(model.accel_bound), d_safe, r_safe,
                      ObstacleArrays.from_obstacles(list(obstacles), 2), None, None, False)


def state_of(model, x: np.ndarray) -> RobotState:
    outs = model.output(x[None, :])
    drift, gain = model.output_affine(x[None, :])
    return RobotState(x, outs[0][0], outs[1][0] if model.relative_degree == 2 else None, drift[0], gain[0])


def neighbours(p, v, u_hat, share=1.0) -> Neighbours:
    k = len(p)
    return Neighbours(np.asarray(p, float), np.asarray(v, float), np.asarray(u_hat, float), np.full(k, share),
                      np.zeros(k), np.zeros(k), np.zeros(k), ("none",) * k, np.ones(k), None, None)


def pair_rows(model, x: np.ndarray, p_j, v_j, u_j, d_safe: float, gamma: float, share: float = 1.0) -> Rows:
    """The HOCBF rows of robot (model, x) against neighbours at world-frame (p_j, v_j, u_j)."""
    robot = setup_for(model, gamma, d_safe=d_safe)
    return HOCBF().pair_rows(robot, state_of(model, x), neighbours(p_j, v_j, u_j, share))


def static_rows(model, x: np.ndarray, obstacle, r_safe: float, gamma: float) -> Rows:
    """The HOCBF rows of robot (model, x) against one obstacle (no walls)."""
    return HOCBF().static_rows(setup_for(model, gamma, r_safe=r_safe, obstacles=[obstacle]), state_of(model, x))
