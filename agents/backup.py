"""Backup barriers: safety measured along the braking trajectory, so every row is feasible.

The backup-set method (Gurriet et al. 2018; Chen, Jankovic, Santillo and Ames 2021) judges a
state by where a known backup controller would take it. Here the backup is braking along
one's own velocity, u_b = -alpha v/||v||, alpha the inscribed radius of the input polygon,
until at rest. Robot r then follows

    p_r(tau) = p_r + v_r tau - (alpha/2) e_r tau^2   for tau <= t_r = ||v_r|| / alpha,

and rests at s_r = p_r + v_r ||v_r|| / (2 alpha) afterwards (e_r = v_r / ||v_r||). The barriers:

    pair      h_ij = min_{tau >= 0} ||p_i(tau) - p_j(tau)|| - D     (both brake)
    obstacle  h_io = min_{tau >= 0} dist(p_i(tau), O) - r           (O does not move)

Along the backup flow the remaining trajectory is a tail of the same one, so h can only grow
while everybody brakes. The condition is enforced in discrete time over the exact
zero-order-hold step (a discrete-time CBF, Agrawal and Sreenath 2017):

    h(x_{k+1}) >= (1 - gamma T) h(x_k),   x_{k+1} = (p + v T + u T^2/2, v + u T),

linearised in u_i at the sampled braking input u_b,i (= -min(alpha, ||v||/T) e: stop, do not
reverse, within the step). With h_b = h(x_{k+1}) under braking and S = h_b - (1 - gamma T) h,

    pair, split:  G_i (u_i - u_b,i) >= -share * S      (j keeps its own share)
    pair, u_hat:  G_i (u_i - u_b,i) >= -S              (j moves with u_hat_j over the step)
    obstacle:     G_i (u_i - u_b,i) >= -S,      G_i = (T^2/2) grad_p h + T grad_v h at x_{k+1}.

Braking keeps the pair on the same braking trajectories, so h_b >= h and S >= gamma T h >= 0
in the safe set: u_i = u_b,i meets every row of robot i at once, however many neighbours and
walls press on it (WAE's barrier is feasible row by row only). S is floored at 0 there: the
sampled braking stops within the last step, at most alpha T^2 / 8 beyond the continuous stop
point. The T^2/2 grad_p term keeps the rows alive at rest, where grad_v h vanishes (a resting
robot's braking path is a point): in continuous time h would have relative degree 2 there.

Gradients come from the envelope theorem at the minimising tau* (h is the minimum of a
function smooth in the state), with J_r = d p_r(tau*) / d v_r:

    tau* < t_r:  J_r = tau* I - (alpha tau*^2 / (2 ||v_r||)) (I - e_r e_r^T)
    tau* >= t_r: J_r = ||v_r|| (I + e_r e_r^T) / (2 alpha)

The minimum over tau of the pair distance is found on each of the two quadratic pieces (both
braking; one at rest) by sampling and Newton steps on the derivative of the quartic; for an
obstacle the braking path is a straight segment, so the closest point is exact for walls and
circles and found by sampling with a parabolic step for boxes.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from hocbf_swarm.agents.hocbf import Rows, wall_directions

Array = npt.NDArray[np.float64]
SAMPLES = 13  # per quadratic piece of a pair trajectory, endpoints included
# A row with h < 0 asks for a push out at this part of the braking capability (dcbf_rows): the
# rest is left to the other rows that a robot pressed from several sides must also meet.
RECOVERY_SHARE = 0.5
NEWTON_STEPS = 4
TINY_M = 1e-9  # m: a gap below this has no direction


class Backup(NamedTuple):
    """k backup barriers seen from robot i: h and its gradients in p_i and v_i (k, d)."""

    h: Array
    grad_p: Array
    grad_v: Array


def braking_direction(v: Array) -> tuple[Array, Array]:
    """Speeds ||v|| and unit directions e (0 at rest), for v of shape (..., d)."""
    speed = np.sqrt(np.einsum("...d,...d->...", v, v))
    e = np.where(speed[..., None] > 0, v / np.where(speed > 0, speed, 1.0)[..., None], 0.0)
    return speed, e


def _jacobian_times(tau: Array, speed: Array, e: Array, alpha: float, w: Array) -> Array:
    """J_r(tau) w for k robots: d p_r(tau) / d v_r applied to vectors w (k, d)."""
    t_stop = speed / alpha
    e_w = np.einsum("kd,kd->k", e, w)[:, None]
    braking = tau < t_stop
    safe_speed = np.where(speed > 0, speed, 1.0)
    moving = tau[:, None] * w - (alpha * tau**2 / (2.0 * safe_speed))[:, None] * (w - e_w * e)
    rest = (speed / (2.0 * alpha))[:, None] * (w + e_w * e)
    return np.where(braking[:, None], moving, rest)


def pair_backup(p_i: Array, v_i: Array, p_j: Array, v_j: Array, alpha: float,
                clearance: Array | float, alpha_j: Array | None = None) -> Backup:
    """h_ij for k pairs with both braking, i at alpha and j at alpha_j (k,) (None: at alpha):
    p_j, v_j of shape (k, d), and robot i's own p_i, v_i either one state (d,) or one per pair
    (k, d)."""
    k, d = p_j.shape
    p_i, v_i = np.broadcast_to(p_i, (k, d)), np.broadcast_to(v_i, (k, d))
    s_i, e_i = braking_direction(v_i)
    s_j, e_j = braking_direction(v_j)
    a_j = alpha if alpha_j is None else alpha_j
    t_i, t_j = s_i / alpha, s_j / a_j
    t_lo, t_hi = np.minimum(t_i, t_j), np.maximum(t_i, t_j)
    stop_i = p_i + v_i * (s_i / (2 * alpha))[:, None]
    stop_j = p_j + v_j * (s_j / (2 * a_j))[:, None]
    # j's deceleration, 0.5 alpha_j e_j (alpha_j = alpha: the expression of one capability)
    half_j = 0.5 * alpha * e_j if alpha_j is None else 0.5 * alpha_j[:, None] * e_j
    # Piece 1 on [0, t_lo]: both braking. Piece 2 on [t_lo, t_hi]: the first to stop rests.
    a1, b1 = p_i - p_j, v_i - v_j
    c1 = -0.5 * alpha * (e_i - e_j) if alpha_j is None else half_j - 0.5 * alpha * e_i
    i_first = (t_i <= t_j)[:, None]
    a2 = np.where(i_first, stop_i - p_j, p_i - stop_j)
    b2 = np.where(i_first, -v_j, v_i)
    c2 = np.where(i_first, half_j, -0.5 * alpha * e_i)
    coef = np.stack([np.stack([a1, b1, c1], 1), np.stack([a2, b2, c2], 1)], 1)  # (k, 2, 3, d)
    lo = np.stack([np.zeros(k), t_lo], 1)
    hi = np.stack([t_lo, t_hi], 1)
    tau, piece = _min_quartic(coef, lo, hi)
    a, b, c = (coef[np.arange(k), piece, m] for m in range(3))
    q = a + b * tau[:, None] + c * tau[:, None] ** 2
    dist = np.sqrt(np.einsum("kd,kd->k", q, q))
    n = q / np.maximum(dist, 1e-12)[:, None]
    return Backup(dist - clearance, n, _jacobian_times(tau, s_i, e_i, alpha, n))


def _min_quartic(coef: Array, lo: Array, hi: Array) -> tuple[Array, Array]:
    """argmin over tau of ||a + b tau + c tau^2|| over the pieces [lo, hi] (k, P). The square
    is the quartic f = A4 t^4 + A3 t^3 + A2 t^2 + A1 t + A0 (A4 = c.c, A3 = 2 b.c,
    A2 = b.b + 2 a.c, A1 = 2 a.b, A0 = a.a): on each piece the best of SAMPLES samples,
    refined by safeguarded Newton steps on f' within the neighbouring samples, then the best
    piece. Scalar polynomial arithmetic throughout (no vector work per step). Returns (tau, piece)."""
    k, P = lo.shape
    a, b, c = coef[:, :, 0], coef[:, :, 1], coef[:, :, 2]  # (k, P, d)
    A4 = np.einsum("kpd,kpd->kp", c, c)
    A3 = 2.0 * np.einsum("kpd,kpd->kp", b, c)
    A2 = np.einsum("kpd,kpd->kp", b, b) + 2.0 * np.einsum("kpd,kpd->kp", a, c)
    A1 = 2.0 * np.einsum("kpd,kpd->kp", a, b)
    A0 = np.einsum("kpd,kpd->kp", a, a)
    width = (hi - lo) / (SAMPLES - 1)
    taus = lo[..., None] + width[..., None] * np.arange(SAMPLES)  # (k, P, S)
    f = (((A4[..., None] * taus + A3[..., None]) * taus + A2[..., None]) * taus + A1[..., None]) * taus
    best = f.argmin(axis=2)
    tau = lo + width * best
    f_best = np.take_along_axis(f, best[..., None], axis=2)[..., 0]
    lower = np.maximum(tau - width, lo)
    upper = np.minimum(tau + width, hi)
    t = tau
    for _ in range(NEWTON_STEPS):
        f1 = ((4.0 * A4 * t + 3.0 * A3) * t + 2.0 * A2) * t + A1
        f2 = (12.0 * A4 * t + 6.0 * A3) * t + 2.0 * A2
        convex = f2 > 1e-12
        t = np.clip(t - np.where(convex, f1 / np.where(convex, f2, 1.0), 0.0), lower, upper)
    f_t = (((A4 * t + A3) * t + A2) * t + A1) * t
    better = f_t < f_best  # Newton made it worse (a non-convex stretch): keep the sample
    tau = np.where(better, t, tau)
    value = np.where(better, f_t, f_best) + A0
    piece = value.argmin(axis=1)
    return tau[np.arange(k), piece], piece


def static_backup(p: Array, v: Array, alpha: float, lower: Array | None, upper: Array | None,
                  box_lower: Array, box_upper: Array, circle_centre: Array, circle_radius: Array,
                  clearance: float) -> Backup:
    """h_io for the walls (if `lower` is given), boxes and circles along robot i's braking
    segment from p to its stop point: lambda* in [0, 1] locates the closest point."""
    speed, e = braking_direction(v)
    seg = v * (speed / (2.0 * alpha))  # stop point - p
    dist_parts, normal_parts, lam_parts = [], [], []
    if lower is not None:
        normals = wall_directions(p.shape[0])
        start = np.concatenate([p - lower, upper - p])
        end = start + normals @ seg
        lam = (end < start).astype(float)  # a wall's distance is linear along the segment
        dist_parts.append(np.minimum(start, end))
        normal_parts.append(normals)
        lam_parts.append(lam)
    if len(circle_centre):
        rel = circle_centre - p[None, :]
        seg2 = float(seg @ seg)
        lam = np.clip(rel @ seg / seg2, 0.0, 1.0) if seg2 > 0 else np.zeros(len(rel))
        closest = p[None, :] + lam[:, None] * seg[None, :] - circle_centre
        norm = np.sqrt(np.einsum("kd,kd->k", closest, closest))
        dist_parts.append(norm - circle_radius)
        normal_parts.append(closest / np.maximum(norm, 1e-12)[:, None])
        lam_parts.append(lam)
    if len(box_lower):
        lam, dist, normal = _closest_on_segment_to_boxes(p, seg, box_lower, box_upper)
        dist_parts.append(dist)
        normal_parts.append(normal)
        lam_parts.append(lam)
    if not dist_parts:
        return Backup(np.zeros(0), np.zeros((0, p.shape[0])), np.zeros((0, p.shape[0])))
    dist, n, lam = np.concatenate(dist_parts), np.concatenate(normal_parts), np.concatenate(lam_parts)
    e_n = (n @ e)[:, None]
    grad_v = lam[:, None] * (speed / (2.0 * alpha)) * (n + e_n * e[None, :])  # lambda* (ds/dv)^T n
    return Backup(dist - clearance, n, grad_v)


def _box_distance(points: Array, lower: Array, upper: Array) -> tuple[Array, Array]:
    """Distances (B, S) from points (B, S, d) to boxes, and unit outward normals (B, S, d)."""
    e = points - np.clip(points, lower[:, None, :], upper[:, None, :])
    dist = np.sqrt(np.einsum("bsd,bsd->bs", e, e))
    return dist, e / np.maximum(dist, 1e-12)[..., None]


def _closest_on_segment_to_boxes(p: Array, seg: Array, lower: Array, upper: Array) -> tuple[Array, Array, Array]:
    """Exact closest point of the segment p + lambda seg (lambda in [0, 1]) to each box. The
    squared distance is a quadratic in lambda between the breakpoints where a coordinate
    crosses a face plane, so its minimum is at a breakpoint or at one of those quadratics'
    stationary points (clipped to its interval)."""
    B, d = lower.shape
    with np.errstate(divide="ignore", invalid="ignore"):
        crossings = np.concatenate([(lower - p) / seg, (upper - p) / seg], axis=1)  # (B, 2d)
    crossings = np.where(np.isfinite(crossings), np.clip(crossings, 0.0, 1.0), 0.0)
    knots = np.sort(np.concatenate([np.zeros((B, 1)), crossings, np.ones((B, 1))], axis=1), axis=1)
    left, right = knots[:, :-1], knots[:, 1:]
    mid = p + (0.5 * (left + right))[..., None] * seg  # (B, M, d): one point inside each piece
    below, above = mid < lower[:, None, :], mid > upper[:, None, :]
    bound = np.where(below, lower[:, None, :], np.where(above, upper[:, None, :], 0.0))
    active = below | above
    offset = np.where(active, p - bound, 0.0)
    seg_active = np.where(active, seg, 0.0)
    denom = np.einsum("bmd,bmd->bm", seg_active, seg_active)
    numer = -np.einsum("bmd,bmd->bm", offset, seg_active)
    stationary = np.where(denom > 0, numer / np.where(denom > 0, denom, 1.0), left)
    candidates = np.concatenate([knots, np.clip(stationary, left, right)], axis=1)  # (B, C)
    points = p + candidates[..., None] * seg
    dist, _ = _box_distance(points, lower, upper)
    best = dist.argmin(axis=1)
    lam = candidates[np.arange(B), best]
    d_star, n_star = _box_distance((p + lam[:, None] * seg)[:, None, :], lower, upper)
    return lam, d_star[:, 0], n_star[:, 0]


def braking_path_shift_m(vel_err: Array, speed_mps: Array, alpha: float | Array,
                         input_extrapolated: Array | list[bool]) -> Array:
    """How far a velocity error e_v can move a braking path (each point of it, at each time):
    at most e_v (|v| + e_v / 2) / alpha, |v| the speed the estimate was made from.

    Braking at alpha from v, the velocity at time t is the shrinkage of v by alpha t,
    v_hat max(|v| - alpha t, 0), a proximal map and so 1-Lipschitz: two paths from v and w
    (|v - w| <= e_v) part at most e_v per unit time while both move, and once the slower has
    stopped, at the other's speed ||w| - alpha t| with ||w| - |v|| <= e_v. Integrated:
    e_v min(|v|, |w|) / alpha + e_v^2 / (2 alpha), attained by w parallel to v. min(|v|, |w|)
    <= the reported speed for an estimate as received or at constant velocity; brought forward
    with u_j (`input_extrapolated`), the estimate's speed may exceed the reported one by
    u_max a = e_v / 2, so there e_v (|v| + e_v) / alpha."""
    half = np.where(np.asarray(input_extrapolated, dtype=bool), 1.0, 0.5)
    return vel_err * (speed_mps + half * vel_err) / alpha


def braking_input(v: Array, alpha: float | Array, period_s: float) -> Array:
    """u_b = -min(alpha, ||v|| / T) v/||v||: braking that stops within the step rather than
    reverse the velocity (0 at rest). Shape (..., d)."""
    speed, e = braking_direction(v)
    return -np.minimum(alpha, speed / period_s)[..., None] * e


def held(p: Array, v: Array, u: Array, period_s: float) -> tuple[Array, Array]:
    """The state after holding u for one period: the exact ZOH step of the double integrator."""
    return p + v * period_s + 0.5 * period_s**2 * u, v + u * period_s


def dcbf_rows(h_now: Array, after: Backup, u_b: Array, period_s: float, gamma: float,
              share: Array | float = 1.0, floor_slack: Array | bool = True, alpha: float | None = None,
              away: Array | None = None) -> Rows:
    """Rows G u_i >= b of h(x_{k+1}) >= (1 - gamma T) h(x_k), linearised at u_b (see above).

    `after` is the barrier at x_{k+1} under u_b (and the neighbour's assumed input); `share`
    the part of the slack robot i may use; `floor_slack` (per row) keeps S >= 0 where h_now >= 0,
    the rows whose feasibility under u_b the braking argument guarantees.

    Recovery (with `alpha`, the inscribed radius of the input polygon): where h_now < 0 the
    condition asks h to rise by gamma T |h| in one step, which from rest is far more than any
    admissible input gives (the T^2/2 term is all there is), so the QP was infeasible, the
    robot braked, and the pair stayed inside for good. Such a row asks instead for at most
    G u >= max(RECOVERY_SHARE alpha ||G||, G u_b): a push out at that part of the braking
    capability, or braking where braking gives more (an approaching pair), feasible row by row;
    the full rate returns with h >= 0.

    A pair's recovery row (`away`: (k, d) the vectors from each neighbour's estimated output to
    robot i's; a pair closer than TINY_M keeps the row along G) pushes straight apart instead:
    n . u >= max(RECOVERY_SHARE alpha, n . u_b), n = away / ||away||, scaled by ||G|| like the
    row it replaces. G is the gradient along the braking paths with the
    neighbour braking, and it rewards overtaking: in a crossing both robots found "ahead of a
    braking partner" uphill, both sped on side by side, and the pair's h fell by the cross term
    of their two deviations, which neither row sees (two double integrators at right angles
    under 100 ms of delay met at 0.00 m). Pushed apart, each keeps its own half of the
    separation whatever the other does with its half."""
    G = 0.5 * period_s**2 * after.grad_p + period_s * after.grad_v
    slack = after.h - (1.0 - gamma * period_s) * h_now
    slack = np.where(np.asarray(floor_slack) & (h_now >= 0), np.maximum(slack, 0.0), slack)
    need = -np.asarray(share) * slack  # G (u - u_b) >= need
    if alpha is not None:
        # never less than braking gives (an approaching pair brakes at least as hard as before)
        push = np.maximum(RECOVERY_SHARE * alpha * np.sqrt(np.einsum("kd,kd->k", G, G)) - G @ u_b, 0.0)
        need = np.where(h_now < 0, np.minimum(need, push), need)
    b = G @ u_b + need
    if alpha is not None and away is not None:
        gap = np.sqrt(np.einsum("kd,kd->k", away, away))[:, None]
        inside = (h_now < 0) & (gap[:, 0] > TINY_M)  # no direction: the row along G
        if np.any(inside):
            n = away / np.maximum(gap, TINY_M)
            size = np.sqrt(np.einsum("kd,kd->k", G, G))
            apart = np.maximum(RECOVERY_SHARE * alpha, n @ u_b)
            G = np.where(inside[:, None], size[:, None] * n, G)
            b = np.where(inside, size * apart, b)
    return Rows(G, b)
