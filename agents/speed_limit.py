"""Rows that keep a robot's safety output below a speed, `control.speed_limit` (models/rules.py).

With the output y and the model's y^(r) = drift + G u (agents/controller.py), as rows
A u >= b like every barrier's:

- **Relative degree 2** (y'' = drift + G u): the discrete-time barrier on
  h = v_lim^2 - (a_max T)^2 - ||y'||^2 with rate 1/T over the held step,

      -2 y'^T G u  >=  2 y'.drift - (v_lim^2 - (a_max T)^2 - ||y'||^2) / T.

  For y'' constant over the step (a double integrator) this is exact: ||y' + T y''||^2 =
  ||y'||^2 + 2 T y'.y'' + T^2 ||y''||^2 <= v_lim^2, and ||y'(t)||^2 is convex in t, so the
  speed stays below v_lim all through the step. Braking along y' meets the row whenever h >= 0
  (it lowers ||y'||), so the row never makes a braking answer inadmissible. Above the limit
  (h < 0: a limit set below a robot's speed) the row asks for no more slowing than braking at
  `brake_accel` gives, 2 ||y'|| brake_accel, so it stays feasible. Where y'' turns over the
  step (the dynamic unicycle) the row holds at the sample and approximately between.
- **Relative degree 1** (y' = drift + G u): the polygon of `sides` faces inscribed in the disc
  of radius v_lim, n_k . (drift + G u) <= v_lim cos(pi / sides): left out when the model's own
  speed bound is already below the limit (its input box keeps it).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from hocbf_swarm.agents.hocbf import Rows

Array = npt.NDArray[np.float64]


def speed_rows(limit_mps: float, y_dot: Array | None, drift: Array, gain: Array, period_s: float,
               accel_bound: float, relative_degree: int, brake_accel: float = math.inf, sides: int = 16) -> Rows:
    """The rows of `control.speed_limit` for one robot (module docstring); `y_dot` is None at
    relative degree 1."""
    if relative_degree == 2:
        assert y_dot is not None
        speed2 = float(y_dot @ y_dot)
        h = limit_mps * limit_mps - (accel_bound * period_s) ** 2 - speed2
        slowing = -h / period_s  # > 0 only above the limit
        if slowing > 0.0 and math.isfinite(brake_accel):
            slowing = min(slowing, 2.0 * math.sqrt(speed2) * brake_accel)
        return Rows((-2.0 * y_dot @ gain)[None, :], np.array([2.0 * float(y_dot @ drift) + slowing]))
    dim = len(drift)
    if dim != 2:
        raise ValueError(f"a speed limit at relative degree 1 is built for planar outputs. Got dim={dim}")
    angles = 2.0 * math.pi * np.arange(sides) / sides
    normals = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    return Rows(-normals @ gain, normals @ drift - limit_mps * math.cos(math.pi / sides))
