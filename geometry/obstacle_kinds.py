"""Obstacle kinds: one class per kind, the one definition every part of the project uses.

A kind says which keys an `[[obstacles]]` table takes and checks them; gives the distance
from positions to its obstacles (the world's monitor, h = dist^2 - r_safe^2 of (3.39)); the
point of the obstacle a barrier keeps the robot from, with the projection P under which dy
= y - point moves with the robot (dy' = P y'; the identity for a fixed point), which the HOCBF
rows use for kinds beyond the box and circle (agents/barriers/hocbf.py; those two it knows in
closed form); and draws itself in the figures and the rerun view. `OBSTACLE_KINDS` is the one
source of the names the scenario accepts.

A new kind is one class here (plus its tests, and its keys on spec/schema.py's Obstacle if
they are new). Built in:
- `box`: axis-aligned, `lower` and `upper` corners; the closest point moves along the
  clipped axes only (3.39);
- `circle`: `centre` and `radius` (a sphere in 3-D);
- `segment`: a wall between two `ends` ([[x1, y1], [x2, y2]]), `radius` its half thickness
  (0 by default): a capsule. Its closest point moves with the robot along the segment, so
  the barrier acts along the normal only, like a wall's.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]
ALL_KEYS = ("lower", "upper", "centre", "radius", "ends")


class ObstacleError(ValueError):
    """A bad obstacle key: `key` within the obstacle's table, the message, the value."""

    def __init__(self, key: str, message: str, value: Any = None) -> None:
        super().__init__(key, message, value)
        self.key, self.message, self.value = key, message, value


def _vector(value: Any, dim: int, key: str) -> None:
    if value is None or len(value) != dim:
        raise ObstacleError(key, f"must have {dim} components (dim = {dim})", None if value is None else list(value))


class Box:
    name = "box"
    required = ("lower", "upper")
    optional: tuple[str, ...] = ()

    def check(self, o, dim: int) -> None:
        _vector(o.lower, dim, "lower")
        _vector(o.upper, dim, "upper")
        if any(lo >= hi for lo, hi in zip(o.lower, o.upper)):
            raise ObstacleError("upper", f"must exceed lower={list(o.lower)}", list(o.upper))

    def pack(self, group: Sequence) -> tuple[Array, ...]:
        return np.array([o.lower for o in group], dtype=float), np.array([o.upper for o in group], dtype=float)

    def distance(self, p: Array, packed: tuple[Array, ...]) -> Array:
        """Distance from each robot (..., N, d) to each box: (..., N, B)."""
        lower, upper = packed
        q = p[..., :, None, :]
        e = q - np.clip(q, lower, upper)
        return np.sqrt(np.einsum("...d,...d->...", e, e))

    def closest(self, y: Array, o) -> tuple[Array, float, Array]:
        """The closest point; it slides with y along the axes y is within the box's span,
        so dy moves along the clipped axes only (3.39)."""
        lo, hi = np.asarray(o.lower, float), np.asarray(o.upper, float)
        return np.clip(y, lo, hi), 0.0, np.diag(((y < lo) | (y > hi)).astype(float))

    def draw(self, ax, o) -> None:
        from matplotlib.patches import Rectangle

        ax.add_patch(Rectangle(o.lower[:2], o.upper[0] - o.lower[0], o.upper[1] - o.lower[1],
                               fc="0.75", ec="0.4", hatch="//"))

    def rerun(self, rr, group: Sequence):
        return rr.Boxes2D(mins=[o.lower[:2] for o in group], sizes=[np.subtract(o.upper, o.lower)[:2] for o in group])


class Circle:
    name = "circle"
    required = ("centre", "radius")
    optional: tuple[str, ...] = ()

    def check(self, o, dim: int) -> None:
        _vector(o.centre, dim, "centre")
        if not o.radius > 0:
            raise ObstacleError("radius", "must be > 0", o.radius)

    def pack(self, group: Sequence) -> tuple[Array, ...]:
        return np.array([o.centre for o in group], dtype=float), np.array([o.radius for o in group], dtype=float)

    def distance(self, p: Array, packed: tuple[Array, ...]) -> Array:
        """Distance from each robot to each circle's boundary, 0 inside: (..., N, C)."""
        centre, radius = packed
        e = p[..., :, None, :] - centre
        return np.maximum(np.sqrt(np.einsum("...d,...d->...", e, e)) - radius, 0.0)

    def closest(self, y: Array, o) -> tuple[Array, float, Array]:
        """The centre, kept at radius + r: h = ||y - c||^2 - (rho + r)^2 (the thesis's form)."""
        return np.asarray(o.centre, float), float(o.radius), np.eye(len(y))

    def draw(self, ax, o) -> None:
        from matplotlib.patches import Circle as Disc

        ax.add_patch(Disc(o.centre[:2], o.radius, fc="0.75", ec="0.4", hatch="//"))

    def rerun(self, rr, group: Sequence):
        return rr.Points2D([o.centre[:2] for o in group], radii=[o.radius for o in group])


class Segment:
    name = "segment"
    required = ("ends",)
    optional = ("radius",)

    def check(self, o, dim: int) -> None:
        if o.ends is None or len(o.ends) != 2:
            raise ObstacleError("ends", "must be two points [[x1, y1], [x2, y2]]",
                                None if o.ends is None else [list(e) for e in o.ends])
        for k, point in enumerate(o.ends):
            _vector(point, dim, f"ends.{k}")
        if np.allclose(o.ends[0], o.ends[1]):
            raise ObstacleError("ends", "must be two different points (a point is a circle)", [list(e) for e in o.ends])
        if o.radius is not None and not o.radius >= 0:
            raise ObstacleError("radius", "must be >= 0 (the half thickness)", o.radius)

    @staticmethod
    def _foot(p: Array, a: Array, b: Array) -> Array:
        """The closest point of segment(s) [a, b] to p, broadcasting."""
        ab = b - a
        t = np.clip(np.einsum("...d,...d->...", p - a, ab) / np.einsum("...d,...d->...", ab, ab), 0.0, 1.0)
        return a + t[..., None] * ab

    def pack(self, group: Sequence) -> tuple[Array, ...]:
        return (np.array([o.ends[0] for o in group], dtype=float), np.array([o.ends[1] for o in group], dtype=float),
                np.array([o.radius or 0.0 for o in group], dtype=float))

    def distance(self, p: Array, packed: tuple[Array, ...]) -> Array:
        """Distance from each robot to each segment's capsule, 0 inside: (..., N, S)."""
        a, b, half = packed
        q = p[..., :, None, :]
        e = q - self._foot(q, a, b)
        return np.maximum(np.sqrt(np.einsum("...d,...d->...", e, e)) - half, 0.0)

    def closest(self, y: Array, o) -> tuple[Array, float, Array]:
        """The foot of the perpendicular, kept at half thickness + r. Within the segment's span
        the foot slides with y, so dy' = P_n y' with P_n = I - t t^T (t along the segment):
        the barrier acts along the normal only. Beyond an end it is the end point (P = I)."""
        a, b = np.asarray(o.ends[0], float), np.asarray(o.ends[1], float)
        ab = b - a
        t = float((y - a) @ ab / (ab @ ab))
        if 0.0 < t < 1.0:
            unit = ab / np.linalg.norm(ab)
            return a + t * ab, float(o.radius or 0.0), np.eye(len(y)) - np.outer(unit, unit)
        return (a if t <= 0.0 else b), float(o.radius or 0.0), np.eye(len(y))

    def draw(self, ax, o) -> None:
        (x1, y1), (x2, y2) = o.ends[0][:2], o.ends[1][:2]
        width = max(2.0, 2 * (o.radius or 0.0) * 72 / 0.0254 / 100)  # points, roughly to scale
        ax.plot([x1, x2], [y1, y2], color="0.45", lw=width, solid_capstyle="round")

    def rerun(self, rr, group: Sequence):
        return rr.LineStrips2D([[o.ends[0][:2], o.ends[1][:2]] for o in group],
                               radii=[max(o.radius or 0.0, 0.01) for o in group])


OBSTACLE_KINDS = {kind.name: kind for kind in (Box(), Circle(), Segment())}


def kind_of(name: str):
    try:
        return OBSTACLE_KINDS[name]
    except KeyError:
        raise ValueError(f"unknown obstacle kind {name!r}; known: {sorted(OBSTACLE_KINDS)}") from None


def _as_lists(value: Any) -> Any:
    """Tuples (as the scenario stores vectors) back to lists, as the file wrote them."""
    return [_as_lists(v) for v in value] if isinstance(value, (tuple, list)) else value


def check_obstacle(o, dim: int) -> None:
    """An obstacle's keys against its kind: ObstacleError(key, message, value)."""
    if o.kind not in OBSTACLE_KINDS:
        raise ObstacleError("kind", f"must be one of {sorted(OBSTACLE_KINDS)}", o.kind)
    kind = OBSTACLE_KINDS[o.kind]
    for key in ALL_KEYS:
        value = getattr(o, key)
        if key in kind.required and value is None:
            raise ObstacleError(key, f"is required for a {o.kind}")
        if key not in kind.required + kind.optional and value is not None:
            raise ObstacleError(key, f"does not apply to a {o.kind}", _as_lists(value))
    kind.check(o, dim)


def groups(obstacles: Sequence) -> list[tuple[Any, list[int], tuple[Array, ...]]]:
    """(kind, scenario indices, the kind's packed arrays) per kind present, registry order."""
    out = []
    for name, kind in OBSTACLE_KINDS.items():
        idx = [k for k, o in enumerate(obstacles) if o.kind == name]
        if idx:
            out.append((kind, idx, kind.pack([obstacles[k] for k in idx])))
    return out


def distances(p: Array, obstacles: Sequence) -> Array:
    """dist(p_i, O_k) for every obstacle, (..., N, K) in scenario order."""
    out = np.empty(p.shape[:-1] + (len(obstacles),))
    for kind, idx, packed in groups(obstacles):
        out[..., idx] = kind.distance(p, packed)
    return out
