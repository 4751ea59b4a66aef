"""Safety margins from bounds: what a held input and a stale neighbour state can hide.

The barrier conditions hold in continuous time on exact states. Here inputs are held for a
control period T (zero-order hold) and a neighbour is known from a message of age a. Both
gaps are bounded with nothing but the model, p'' = u with ||u|| <= u_max:

**A stale neighbour state** (`state_error_bound`). Over the age a, j's true input was any
u(t) in the ball, so the state i uses differs from the truth by at most

    as received                  |p err| <= |v_j| a + u_max a^2 / 2,   |v err| <= u_max a
    extrapolated, constant v     |p err| <= u_max a^2 / 2,             |v err| <= u_max a
    extrapolated with u_j        |p err| <= u_max a^2,                 |v err| <= 2 u_max a

(the last because u(t) - u_j can be as large as 2 u_max). A kinematic neighbour (relative
degree 1: its input is its velocity) has no such bound across its commands: its velocity jumps
by up to |v_j| + S_j with each, S_j its speed bound (`kinematic_error_bound`: |p err| <= S_j a
as received, (|v_j| + S_j) a brought forward, |v err| <= |v_j| + S_j). `control.margin = "auto"` evaluates
the bound at a + T, the age the estimate will have reached when the next input replaces
this one, so it covers the whole hold interval; `predict`'s own margin is the same bound
(for a kinematic neighbour too: agents/neighbours.py).

**A held input** (each barrier's `sampling_margins`, agents/barriers/). Let the condition be met
at the sample t_k with the
clearance widened by delta. Between samples the distance obeys d'' >= -A_rel (both ends'
accelerations are bounded; the curvature term is >= 0), where A_rel = 2 u_max for a pair
and u_max for an obstacle. For the HOCBF, psi_1 >= 0 at t_k gives d' >= -gamma (d - D'), so
d(t_k + tau) >= D' - A_rel tau^2 / 2 for gamma T <= 1: delta = A_rel T^2 / 2. For the
braking barrier, h >= 0 gives d' >= -sqrt(2 A (d - D')); the worst d_k - D' over this is
A tau^2 / 2, whence d >= D' - (A + A_rel) tau^2 / 2: delta = (A + A_rel) T^2 / 2, A the
barrier's braking capability. At 50 Hz and u_max = 2 m/s^2 both are below 2 mm: at these
rates sampling is not what breaks safety, stale neighbours are.

How the bounds enter a barrier: the braking barrier takes the worst case directly (nearer
by the position error, closing faster by the speed error; `braking.worst_case`). The HOCBF
h = d^2 - D^2 has no speed term, so the speed error widens D instead: psi_1 = h' + gamma h
loses 2 d e_v, which a clearance D + e_v / gamma makes up for near the boundary (d ~ D).
The backup barrier widens D by the position error and by how far a speed error can move j's
braking path, e_v (|v_j| + e_v / 2) / alpha (agents/backup.braking_path_shift_m); its
discrete-time condition takes the clearance at the end of the step with the state a period
older and j's speed up by its acceleration bound times T, so a margin
that grows is paid for before it has grown (agents/controller.py, `_backup_pair_rows`).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]
EXTRAPOLATIONS = ("none", "velocity", "input")


def state_error_bound(age_s: Array | float, speed_mps: Array | float, u_max: Array | float,
                      extrapolation: str) -> tuple[Array, Array]:
    """Worst-case position (m) and velocity (m/s) error of a neighbour state of age `age_s`
    whose reported speed was `speed_mps`, used as received or extrapolated."""
    a = np.maximum(np.asarray(age_s, dtype=float), 0.0)
    # a * a, not a**2: on an array ** 2 is a product, on a numpy scalar it is C's pow(), which
    # differs from the product in the last bit for ~1 age in 2,000; the product keeps one
    # neighbour's bound and a batch's (estimators.estimate_many) equal to the bit.
    if extrapolation == "none":
        return np.asarray(speed_mps) * a + 0.5 * u_max * (a * a), u_max * a
    if extrapolation == "velocity":
        return 0.5 * u_max * (a * a), u_max * a
    if extrapolation == "input":
        return u_max * (a * a), 2.0 * u_max * a
    raise ValueError(f"extrapolation must be one of {EXTRAPOLATIONS}. Got: {extrapolation!r}")


def state_errors(age_s: Array, speed_mps: Array, accel_bound: Array | float,
                 extrapolation: tuple[str, ...] | list[str],
                 kinematic_speed_mps: Array | None = None,
                 kinematic_ramp_mps2: Array | None = None) -> tuple[Array, Array]:
    """`state_error_bound` for k neighbours, each with its own estimator's extrapolation;
    where `kinematic_speed_mps` is finite, `kinematic_error_bound` instead (with the speed
    ramps `kinematic_ramp_mps2`, where given)."""
    kinds = list(extrapolation)
    pos_err, vel_err = np.empty(len(kinds)), np.empty(len(kinds))
    bound = np.broadcast_to(np.asarray(accel_bound, dtype=float), (len(kinds),))
    for kind in set(kinds):
        mask = np.array([k == kind for k in kinds])
        pos_err[mask], vel_err[mask] = state_error_bound(age_s[mask], speed_mps[mask], bound[mask], kind)
    if kinematic_speed_mps is not None:
        jumps = np.isfinite(kinematic_speed_mps)
        if jumps.any():
            kinematic = kinematic_error_bound(age_s[jumps], speed_mps[jumps], kinematic_speed_mps[jumps],
                                              [k for k, j in zip(kinds, jumps) if j],
                                              None if kinematic_ramp_mps2 is None else kinematic_ramp_mps2[jumps])
            pos_err[jumps], vel_err[jumps] = kinematic
    return pos_err, vel_err


def kinematic_error_bound(age_s: Array, speed_mps: Array, speed_bound: Array, extrapolation: list[str],
                          ramp_mps2: Array | None = None) -> tuple[Array, Array]:
    """The worst position and velocity error of a kinematic neighbour's state of age a (its
    input is its velocity, which jumps with each command by up to |v_j| + S_j, S_j its speed
    bound): as received |p err| <= S_j a; brought forward at its velocity (or with its input),
    |p err| <= (|v_j| + S_j) a; |v err| <= |v_j| + S_j either way. The acceleration bound of a
    held input does not hold across its commands.

    With a speed ramp rho_j (`control.speed_ramp_mps2`, finite in `ramp_mps2`; inf: none) j's
    commanded speed grows by at most rho_j T a step from the speed s_j = |v_j| it shared, so by
    age a it is at most min(S_j, s_j + rho_j a) and it has moved at most a min(S_j, s_j +
    rho_j a / 2) (the sum of s_j + m rho_j T over the held steps m is below it): S_j above gives
    way to these two where they are smaller."""
    a = np.maximum(np.asarray(age_s, dtype=float), 0.0)
    speed = np.asarray(speed_mps)
    mean_speed = top_speed = speed_bound  # over the age, and at its end
    if ramp_mps2 is not None:
        ramped = np.isfinite(ramp_mps2)
        rate = np.where(ramped, ramp_mps2, 0.0)
        mean_speed = np.where(ramped, np.minimum(speed_bound, speed + 0.5 * rate * a), speed_bound)
        top_speed = np.where(ramped, np.minimum(speed_bound, speed + rate * a), speed_bound)
    jump = speed + top_speed
    as_received = np.array([k == "none" for k in extrapolation], dtype=bool)
    return np.where(as_received, mean_speed * a, (speed + mean_speed) * a), jump


def knowledge_errors(near, period_s: float, auto: bool) -> tuple[Array, Array]:
    """How wrong what is known of each neighbour (agents/barriers/base.Neighbours) may be by
    the time the next input replaces this one: with derived margins (`control.margin =
    "auto"`) the bound above at age + T; otherwise the estimator's own margin and no speed
    error. A robot known braked adds the radius of the disc it stays in."""
    if auto:
        pos_err, vel_err = state_errors(near.age_s + period_s, near.speed_mps, near.accel_bound, near.extrapolation,
                                        near.kinematic_speed_mps, near.kinematic_ramp_mps2)
    else:
        pos_err, vel_err = near.margin_m, np.zeros(len(near.margin_m))
    if near.fixed_radius_m is not None:
        pos_err = pos_err + near.fixed_radius_m
    return pos_err, vel_err
