"""Exact discretisation of the double integrator (3.35) with zero-order-hold inputs.

For p' = v, v' = u with u held constant over a step dt, the solution is exactly

    p(t + dt) = p + v dt + u dt^2 / 2,    v(t + dt) = v + u dt,

i.e. x+ = e^{A dt} x + (int_0^dt e^{A s} ds) B u for A = [[0, I], [0, 0]], B = [0; I].
Vectorised over robots: p, v, u have shape (N, d).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]


def step_double_integrator(p: Array, v: Array, u: Array, dt_s: float) -> tuple[Array, Array]:
    """One exact ZOH step of (3.35)."""
    return p + v * dt_s + 0.5 * dt_s**2 * u, v + u * dt_s


def brake_command(v: Array, u_max: float, dt_s: float) -> Array:
    """What the world applies to robots whose commands have timed out: the hardest braking
    within ||u|| <= u_max that does not reverse the velocity within one step."""
    speed = np.linalg.norm(v, axis=-1, keepdims=True)
    magnitude = np.minimum(u_max, speed / dt_s)
    with np.errstate(invalid="ignore", divide="ignore"):
        direction = np.where(speed > 0, v / np.where(speed > 0, speed, 1.0), 0.0)
    return -direction * magnitude
