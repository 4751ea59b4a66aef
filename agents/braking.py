"""Braking-distance barriers for double integrators with bounded acceleration.

Wang, Ames and Egerstedt, "Safety barrier certificates for collisions-free multirobot
systems", IEEE T-RO 33(3), 2017 (WAE), build the barrier from what braking can still do.
Two robots at distance d = ||p_i - p_j|| closing at speed -d' (d' = n . (v_i - v_j), n the
unit vector from j to i) can still stop before d = D_s if they brake along n with their
combined capability A = alpha_i + alpha_j: then d'^2 / (2A) <= d - D_s. Their barrier is

    h_ij = sqrt(2 A (d - D_s)) + d'                                  (WAE, pairwise h)

and the zeroing-CBF condition h' >= -kappa(h) with WAE's kappa(h) = gamma h^3 gives, with
h' = A d' / sqrt(2 A (d - D_s)) + (||dv||^2 - d'^2) / d + n . (u_i - u_j),

    -dp . (u_i - u_j) <= gamma h^3 d + A dp . dv / sqrt(2A(d - D_s)) + ||dv||^2 - (dp . dv)^2/d^2

(dp = p_i - p_j), WAE's pairwise constraint, of relative degree one in u_i. WAE split it in
proportion to the braking capabilities: robot i enforces the fraction alpha_i / A of the
right-hand side on its own input and assumes nothing of u_j (`share`); with u_hat_j and
share 1 it is (3.41)'s rule applied to this barrier instead.

(The stored copy of WAE gave the abstract only, so the forms above are derived here, not
copied with the paper's equation numbers; h agrees with MathWorks' documentation of WAE's
barrier certificate, and every row is checked against finite differences in the tests.)

The same construction serves every barrier whose distance d(p) has a gradient n and a
curvature term v^T (d^2 d / dp^2) v (`Distance`): walls (flat), boxes (closest point) and
circles, with A = alpha_i since an obstacle does not brake. Below D the square root is
continued oddly, g(x) = sign(x) sqrt(2A|x|), so h stays defined and pushes outwards.

Feasibility (tested on random states): a single row is always met by braking along n,
u_i = alpha_i n, whenever h >= 0 (then d' >= -sqrt(2A(d - D)) and the row's right-hand side
is at most alpha_i), because alpha_i is the polytope's inscribed radius. Several rows at once
are not always jointly feasible (two walls of a corner approached diagonally at the braking
limit need alpha_i along both normals), which the QP reports and the fallback handles.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from hocbf_swarm.agents.hocbf import Rows, wall_directions

Array = npt.NDArray[np.float64]
S_MIN = 1e-6  # m/s: floor of sqrt(2A|d - D|), where A d' / sqrt(...) would divide by zero


class Distance(NamedTuple):
    """k distances d with their unit gradients n (k, dim) with respect to p_i, rates d' and
    curvature terms v^T H v (the u-free part of d'')."""

    d: Array
    n: Array
    d_dot: Array
    curvature: Array


def pair_distance(p_i: Array, v_i: Array, p_j: Array, v_j: Array) -> Distance:
    dp = p_i[None, :] - p_j
    dv = v_i[None, :] - v_j
    d = np.sqrt(np.einsum("kd,kd->k", dp, dp))
    safe = np.maximum(d, 1e-12)
    n = dp / safe[:, None]
    d_dot = np.einsum("kd,kd->k", n, dv)
    curvature = (np.einsum("kd,kd->k", dv, dv) - d_dot**2) / safe
    return Distance(d, n, d_dot, curvature)


def circle_distance(p: Array, v: Array, centres: Array, radii: Array) -> Distance:
    e = p[None, :] - centres
    dist = np.sqrt(np.einsum("kd,kd->k", e, e))
    safe = np.maximum(dist, 1e-12)
    n = e / safe[:, None]
    d_dot = n @ v
    curvature = (float(v @ v) - d_dot**2) / safe
    return Distance(dist - radii, n, d_dot, curvature)


def box_distance(p: Array, v: Array, lower: Array, upper: Array) -> Distance:
    """Distance to the closest point of each box. Along the clipped axes it grows like a
    point distance, along the others it is flat: H = (P_clipped - n n^T) / d. Inside a box
    d = 0 and n = 0: the row has no gradient and the QP reports it infeasible."""
    q = np.clip(p[None, :], lower, upper)
    e = p[None, :] - q
    clipped = (p[None, :] < lower) | (p[None, :] > upper)
    dist = np.sqrt(np.einsum("kd,kd->k", e, e))
    safe = np.maximum(dist, 1e-12)
    n = e / safe[:, None]
    d_dot = n @ v
    curvature = ((clipped * (v[None, :] ** 2)).sum(axis=1) - d_dot**2) / safe
    curvature[dist == 0.0] = 0.0
    return Distance(dist, n, d_dot, curvature)


def wall_distance(p: Array, v: Array, lower: Array, upper: Array) -> Distance:
    """Signed distances to the 2d walls (positive inside), lower walls first; walls are flat."""
    normals = wall_directions(p.shape[0])
    d = np.concatenate([p - lower, upper - p])
    return Distance(d, normals, normals @ v, np.zeros(len(d)))


def worst_case(dist: Distance, position_error: Array | float, speed_error: Array | float) -> Distance:
    """The distance as it may truly be when the other end is known only to within
    `position_error` (m) and `speed_error` (m/s): nearer, and closing faster. h and its row
    are monotone in both, so this is the worst case over the uncertainty."""
    return Distance(dist.d - position_error, dist.n, dist.d_dot - speed_error, dist.curvature)


def braking_h(dist: Distance, clearance: Array | float, capability: Array | float) -> tuple[Array, Array]:
    """h = g(d - D) + d', with g(x) = sign(x) sqrt(2A|x|), and s = sqrt(2A|d - D|)."""
    x = dist.d - clearance
    s = np.sqrt(2.0 * capability * np.abs(x))
    h = np.sign(x) * s + dist.d_dot
    return h, np.maximum(s, S_MIN)


def braking_rows(dist: Distance, clearance: Array | float, capability: Array | float, gamma: float,
                 share: Array | float = 1.0, u_hat_other: Array | None = None) -> Rows:
    """h' >= -gamma h^3 as rows n . u_i >= b (WAE's constraint divided by d).

    b = share * (-gamma h^3 - A d'/s - curvature) + n . u_hat_other; `share` is robot i's
    part of the pair (alpha_i / A in WAE's split), `u_hat_other` the neighbour's assumed input
    when robot i takes the whole pair on itself, (3.41)-style."""
    h, s = braking_h(dist, clearance, capability)
    b = np.asarray(share) * (-gamma * h**3 - capability * dist.d_dot / s - dist.curvature)
    if u_hat_other is not None:
        b = b + np.einsum("kd,kd->k", dist.n, u_hat_other)
    return Rows(dist.n, b)
