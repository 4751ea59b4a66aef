"""Obstacles as arrays, and the barrier values h on true positions (3.29), (3.30), (3.39).

Used by the robots (to build rows) and by the world (to check the truth): one definition
of every h. Vectorised over robots, positions of shape (N, d), and over any leading batch
axes, e.g. (T, N, d) for T physics steps at once.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
import numpy.typing as npt

from hocbf_swarm.geometry.obstacle_kinds import groups

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class ObstacleArrays:
    """Boxes (lower/upper corners) and circles (centres/radii) as arrays, for the double
    integrator's closed-form barriers; `others` every obstacle of another kind
    (geometry/obstacle_kinds.py), as (scenario index, obstacle); `order` maps each back to its
    index in the scenario's obstacle list (boxes first, then circles, then the others)."""

    box_lower: Array  # (B, d)
    box_upper: Array  # (B, d)
    circle_centre: Array  # (C, d)
    circle_radius: Array  # (C,)
    order: tuple[int, ...]
    others: tuple[tuple[int, Any], ...] = ()
    kinds: tuple[tuple[Any, list[int], tuple[Array, ...]], ...] = ()  # obstacle_kinds.groups, packed once

    @classmethod
    def from_obstacles(cls, obstacles: Iterable[Any], dim: int) -> ObstacleArrays:
        obstacles = list(obstacles)
        boxes = [k for k, o in enumerate(obstacles) if o.kind == "box"]
        circles = [k for k, o in enumerate(obstacles) if o.kind == "circle"]
        others = [k for k, o in enumerate(obstacles) if o.kind not in ("box", "circle")]
        def stack(idx: list[int], attr: str) -> Array:
            return np.array([getattr(obstacles[k], attr) for k in idx], dtype=float).reshape(len(idx), dim)
        return cls(
            stack(boxes, "lower"),
            stack(boxes, "upper"),
            stack(circles, "centre"),
            np.array([obstacles[k].radius for k in circles], dtype=float),
            tuple(boxes + circles + others),
            tuple((k, obstacles[k]) for k in others),
            tuple(groups(obstacles)),
        )

    def __len__(self) -> int:
        return len(self.order)


@lru_cache(maxsize=16)
def pair_indices(n: int) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]:
    """np.triu_indices(n, k=1), computed once per swarm size (the monitor asks every step)."""
    i, j = np.triu_indices(n, k=1)
    i.flags.writeable = j.flags.writeable = False
    return i, j


def pair_h(p: Array, d_safe: float) -> Array:
    """h_ij = ||p_i - p_j||^2 - d_safe^2 for all i < j, in np.triu_indices order (3.29)."""
    i, j = pair_indices(p.shape[-2])
    diff = p[..., i, :] - p[..., j, :]
    return np.einsum("...kd,...kd->...k", diff, diff) - d_safe**2


def box_distance(p: Array, lower: Array, upper: Array) -> Array:  # = obstacle_kinds.Box.distance, on arrays
    """Euclidean distance from each robot (..., N, d) to each box (B, d): shape (..., N, B)."""
    q = p[..., :, None, :]
    e = q - np.clip(q, lower, upper)
    return np.sqrt(np.einsum("...d,...d->...", e, e))


def circle_distance(p: Array, centre: Array, radius: Array) -> Array:
    """Distance from each robot to each circle's boundary, 0 inside: shape (..., N, C)."""
    e = p[..., :, None, :] - centre
    return np.maximum(np.sqrt(np.einsum("...d,...d->...", e, e)) - radius, 0.0)


def obstacle_h(p: Array, obstacles: ObstacleArrays | Iterable[Any], r_safe: float) -> Array:
    """h_i^obs,k = dist(p_i, O_k)^2 - r_safe^2 (3.39), shape (N, K), columns in scenario order.

    For a circle this equals ||p - c||^2 - (rho + r_safe)^2 in sign: both are negative exactly
    when the robot is closer than r_safe to the disc. The monitor reports the (3.39) form,
    which measures every obstacle in the same units.
    """
    p = np.atleast_2d(np.asarray(p, dtype=float))
    if not isinstance(obstacles, ObstacleArrays):
        obstacles = ObstacleArrays.from_obstacles(obstacles, p.shape[-1])
    h = np.empty(p.shape[:-1] + (len(obstacles),))
    for kind, idx, packed in obstacles.kinds:  # each kind's own distance (obstacle_kinds.py)
        h[..., idx] = kind.distance(p, packed) ** 2 - r_safe**2
    return h


def wall_h(p: Array, lower: Array, upper: Array, r_safe: float) -> Array:
    """e|e| - r_safe^2 for the signed distance e to each wall, lower walls first: (N, 2d)."""
    p = np.atleast_2d(np.asarray(p, dtype=float))
    e = np.concatenate([p - lower, upper - p], axis=-1)
    return e * np.abs(e) - r_safe**2
