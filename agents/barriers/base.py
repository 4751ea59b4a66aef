"""The barrier seam: what a barrier is given, and what it must give back.

A barrier turns robot i's state, its walls and obstacles, and what it knows of its neighbours
into affine rows `A u >= b` in robot i's own input u, which the controller's QP (3.42) keeps.
It never solves anything and never sees the network: the controller (agents/controller.py)
chooses the neighbours, estimates them (agents/estimators.py), solves the QP and falls back;
the barrier answers five questions:

- `serves(model)`: can it keep this robot model safe (None), or why not (a sentence)?
- `sampling_margins(robot)`: how much to widen the safety distances so that a condition met
  at the samples holds over the hold interval (`control.margin = "auto"`);
- `static_rows(robot, state)`: the rows of the walls and obstacles (they depend on robot i
  alone);
- `pair_rows(robot, state, near)`: the rows of the neighbours in the QP; optionally
  `pair_rows_many(robot, states, nears)`, the same for several robots of one setup at once
  (agents/batch.py), equal to `pair_rows` robot by robot, bit for bit (tests/test_batch.py);
- `on_infeasible(robot, state, qp)`: its own answer when the QP has none (an input and a
  status), or None for the controller's fallback (`control.fallback`).

Implementations: agents/barriers/hocbf.py (the thesis), braking.py (Wang, Ames and Egerstedt
2017), backup.py (braking along the backup trajectory). A new barrier is one class with these
members and an entry point in the group `hocbf_swarm.barriers` (spec/registry.py); it is then
chosen by `control.barrier = "<its name>"` in every process of a run.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from hocbf_swarm.agents.hocbf import Rows
from hocbf_swarm.geometry.obstacles import ObstacleArrays
from hocbf_swarm.models.base import RobotModel

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class RobotSetup:
    """What a barrier knows of robot i for the whole run (the controller builds it once)."""

    model: RobotModel
    dim: int
    period_s: float  # T: how long each input is held
    gamma: float  # control.gamma: alpha_1(s) = alpha_2(s) = gamma s
    braking_gamma: float  # control.braking_gamma
    backup_gamma: float  # control.backup_gamma
    alpha: float  # the acceleration robot i can brake with in any direction (m/s^2; inf: at once)
    accel_bound: float  # max ||y''|| of robot i under an admissible held input
    d_safe: float  # m: the pair distance robot i keeps, with its output offset and margin
    r_safe: float  # m: the distance to obstacles and walls, with its output offset and margin
    obstacles: ObstacleArrays
    lower: Array | None  # the workspace's corners when its faces are walls, else None
    upper: Array | None
    auto_margin: bool  # control.margin = "auto": margins from the age of what is known


@dataclass(frozen=True)
class RobotState:
    """Robot i now, as the barriers see it: its state, its safety output y (and y' when y
    has relative degree 2), and y^(r) = drift + G u (models/base.py)."""

    x: Array
    y: Array
    y_dot: Array | None
    drift: Array
    gain: Array


@dataclass(frozen=True)
class Neighbours:
    """The k neighbours in the QP, as robot i estimates them (one row each): world-frame
    safety outputs, their velocities and accelerations (the u_hat_j of (3.41)), and how far
    to trust them."""

    p: Array  # (k, d) y_j
    v: Array  # (k, d) y_j'
    u_hat: Array  # (k, d) the estimate of y_j''
    share: Array  # (k,) robot i's part of each pair's condition (1: all of it)
    margin_m: Array  # (k,) the estimator's own widening of the distance
    age_s: Array  # (k,) how old the state behind p and v is
    speed_mps: Array  # (k,) the speed j reported
    extrapolation: tuple[str, ...]  # how each estimate was brought forward (agents/margins.py)
    accel_bound: Array  # (k,) max ||y_j''||: bounds what j can do in the meantime
    fixed_radius_m: Array | None  # (k,) robots known braked: the disc each stays in; None if none
    offsets_m: Array | None  # (k,) the neighbours' output offsets l_j; None if all are 0
    # (k,) a kinematic neighbour's speed bound S_j (its velocity jumps with each command; inf
    # for a neighbour of relative degree 2); None if none is kinematic (agents/margins.py)
    kinematic_speed_mps: Array | None = None
    # (k,) each neighbour's braking capability alpha_j (inf: it stops at once) where the swarm's
    # models brake differently; None where every robot brakes as robot i does
    braking_accel_mps2: Array | None = None
    # (k,) each neighbour's speed ramp rho_j where its shares bound its speed (control.speed_ramp_mps2;
    # inf: none); None if no neighbour's does (agents/margins.kinematic_error_bound)
    kinematic_ramp_mps2: Array | None = None

    def __len__(self) -> int:
        return len(self.p)


class Barrier(Protocol):
    """The seam (module docstring)."""

    name: str
    obstacle_kinds: tuple[str, ...] | None  # the obstacle kinds it knows; None: every kind

    def serves(self, model: RobotModel) -> str | None: ...

    def sampling_margins(self, robot: RobotSetup) -> tuple[float, float]: ...

    def static_rows(self, robot: RobotSetup, state: RobotState) -> Rows: ...

    def pair_rows(self, robot: RobotSetup, state: RobotState, near: Neighbours) -> Rows: ...

    def on_infeasible(self, robot: RobotSetup, state: RobotState, qp: Any) -> tuple[Array, Any] | None: ...


def flatten(states: list[RobotState], nears: list[Neighbours]) -> tuple[Array, Array | None, Neighbours] | None:
    """Several robots' neighbours as one table, and each pair's robot's y and y' (one row per
    pair, repeated), for a barrier's `pair_rows_many`; None when their neighbours differ in
    kind (some with braked discs or output offsets, some without: stepped robot by robot)."""
    if any(len({getattr(n, name) is None for n in nears}) > 1
           for name in ("fixed_radius_m", "offsets_m", "kinematic_speed_mps", "braking_accel_mps2",
                        "kinematic_ramp_mps2")):
        return None
    counts = [len(n) for n in nears]
    y = np.repeat(np.stack([s.y for s in states]), counts, axis=0)
    y_dot = (np.repeat(np.stack([s.y_dot for s in states]), counts, axis=0)  # type: ignore[misc]
             if states[0].y_dot is not None else None)

    def cat(name: str) -> Any:
        return np.concatenate([getattr(n, name) for n in nears])

    fixed = cat("fixed_radius_m") if nears[0].fixed_radius_m is not None else None
    offsets = cat("offsets_m") if nears[0].offsets_m is not None else None
    kinematic = cat("kinematic_speed_mps") if nears[0].kinematic_speed_mps is not None else None
    braking = cat("braking_accel_mps2") if nears[0].braking_accel_mps2 is not None else None
    ramps = cat("kinematic_ramp_mps2") if nears[0].kinematic_ramp_mps2 is not None else None
    flat = Neighbours(cat("p"), cat("v"), cat("u_hat"), cat("share"), cat("margin_m"), cat("age_s"), cat("speed_mps"),
                      tuple(e for n in nears for e in n.extrapolation), cat("accel_bound"), fixed, offsets, kinematic,
                      braking, ramps)
    return y, y_dot, flat


def split_rows(rows: Rows, nears: list[Neighbours]) -> list[Rows]:
    """One table's rows back to each robot's (the order of `flatten`)."""
    bounds = np.cumsum([0] + [len(n) for n in nears])
    return [Rows(rows.A[a:b], rows.b[a:b]) for a, b in zip(bounds[:-1], bounds[1:])]


def no_rows(width: int) -> Rows:
    return Rows(np.zeros((0, width)), np.zeros(0))


def stack(parts: list[Rows], width: int) -> Rows:
    """Rows of several parts, in order."""
    if not parts:
        return no_rows(width)
    if len(parts) == 1:
        return parts[0]
    return Rows(np.concatenate([r.A for r in parts]), np.concatenate([r.b for r in parts]))


def point_mass(model: RobotModel) -> str | None:
    """None if the model's input is its position's acceleration (the double integrator), else
    why a point-mass barrier cannot serve it."""
    if model.relative_degree == 2 and model.inputs_are_output_accel and model.output_offset_m == 0:
        return None
    return (f"the {model.name} model's input is not its position's acceleration; this barrier is "
            "built on p'' = u (double integrators): use control.barrier = \"hocbf\"")
