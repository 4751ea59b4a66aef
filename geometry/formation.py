"""Formation geometry (thesis ch. 4): shapes, desired offsets, deformation and morphing.

Pure functions, groundwork for the formation controller (issue: chapter 4):

- `shape_points`: the desired positions c_i of n robots relative to the formation centre
  (their mean), for a regular polygon / circle of radius r, a line, an equilateral
  triangle, a rectangle, or explicit points. On a triangle or rectangle the robots are
  spread along the perimeter at equal arc length, starting at a vertex (the first corner
  counter-clockwise from the positive x axis), so that n = 3 on a triangle (n = 4 on a
  rectangle) puts one robot on each vertex.
- `offsets`: delta_ij^d = c_i - c_j for the edges of the formation graph (4.6).
- `deformation`: Gamma(t) = s(t) R(theta(t)) (4.24), with the linear schedule
  (s = 1 + b1 t, theta = b2 t) and the sigmoidal one. The thesis's sigmoid
  s(t) = 1 / (1 + e^{-b (t - t0)}) starts at 0, which makes Gamma singular and
  contradicts Remark 4.3; here it blends from s0 to s1 (s0 = 1 keeps the start shape) and
  theta = theta0 + gamma sigma(t). In R^3 the rotation is about the vertical axis.
- `morph_weight`: beta(t) of (4.25) with both transitions of Remark 4.4; the linear ramp is
  min{1, t / T} (the thesis prints min{1, 1/T}).
- `formation_errors`: ||p_i - p_j - delta_ij|| per edge.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import numpy as np
import numpy.typing as npt

from hocbf_swarm.geometry.graph import Edge, check_edges

Array = npt.NDArray[np.float64]
SHAPES = ("polygon", "circle", "line", "triangle", "rectangle", "points")


def _perimeter_points(corners: Array, n: int) -> Array:
    """n points at equal arc length along the closed polyline through `corners`."""
    segments = np.roll(corners, -1, axis=0) - corners
    lengths = np.linalg.norm(segments, axis=1)
    cumulative = np.concatenate([[0.0], np.cumsum(lengths)])
    out = []
    for s in np.arange(n) * cumulative[-1] / n:
        k = min(int(np.searchsorted(cumulative, s, side="right")) - 1, len(corners) - 1)
        out.append(corners[k] + segments[k] * (s - cumulative[k]) / lengths[k])
    return np.array(out)


def shape_points(kind: str, n: int, radius: float = 1.0, length: float = 1.0, width: float = 1.0,
                 height: float = 1.0, points: Sequence[Sequence[float]] | None = None,
                 angle: float = 0.0) -> Array:
    """Desired positions relative to the centre (mean zero), shape (n, 2); `angle` rotates."""
    if n < 1:
        raise ValueError(f"n must be >= 1. Got: {n}")
    if kind in ("polygon", "circle"):
        a = 2 * np.pi * np.arange(n) / n
        pts = radius * np.stack([np.cos(a), np.sin(a)], axis=1)
    elif kind == "line":
        pts = np.stack([np.linspace(-length / 2, length / 2, n), np.zeros(n)], axis=1)
    elif kind == "triangle":
        a = np.pi / 2 + 2 * np.pi * np.arange(3) / 3
        corners = radius * np.stack([np.cos(a), np.sin(a)], axis=1)
        pts = _perimeter_points(corners, n)
    elif kind == "rectangle":
        corners = np.array([[width / 2, height / 2], [-width / 2, height / 2],
                            [-width / 2, -height / 2], [width / 2, -height / 2]])
        pts = _perimeter_points(corners, n)
    elif kind == "points":
        pts = np.asarray(points, dtype=float)
        if pts.shape != (n, 2):
            raise ValueError(f"points must be {n} pairs. Got shape: {pts.shape}")
    else:
        raise ValueError(f"shape must be one of {SHAPES}. Got: {kind!r}")
    c, s = math.cos(angle), math.sin(angle)
    pts = pts @ np.array([[c, s], [-s, c]])
    return pts - pts.mean(axis=0)


def offsets(points: Array, edges: Iterable[Edge]) -> Array:
    """delta_ij^d = c_i - c_j for each edge (i, j), shape (E, d) (4.6)."""
    edges = check_edges(len(points), edges)
    idx = np.array(edges, dtype=int).reshape(-1, 2)
    return points[idx[:, 0]] - points[idx[:, 1]]


def sigmoid(t: float, rate: float, midpoint: float) -> float:
    return 1.0 / (1.0 + math.exp(-rate * (t - midpoint)))


def linear_schedule(t: float, scale_rate: float, turn_rate: float) -> tuple[float, float]:
    """(s, theta) = (1 + b1 t, b2 t), the linear variations of §4.4.2."""
    return 1.0 + scale_rate * t, turn_rate * t


def sigmoid_schedule(t: float, rate: float, midpoint: float, s0: float = 1.0, s1: float = 0.5,
                     theta0: float = 0.0, turn: float = 0.0) -> tuple[float, float]:
    """(s, theta) blending s0 -> s1 and theta0 -> theta0 + turn along one sigmoid."""
    w = sigmoid(t, rate, midpoint)
    return s0 + (s1 - s0) * w, theta0 + turn * w


def deformation(scale: float, theta: float, dim: int = 2) -> Array:
    """Gamma = s R(theta) (4.24); in R^3 about the vertical axis. Invertible iff s != 0."""
    c, s = math.cos(theta), math.sin(theta)
    rot = np.array([[c, -s], [s, c]])
    if dim == 3:
        rot = np.block([[rot, np.zeros((2, 1))], [np.zeros((1, 2)), np.ones((1, 1))]])
    elif dim != 2:
        raise ValueError(f"dim must be 2 or 3. Got: {dim}")
    return scale * rot


def morph_weight(t: float, kind: str = "linear", duration: float = 1.0, rate: float = 1.0,
                 midpoint: float = 0.5, start: float = 0.0, end: float = 1.0) -> float:
    """beta(t) in [0, 1] of (4.25), Remark 4.4: 'linear' min{1, t/T} or 'sigmoid' between
    start and end (0 before, 1 after)."""
    if kind == "linear":
        return float(min(1.0, max(0.0, t / duration)))
    if kind == "sigmoid":
        if t <= start:
            return 0.0
        if t >= end:
            return 1.0
        return sigmoid(t, rate, midpoint)
    raise ValueError(f"transition must be 'linear' or 'sigmoid'. Got: {kind!r}")


def morphed_offsets(delta_1: Array, delta_2: Array, beta: float) -> Array:
    """(1 - beta) delta^{Sh1} + beta delta^{Sh2} (4.25)."""
    return (1.0 - beta) * delta_1 + beta * delta_2


def formation_errors(p: Array, edges: Iterable[Edge], delta: Array) -> Array:
    """||p_i - p_j - delta_ij|| per edge."""
    return np.linalg.norm(offsets(np.asarray(p, dtype=float), edges) - delta, axis=1)


def _shape(config, n: int) -> Array:
    return shape_points(config.kind, n, radius=config.radius, length=config.length, width=config.width,
                        height=config.height, points=config.points, angle=config.angle)


def formation_transform(formation, t: float) -> tuple[float, float, float]:
    """(scale, angle, beta) of a scenario's [formation] at time t."""
    d, m = formation.deformation, formation.morph
    if d.kind == "linear":
        scale, theta = linear_schedule(t, d.scale_rate, d.turn_rate)
    elif d.kind == "sigmoid":
        scale, theta = sigmoid_schedule(t, d.rate, d.midpoint_s, d.s0, d.s1, d.theta0, d.turn)
    else:
        scale, theta = 1.0, 0.0
    beta = 0.0
    if m.to is not None:
        beta = morph_weight(t, m.transition, m.duration_s, m.rate, m.midpoint_s, m.start_s, m.end_s)
    return scale, theta, beta


def obstacle_scale(centre: Array, velocity: Array, obstacles, formation) -> float:
    """The scale the obstacles allow (deformation kind "obstacles", §4.2.3): the formation's
    nominal radius must fit into the clearance around its centre, looked up along where the
    centre is heading over `lookahead_s`:

        s = clip((min clearance - clearance_margin) / nominal radius, min_scale, 1).

    A deterministic function of the centre's state and the (static, known) obstacles, so
    every robot that knows the centre computes the same s, and s returns to 1 once the
    obstacles are behind."""
    from hocbf_swarm.geometry.obstacles import box_distance, circle_distance

    d = formation.deformation
    radius = float(np.linalg.norm(_shape(formation.shape, formation.count), axis=1).max())
    samples = np.asarray(centre)[None, :] + np.linspace(0.0, 1.0, 6)[:, None] * np.asarray(velocity) * d.lookahead_s
    parts = []
    if len(obstacles.box_lower):
        parts.append(box_distance(samples, obstacles.box_lower, obstacles.box_upper))
    if len(obstacles.circle_centre):
        parts.append(circle_distance(samples, obstacles.circle_centre, obstacles.circle_radius))
    if not parts or radius == 0.0:
        return 1.0
    clearance = float(np.concatenate(parts, axis=1).min())
    return float(np.clip((clearance - d.clearance_margin) / radius, d.min_scale, 1.0))


def formation_slots(formation, t: float, dim: int = 2, scale: float | None = None) -> Array:
    """Each robot's desired position relative to the formation centre at time t:
    Gamma(t) [(1 - beta) c^{Sh1} + beta c^{Sh2}], shape (n, dim) (4.24), (4.25).
    `scale` overrides s(t) (the obstacle-driven deformation)."""
    n = formation.count
    s_t, theta, beta = formation_transform(formation, t)
    scale = s_t if scale is None else scale
    base = _shape(formation.shape, n)
    if formation.morph.to is not None:
        base = morphed_offsets(base, _shape(formation.morph.to, n), beta)
    if dim == 3:
        base = np.concatenate([base, np.zeros((n, 1))], axis=1)
    return base @ deformation(scale, theta, dim).T


def desired_offsets(formation, t: float, dim: int = 2, scale: float | None = None) -> Array:
    """delta_ij(t) for the formation graph's edges (4.8), (4.25)."""
    return offsets(formation_slots(formation, t, dim, scale), formation.edge_list())
