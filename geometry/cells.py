"""Spatially scoped shares (`network.share_scope = "cells"`): a grid, and which cells a robot hears.

A robot publishes its share under `swarm/<run>/share/<cell>/<i>` (protocol/keys.py), the cell of
the position it shares: floor(p / s) per axis, s = `network.share_cell_m`. Robot i *uses* the
shares whose key cell lies within `reach` cells (Chebyshev distance) of its own share cell (its
block B_i) and *subscribes* one ring wider (S_i). Two facts carry the safety argument:

- Coverage. B_i holds every point within reach * s of any point of its centre cell. With
  reach * s >= R + v (lag), a robot j whose shared position is within the sensing radius R of
  where robot i is *now* has its key cell in the block robot i filtered that share with, as
  long as robot i moved less than v (lag) since that block was computed. `scope_for` derives s
  so (lag: three control periods, the share and sensing delay bounds, and 0.1 s for a
  subscription to reach the router in realtime).
- Hand-over. A block is used one step after the robot subscribed to it: moving one cell,
  B_i(q) lies inside S_i(q-1). In lockstep a share of seq q is filtered with B_i(q-1), whose
  cells were subscribed at seq q-2 or earlier, one full round trip through the world before
  any share of seq q is sent, so it reaches robot i for certain, and the world can promise it
  (`promised`): robot i waits for exactly those shares, and the trajectory does not depend on
  when subscriptions happened to propagate. A robot leaving a cell sends its share once more
  under the cell it left: robots that use the old cell and not the new one learn it is out of
  range (they forget it) instead of keeping a silent neighbour that no longer exists for them.

A robot must move less than one cell per control period (checked by `scope_for`). The world
learns each robot's share cell from its actuation (`Actuation.cell`).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

Cell = tuple[int, ...]
MAX_CELL_INDEX = 10**6  # |index| beyond this is refused by the codec (a 1 m grid spans 2000 km)
SUBSCRIPTION_LAG_S = 0.1  # realtime: the time allowed for a new subscription to reach the router
SPEED_FACTOR = 1.5  # avoidance manoeuvres can speed a robot past its nominal peak


@dataclass(frozen=True)
class Grid:
    """The cell size s (m), the block radius `reach` in cells, and the dimension."""

    size_m: float
    reach: int
    dim: int

    def cell(self, p) -> Cell:
        s = self.size_m
        return tuple(math.floor(x / s) for x in (p.tolist() if isinstance(p, np.ndarray) else p))

    def uses(self, own: Cell, cell: Cell) -> bool:
        """Whether a share under `cell` is in the block of a robot whose share cell is `own`."""
        r = self.reach
        return all(-r <= a - b <= r for a, b in zip(own, cell))

    def block(self, own: Cell) -> set[Cell]:
        return cells_within(own, self.reach)

    def subscribed(self, own: Cell) -> set[Cell]:
        return cells_within(own, self.reach + 1)

    @property
    def covered_m(self) -> float:
        """The radius every block holds around any point of its centre cell."""
        return self.reach * self.size_m


def chebyshev(a: Cell, b: Cell) -> int:
    return max(abs(x - y) for x, y in zip(a, b))


def cells_within(own: Cell, r: int) -> set[Cell]:
    offsets = itertools.product(range(-r, r + 1), repeat=len(own))
    return {tuple(c + d for c, d in zip(own, offset)) for offset in offsets}


def chunk(cell: Cell) -> str:
    """A cell as one key chunk: g3_-2 (g for grid; `_` separates the axes)."""
    return "g" + "_".join(str(int(c)) for c in cell)


def parse_chunk(text: str, dim: int) -> Cell | None:
    """The cell a key chunk names, or None if it names none in canonical form."""
    if not text.startswith("g") or not text.isascii():
        return None
    parts = text[1:].split("_")
    if len(parts) != dim:
        return None
    cell = []
    for part in parts:
        digits = part[1:] if part.startswith("-") else part
        if not digits.isdigit() or (digits[0] == "0" and len(digits) > 1) or part == "-0":
            return None
        value = int(part)
        if abs(value) > MAX_CELL_INDEX:
            return None
        cell.append(value)
    return tuple(cell)


def promised(current: np.ndarray, previous: np.ndarray, reach: int, alive: list[int]) -> dict[int, tuple[int, ...]]:
    """Lockstep: for each robot i, the robots j whose share of seq k robot i will receive and
    use, given every robot's share cell at seq k (`current`, from its actuation) and at seq
    k-1 (`previous`: robot i judges seq k by its own cell there). j's share of seq k
    goes under its current cell, and also under its previous one when it changed (the
    hand-over copy); robot i takes what arrives under a cell within `reach` of its seq k-1 cell.

    Arrays are (n, d) integer cells; returns {i: sorted ids} for i in `alive`."""
    idx = np.asarray(alive, dtype=int)
    if idx.size == 0:
        return {}
    cur, prev = current[idx], previous[idx]  # (a, d)
    own = prev  # a receiver judges seq k by its own cell at seq k-1
    near_cur = np.abs(own[:, None, :] - cur[None, :, :]).max(axis=2) <= reach
    moved = np.any(cur != prev, axis=1)
    near_prev = (np.abs(own[:, None, :] - prev[None, :, :]).max(axis=2) <= reach) & moved[None, :]
    hears = near_cur | near_prev
    np.fill_diagonal(hears, False)
    return {int(i): tuple(int(j) for j in idx[np.nonzero(hears[a])[0]]) for a, i in enumerate(idx)}


def cell_size_needed(sensing_radius_m: float, speed_mps: float, lag_s: float, reach: int) -> float:
    """The smallest s with reach * s >= R + v lag (the coverage rule above)."""
    return (sensing_radius_m + speed_mps * lag_s) / reach
