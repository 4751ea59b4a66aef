"""Routes round the known boxes: the goal-tracking nominal's target (`control.route`).

The PD nominal (3.43) pulls straight at the goal. Behind a wall it has a local minimum: the
robot presses against the wall, the barrier holds it there, and the deadlock breaker's
detours (90 degrees for 1.5 s) wander along the wall and back (stress/doorway12: robots left
on the wrong side of the doorway). With `control.route = "visibility"` the robot instead
pulls at the first corner of its shortest path to the goal round the scenario's boxes (a
visibility graph, Lozano-Perez and Wesley 1979): the goal itself when it sees it, else the
visible corner v minimising |p - v| + (shortest path from v to the goal).

What the robot sees round: the boxes grown by r_safe + pad/2 (the barrier keeps r_safe; pad
keeps the nominal off the barrier's edge, ROUTE_PAD_M). The corners are those of the boxes
grown by r_safe + pad, so that the segments between them clear the first growth; corners
outside the workspace (less r_safe) or inside another grown box are dropped. A robot already
inside a grown box (pressed to a wall) is not blind: from where it stands, that box is grown only
as far as the robot's distance from it. Only boxes, in 2-D; the barrier keeps every obstacle either way: the route
only moves the nominal's target, so it can cost time, never safety. Pure and vectorised: the
graph and each corner's distance to the goal once per robot (Dijkstra), then per step one
segment test of the robot's position against every corner and box.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]
ROUTE_PAD_M = 0.1  # m beyond r_safe: how wide the nominal passes a corner
_EPS = 1e-9
REACHED_M = 0.2  # m: a corner this near is passed


def segments_blocked(a: Array, b: Array, lower: Array, upper: Array) -> Array:
    """Which segments a[k] -> b[k] (k, 2) cross the open interior of any box (B, 2): the slab
    test (Liang-Barsky) of every segment against every box. (k,) bool."""
    if len(lower) == 0:
        return np.zeros(len(a), dtype=bool)
    d = (b - a)[:, None, :]  # (k, 1, 2)
    o = a[:, None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (lower[None] - o) / d
        t2 = (upper[None] - o) / d
    parallel = np.abs(d) < _EPS
    inside = (o > lower[None] + _EPS) & (o < upper[None] - _EPS)  # a parallel segment's coordinate
    t_lo = np.where(parallel, np.where(inside, -np.inf, np.inf), np.minimum(t1, t2))
    t_hi = np.where(parallel, np.where(inside, np.inf, -np.inf), np.maximum(t1, t2))
    enter = np.maximum(t_lo.max(axis=2), 0.0)
    leave = np.minimum(t_hi.min(axis=2), 1.0)
    return ((leave - enter) > 1e-7).any(axis=1)


@dataclass(frozen=True)
class Router:
    """One robot's route to its goal round the boxes (module docstring)."""

    goal: Array  # (2,)
    lower: Array  # (B, 2) the grown boxes it sees round
    upper: Array
    raw_lower: Array  # (B, 2) the boxes as they are (for a robot inside a grown one)
    raw_upper: Array
    corners: Array  # (V, 2)
    to_goal_m: Array  # (V,) the shortest path from each corner to the goal (inf: none)
    see_m: float  # how far the boxes it sees round are grown
    owner_centre: Array  # (V, 2) the centre of the box each corner belongs to

    @classmethod
    def build(cls, goal: Array, box_lower: Array, box_upper: Array, r_safe: float, ws_lower: Array,
              ws_upper: Array, pad: float = ROUTE_PAD_M) -> Router:
        goal = np.asarray(goal, dtype=float)
        raw_lo, raw_hi = np.asarray(box_lower, float).reshape(-1, 2), np.asarray(box_upper, float).reshape(-1, 2)
        see, corner = r_safe + 0.5 * pad, r_safe + pad
        lo, hi = raw_lo - see, raw_hi + see
        c_lo, c_hi = raw_lo - corner, raw_hi + corner
        corners = np.concatenate([np.stack([c_lo[:, 0], c_lo[:, 1]], 1), np.stack([c_hi[:, 0], c_lo[:, 1]], 1),
                                  np.stack([c_hi[:, 0], c_hi[:, 1]], 1), np.stack([c_lo[:, 0], c_hi[:, 1]], 1)])
        owner = np.tile(np.arange(len(raw_lo)), 4)
        in_ws = np.all((corners >= np.asarray(ws_lower) + r_safe) & (corners <= np.asarray(ws_upper) - r_safe), axis=1)
        in_box = np.any(np.all((corners[:, None] > lo[None] + _EPS) & (corners[:, None] < hi[None] - _EPS), axis=2),
                        axis=1)
        keep = in_ws & ~in_box
        corners, owner = corners[keep], owner[keep]
        centres = 0.5 * (raw_lo + raw_hi)[owner]
        to_goal = _dijkstra_to(goal, corners, centres, lo, hi)
        return cls(goal, lo, hi, raw_lo, raw_hi, corners, to_goal, see, centres)

    def target(self, p: Array) -> Array:
        """Where the nominal pulls from p: the goal if p sees it, else the best visible corner
        (the goal if none is visible or none leads there)."""
        p = np.asarray(p, dtype=float)[:2]
        # a box p is inside of, grown only as far as p's distance from it (p on its edge)
        gap = np.sqrt((np.maximum(np.maximum(self.raw_lower - p, p - self.raw_upper), 0.0) ** 2).sum(axis=1))
        grown = np.minimum(self.see_m, np.maximum(gap - 1e-3, 0.0))[:, None]
        lo, hi = self.raw_lower - grown, self.raw_upper + grown
        ends = np.concatenate([self.goal[None], self.corners])
        blocked = segments_blocked(np.broadcast_to(p, ends.shape), ends, lo, hi)
        if not blocked[0]:
            return self.goal
        # keep right: a corner is headed for only with its box on the right of the way there,
        # so that streams that meet in a gap take its two sides (the sidestep's hand)
        # (a corner within REACHED_M is passed: the next one is the target)
        way = self.corners - p
        length = np.sqrt((way ** 2).sum(axis=1))
        usable = keeps_right(p, self.corners, self.owner_centre) & (length > REACHED_M)
        cost = np.where(blocked[1:] | ~usable, np.inf, length + self.to_goal_m)
        if len(cost) == 0 or not np.isfinite(cost.min()):
            return self.goal
        return self.corners[int(np.argmin(cost))]


def keeps_right(a: Array, corners: Array, centres: Array) -> Array:
    """Whether heading from a (.., 2) to each corner keeps the corner's box (its centre) on the
    right: the cross product of the way and the box's direction is negative."""
    way, box = corners - a, centres - a
    return way[..., 0] * box[..., 1] - way[..., 1] * box[..., 0] < 0


def _dijkstra_to(goal: Array, corners: Array, centres: Array, lower: Array, upper: Array) -> Array:
    """Each corner's shortest path to the goal over the visibility graph whose edges keep
    their end's box on the right (a directed graph; inf: no path)."""
    n = len(corners)
    if n == 0:
        return np.zeros(0)
    nodes = np.concatenate([corners, goal[None]])  # the goal is node n
    i, j = np.triu_indices(n + 1, 1)
    free = ~segments_blocked(nodes[i], nodes[j], lower, upper)
    length = np.sqrt(((nodes[i] - nodes[j]) ** 2).sum(axis=1))
    # into[b]: the nodes a with an edge a -> b (towards b, its box on the right; the goal
    # has no box): Dijkstra from the goal over them
    into: list[list[tuple[float, int]]] = [[] for _ in range(n + 1)]
    for a, b, w in zip(i[free].tolist(), j[free].tolist(), length[free].tolist()):
        for frm, to in ((a, b), (b, a)):
            if to == n or bool(keeps_right(nodes[frm], nodes[to], centres[to])):
                into[to].append((w, frm))
    edges = into
    dist = np.full(n + 1, np.inf)
    dist[n] = 0.0
    heap = [(0.0, n)]
    while heap:
        d, u = heapq.heappop(heap)
        if d > dist[u]:
            continue
        for w, v in edges[u]:
            if d + w < dist[v]:
                dist[v] = d + w
                heapq.heappush(heap, (d + w, v))
    return dist[:n]
