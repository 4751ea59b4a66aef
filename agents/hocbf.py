"""Higher-Order Control Barrier Function rows for double integrators (thesis §3.3-3.5).

Every barrier here has relative degree two under p' = v, v' = u (3.35). With
alpha_1(s) = alpha_2(s) = gamma*s the auxiliary functions of (3.16) are

    psi_0 = h,   psi_1 = h' + gamma*h,   psi_2 = h'' + 2*gamma*h' + gamma^2*h,

and h'' = drift + grad_u . u_i (+ the neighbour's term). The HOCBF condition psi_2 >= 0,
(3.40)/(3.41), is therefore one affine row  A u_i >= b  per barrier, with

    A = grad_u,   b = -(drift + 2*gamma*h' + gamma^2*h)   [- grad_uj . u_hat_j for pairs].

All functions are vectorised over barriers and work in R^2 and R^3 (the dimension is the
last axis). Rows are returned unnormalised; `qp.SafetyQP` normalises them.
"""

from __future__ import annotations

from functools import lru_cache
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]


class Barrier(NamedTuple):
    """Values of k barriers along the dynamics: h, dh/dt, the u-free part of d2h/dt2, and
    the gradient of d2h/dt2 with respect to u_i (shape (k, d))."""

    h: Array
    h_dot: Array
    h_ddot_drift: Array
    grad_u: Array


class Rows(NamedTuple):
    """Affine HOCBF constraints A u >= b; A has shape (k, d), b shape (k,)."""

    A: Array
    b: Array


def hocbf_rows(barrier: Barrier, gamma: float, offset: Array | float = 0.0) -> Rows:
    """psi_2 >= 0 for alpha_1 = alpha_2 = gamma*s (3.16), as rows A u >= b.

    `offset` is the u-independent part of h'' that the caller moves to the right-hand side,
    e.g. the neighbour's term -L_gj psi_1 u_hat_j of (3.41).
    """
    b = -(barrier.h_ddot_drift + 2.0 * gamma * barrier.h_dot + gamma**2 * barrier.h) + offset
    return Rows(barrier.grad_u, b)


def pair_barrier(p_i: Array, v_i: Array, p_j: Array, v_j: Array, d_safe: float) -> Barrier:
    """h_ij = ||p_i - p_j||^2 - d_safe^2 (3.29)/(3.38) seen from robot i, for k neighbours.

    p_j, v_j have shape (k, d); p_i, v_i are robot i's (d,), or one per pair (k, d) (a batch
    of robots: agents/batch.py). The neighbour input enters h'' as -2 dp . u_j; see
    `pair_rows` for how it is replaced by the estimate u_hat_j (3.41).
    """
    dp = p_i - p_j
    dv = v_i - v_j
    h = np.einsum("kd,kd->k", dp, dp) - d_safe**2
    h_dot = 2.0 * np.einsum("kd,kd->k", dp, dv)
    drift = 2.0 * np.einsum("kd,kd->k", dv, dv)
    return Barrier(h, h_dot, drift, 2.0 * dp)


def pair_rows(
    p_i: Array, v_i: Array, p_j: Array, v_j: Array, u_hat_j: Array, d_safe: float | Array,
    gamma: float, share: float | Array = 1.0,
) -> Rows:
    """Decentralised inter-robot HOCBF rows (3.41): u_j replaced by the estimate u_hat_j.

    h'' = drift + 2 dp . u_i - 2 dp . u_j, so the term -L_gj psi_1 u_hat_j = 2 dp . u_hat_j
    moves to the right-hand side. With `share` < 1 robot i enforces only that fraction of
    the u-free part of psi_2 (reciprocal responsibility: two robots with share 1/2 and
    u_hat = 0 together enforce the whole constraint). `d_safe` may differ per neighbour.
    """
    bar = pair_barrier(p_i, v_i, p_j, v_j, d_safe)
    neighbour_term = np.einsum("kd,kd->k", bar.grad_u, u_hat_j)  # = 2 dp . u_hat_j
    rows = hocbf_rows(bar, gamma)
    return Rows(rows.A, np.asarray(share) * rows.b + neighbour_term)


def circle_barrier(p: Array, v: Array, centres: Array, radii: Array, r_safe: float) -> Barrier:
    """h = ||p - c_k||^2 - (rho_k + r_safe)^2 for circular obstacles (3.30)."""
    e = p[None, :] - centres
    h = np.einsum("kd,kd->k", e, e) - (radii + r_safe) ** 2
    h_dot = 2.0 * e @ v
    drift = np.full(len(centres), 2.0 * float(v @ v))
    return Barrier(h, h_dot, drift, 2.0 * e)


def box_barrier(p: Array, v: Array, lower: Array, upper: Array, r_safe: float) -> Barrier:
    """h = dist(p, box_k)^2 - r_safe^2 through the closest point (3.39), axis-aligned boxes.

    With q = clip(p, lower, upper) and e = p - q, dist^2 = ||e||^2. Along an axis where p is
    outside the slab the distance grows with p, elsewhere it is flat, so
    h' = 2 e . v and h'' = 2 sum_{clipped axes} v^2 + 2 e . u. Inside a box e = 0: h < 0
    and the row 0 . u >= b > 0 is infeasible, which the QP reports.
    """
    q = np.clip(p[None, :], lower, upper)
    e = p[None, :] - q
    clipped = (p[None, :] < lower) | (p[None, :] > upper)
    h = np.einsum("kd,kd->k", e, e) - r_safe**2
    h_dot = 2.0 * e @ v
    drift = 2.0 * (clipped * (v[None, :] ** 2)).sum(axis=1)
    return Barrier(h, h_dot, drift, 2.0 * e)


@lru_cache(maxsize=4)
def wall_directions(d: int) -> Array:
    """The inward normals of the 2d walls, lower walls first (a constant per dimension)."""
    eye = np.eye(d)
    out = np.concatenate([eye, -eye])
    out.flags.writeable = False
    return out


def wall_barrier(p: Array, v: Array, lower: Array, upper: Array, r_safe: float) -> Barrier:
    """The workspace walls as virtual obstacles: 2d barriers, the lower walls first.

    For the signed distance e to a wall (positive inside the workspace),
    h = e|e| - r_safe^2, which equals dist^2 - r_safe^2 inside, keeps (3.39)'s units, and
    stays negative (and pushing inwards) for a robot that has left the workspace.
    h' = 2|e| e',  h'' = 2 sign(e) e'^2 + 2|e| e''.
    """
    direction = wall_directions(p.shape[0])  # de/dp, shape (2d, d)
    e = np.concatenate([p - lower, upper - p])  # signed distances, shape (2d,)
    e_dot = direction @ v
    abs_e = np.abs(e)
    h = e * abs_e - r_safe**2
    h_dot = 2.0 * abs_e * e_dot
    drift = 2.0 * np.sign(e) * e_dot**2
    return Barrier(h, h_dot, drift, 2.0 * abs_e[:, None] * direction)


def wall_barrier_many(p: Array, v: Array, lower: Array, upper: Array, r_safe: float) -> Barrier:
    """`wall_barrier` for B robots at once: p, v of shape (B, d); every array gains a leading
    robot axis. The same values as robot by robot: y' along a wall's normal (a unit axis, +-1)
    is a component of v, exactly what the product with the normals gives, but for the sign of
    a zero (a robot at rest), which the rows (`hocbf_rows`) do not keep: they are the same bits."""
    direction = wall_directions(p.shape[1])
    e = np.concatenate([p - lower, upper - p], axis=1)  # (B, 2d)
    e_dot = np.concatenate([v, -v], axis=1)
    abs_e = np.abs(e)
    h = e * abs_e - r_safe**2
    h_dot = 2.0 * abs_e * e_dot
    drift = 2.0 * np.sign(e) * e_dot**2
    return Barrier(h, h_dot, drift, 2.0 * abs_e[:, :, None] * direction)
