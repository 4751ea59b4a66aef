"""Inter-robot barrier rows for any robot model (the barrier half of the model seam).

h_ij = ||y_i - y_j||^2 - D^2 on the safety outputs (models/base.py), D = d_safe plus both
robots' output offsets. What robot i needs of neighbour j is world-frame only: y_j, its
velocity y_j', and (when i's model has relative degree 2) an estimate of y_j'' (the u_hat_j
of (3.41), as an acceleration). So the estimators stay model-agnostic, and mixed pairs work.

Relative degree r of h_ij in u_i is robot i's model's (y_i^(r) = drift_i + G_i u_i):
- r = 1 (kinematic unicycle / diff drive at the look-ahead point, omni at the centre), a
  first-order CBF:  h' + gamma h >= 0,
  h' = 2 dy . (drift_i + G_i u_i - y_j');
- r = 2 (double integrator, dynamic unicycle), the HOCBF of (3.16) with
  alpha_1 = alpha_2 = gamma s, as in agents/hocbf.py:  psi_2 = h'' + 2 gamma h' + gamma^2 h >= 0,
  h'' = 2 ||dy'||^2 + 2 dy . (drift_i + G_i u_i - y_j'').
Rows come as A u_i >= b (A: (k, nu_i)); `share` scales the u-free part as in
agents.hocbf.pair_rows (reciprocal responsibility).
"""

from __future__ import annotations

import numpy as np

from hocbf_swarm.agents.hocbf import Rows
from hocbf_swarm.models.base import Array


def pair_rows_for_model(model, x_i: Array, y_j: Array, y_j_dot: Array, y_j_ddot_hat: Array | None,
                        d_safe: float | Array, gamma: float, share: float | Array = 1.0,
                        moving: Array | None = None) -> Rows:
    """Rows of robot i (state x_i, shape (nx,)) against k neighbours (y_j, y_j_dot: (k, d)).

    `moving` (k, d) of 0/1 marks the axes along which dy moves with y_i (all of them for a
    pair or a circle; for a box through its closest point, only the clipped axes): h'' then
    has 2 sum(moving dy'^2) where a pair has 2 ||dy'||^2 (agents/hocbf.box_barrier). Or
    (k, d, d) projections P with dy' = P (y_i' - y_j') (a slanted wall's normal,
    geometry/obstacle_kinds.py): h'' has 2 ||P dy'||^2."""
    x = x_i[None, :]
    outputs = model.output(x)
    drift, gain = model.output_affine(x)
    dy = outputs[0] - y_j  # (k, d)
    h = np.einsum("kd,kd->k", dy, dy) - np.asarray(d_safe) ** 2
    A = 2.0 * dy @ gain[0]  # (k, nu)
    if model.relative_degree == 1:
        free = 2.0 * np.einsum("kd,kd->k", dy, drift - y_j_dot)
        b = -(free + gamma * h)
        return Rows(A, np.asarray(share) * b)
    if model.relative_degree == 2:
        if y_j_ddot_hat is None:
            raise ValueError("a relative-degree-2 model needs the neighbours' estimated accelerations")
        ddy = outputs[1] - y_j_dot
        h_dot = 2.0 * np.einsum("kd,kd->k", dy, ddy)
        if moving is None:
            quad = np.einsum("kd,kd->k", ddy, ddy)
        elif moving.ndim == 3:  # dy' = P ddy, and h' = 2 dy . ddy still as dy = P dy
            projected = np.einsum("kij,kj->ki", moving, ddy)
            quad = np.einsum("kd,kd->k", projected, projected)
        else:
            quad = np.einsum("kd,kd->k", moving * ddy, ddy)
        drift_h = 2.0 * quad + 2.0 * np.einsum("kd,kd->k", dy, drift)
        neighbour = 2.0 * np.einsum("kd,kd->k", dy, y_j_ddot_hat)
        b = -(drift_h + 2.0 * gamma * h_dot + gamma**2 * h)
        return Rows(A, np.asarray(share) * b + neighbour)
    raise ValueError(f"relative degree {model.relative_degree} is not supported (1 or 2)")


def box_rows_for_model(model, x_i: Array, lower: Array, upper: Array, clearance_m: float, gamma: float) -> Rows:
    """h = dist(y_i, box)^2 - clearance^2 through the closest point (3.39) for any model: a
    pair row against the (static) closest point, with only the clipped axes moving."""
    y = model.output(x_i[None, :])[0][0]
    lower, upper = np.atleast_2d(lower), np.atleast_2d(upper)
    closest = np.clip(y[None, :], lower, upper)
    moving = ((y[None, :] < lower) | (y[None, :] > upper)).astype(float)
    zeros = np.zeros_like(closest)
    return pair_rows_for_model(model, x_i, closest, zeros, zeros, clearance_m, gamma, moving=moving)
