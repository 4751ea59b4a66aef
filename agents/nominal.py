"""Nominal goal-tracking input: the PD law (3.43), u_nom = -k_p (p - p_des) - k_v v."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]


def pd_nominal(p: Array, v: Array, p_des: Array, kp: float, kv: float) -> Array:
    """(3.43); broadcasts over leading axes so it serves one robot or a whole swarm."""
    return -kp * (np.asarray(p) - np.asarray(p_des)) - kv * np.asarray(v)


def keep_right_bias(p: Array, p_nbrs: Array, goal: Array, gain: float, radius: float,
                    d_safe: float) -> Array:
    """A sidestep that breaks the symmetric deadlocks of CBF-QPs (not in the thesis).

    Two robots whose PD inputs point straight through each other stop face to face: the
    HOCBF blocks the approach and nothing pushes sideways. For every neighbour j within
    `radius` that lies ahead (towards the goal), this adds `gain` times a unit vector
    perpendicular to p_j - p_i, turned clockwise in the horizontal plane ("keep right"),
    weighted from 1 at d_safe to 0 at `radius`. All robots use the same hand, so two robots
    that meet sidestep in opposite directions and pass. gain = 0 gives the pure (3.43).
    """
    bias = np.zeros_like(p)
    if gain == 0.0 or len(p_nbrs) == 0:
        return bias
    rel = p_nbrs - p[None, :]
    dist = np.linalg.norm(rel, axis=1)
    ahead = rel @ (goal - p) > 0
    weight = np.clip((radius - dist) / max(radius - d_safe, 1e-9), 0.0, 1.0) * ahead
    unit = rel / np.maximum(dist, 1e-9)[:, None]
    right = np.zeros_like(unit)
    right[:, 0], right[:, 1] = unit[:, 1], -unit[:, 0]  # clockwise about the vertical axis
    return gain * (weight[:, None] * right).sum(axis=0)
