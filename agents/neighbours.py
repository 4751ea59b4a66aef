"""What robot i knows of each neighbour: who is alive, who is dead, and the estimate (3.41)
uses for each.

A neighbour's estimate is, in this order:
- dead (the lockstep tick's alive list left it out, or its realtime liveliness token went):
  the world brakes a robot whose commands stop (when its last command's lease ends:
  Scenario.command_lease_s after its stamp at most, world/world.py), so it is on its
  exact braked path when that is known (lockstep with a fault-free actuation channel, a model
  whose braking law is known: `braked_path`), else within a fixed disc (agents/topology.braked_disc);
- realtime, braked (the world's sensing lists whom it brakes now, for want of a command within
  its lease; a robot SIGSTOPped, or starved on an overloaded host): within the fixed disc of
  its braking from its last share, braking having begun by the first sensing that listed it.
  A token gone likewise: its process died by then, its last command's lease (its stamp, at
  most two control periods ahead of the world's clock, + command_lease_s) bounds when braking
  began. Before this a stopped
  robot was a reachable set whose centre kept moving at its last velocity while the world
  had long braked it, and its neighbours ran into it;
- silent for longer than network.neighbour_timeout: its reachable set (estimators.silent_neighbour);
- otherwise the scenario's estimator (agents/estimators.py).
Each bound is the neighbour's own: ||y_j''|| <= its model's accel_bound.

A kinematic neighbour (relative degree 1: its input is its velocity) has no acceleration
bound across its commands: in the age a of its state it can be anywhere within S_j a of where
it was, S_j its speed bound (margins.kinematic_error_bound). Brought forward at its velocity,
the disc that holds it is (|v_j| + S_j) a about the forward point, which contains the disc
S_j a about the point it was at: so a kinematic neighbour is placed where its state says it
was, never brought forward (its estimate's p is the share's, its extrapolation "none"), and
where a margin is the bound on a stale state's error (the silent neighbour's, and that of an
estimator that says `margin_is_bound`: predict, split_predict) it is S_j a. Its velocity and
u_hat are the estimator's. Measured on ten unicycles and ten diff-drive robots swapping under
100 ms + 30 % loss (docs/crowds.md): fewer infeasible steps and more goals than brought forward.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from hocbf_swarm.agents.estimators import (
    Estimates,
    Estimator,
    NeighbourEstimate,
    PeerState,
    PeerTable,
    silent_neighbour,
)
from hocbf_swarm.agents.margins import kinematic_error_bound
from hocbf_swarm.agents.topology import braked_disc
from hocbf_swarm.models.base import Array, RobotModel
from hocbf_swarm.spec import Scenario


class NeighbourBook:
    """Robot `robot_id`'s knowledge of the others' liveness, and its estimates of them."""

    def __init__(self, scenario: Scenario, robot_id: int, models: list[RobotModel], estimator: Estimator) -> None:
        self.id = robot_id
        self.models = models
        self.accel_bounds = np.array([float(m.accel_bound) for m in models])
        # robots whose acceleration bound is lower when slow (models/base.accel_bound_within)
        self.speed_aware = np.array([bool(getattr(m, "speed_aware_accel_bound", False)) for m in models])
        # a kinematic robot's speed bound (its velocity jumps with each command: agents/margins.py)
        kinematic = np.array([float(m.speed_bound) if m.relative_degree == 1 else np.inf for m in models])
        self.kinematic_speeds = kinematic if np.isfinite(kinematic).any() else None
        # a kinematic robot's speed ramp (control.speed_ramp_mps2), where its shares bound its
        # speed: in lockstep with every command applied in its own period (no fault on actuation,
        # so no older, faster command is still applied) and states taken from the shares
        # Lockstep with nothing on the actuation channel: the world applies each command in its
        # own period, exactly (a dead robot's braking below, and the speed ramp, rest on it).
        self.exact_commands = scenario.time.mode == "lockstep" and scenario.network.act_faultless()
        ramp = float(scenario.control.speed_ramp_mps2)
        kept = ramp > 0 and self.exact_commands and scenario.network.neighbour_states == "shared"
        ramps = np.array([ramp if kept and m.relative_degree == 1 else np.inf for m in models])
        self.kinematic_ramps = ramps if np.isfinite(ramps).any() else None
        # each robot's braking capability, where the models brake differently (a mixed swarm)
        braking = np.array([float(m.braking_accel) for m in models])
        self.braking_accels = braking if len(set(braking.tolist())) > 1 else None
        self.estimator = estimator
        self.margin_is_bound = bool(getattr(estimator, "margin_is_bound", False))  # module docstring
        self.period_s = scenario.control_period_s
        self.neighbour_timeout_s = scenario.network.neighbour_timeout
        # Dead robots. Lockstep: the tick's list of robots the world still hears (the node sets
        # it before each step; None in realtime); realtime: robots whose liveliness token went
        # (`gone`, set by the node). The world brakes a dead robot when its lease ends, so
        # from then on it is on its exact braked path or within a fixed disc (`estimate`).
        self.alive: tuple[int, ...] | None = None
        self.dead_now: tuple[int, ...] = ()  # lockstep: the tick's dead list (the complement of alive)
        self.gone: dict[int, float] = {}  # realtime: robots whose liveliness token went, and when
        self.dead_since: dict[int, float] = {}
        self._left_alive: dict[int, float] = {}  # lockstep: left the alive list (for good)
        # With commands applied exactly (`exact_commands`) the world held the input of a dead
        # robot's last share until its timeout, then braked it. Its path is then known (its
        # model's `braked_path`), no disc needed, when that last share has arrived.
        self.exact_dead = self.exact_commands
        # the longest the world applies a command after its stamp (world/world.py)
        self.command_lease_s = scenario.command_lease_s
        self.physics_dt_s = scenario.world.physics_dt_s
        # Realtime: robots the world's sensing lists as braked now, and since when (world time)
        self.realtime = scenario.time.mode == "realtime"
        self.braked_since: dict[int, float] = {}
        # Realtime: the latest braking can begin after a token went: the last command's stamp
        # leads the world's clock by at most two control periods, and its lease runs out then.
        self.lease_s = scenario.command_lease_s + 2 * self.period_s
        self._dead_paths: dict[int, tuple] = {}
        # Otherwise the disc: braking is certain to have begun when the last command's lease ran
        # out (command_lease_s after its stamp), and command_timeout_s after it reached the world
        # (at most act_delay_bound_s after it was sent), whichever came first, at the next physics
        # step (the world checks leases once per step). Unbounded delays: the lease alone.
        in_flight = scenario.network.act_delay_bound_s()
        held_s = self.command_lease_s if in_flight is None else min(self.command_lease_s,
                                                                    in_flight + scenario.world.command_timeout_s)
        self.braking_after_s = held_s + scenario.world.physics_dt_s

    def note_alive(self, now_s: float) -> None:
        """Robots that have left the tick's alive list (lockstep) or whose liveliness token
        went (realtime) are dead from then on."""
        if self.realtime:  # braked now, not for good: a robot whose commands return is no longer
            self.braked_since = {j: self.braked_since.get(j, now_s) for j in self.dead_now if j != self.id}
            return
        for j in self.dead_now:
            if j != self.id and j not in self._left_alive:
                self._left_alive[j] = now_s
        # A token that comes back (a process held past its session's lease, then resumed) is a
        # robot that moves again: no longer a braked path or disc.
        self.dead_since = {**self.gone, **self._left_alive}

    def _on_braked_path(self, peer: PeerState, path_of) -> NeighbourEstimate | None:
        """Where a dead robot is now on its exact braked path, and its input there."""
        path = self._dead_paths.get(peer.id)
        if path is None or path[0] != peer.stamp_s:
            known = path_of(peer.p, peer.v, np.asarray(peer.u, dtype=float), self.command_lease_s, self.physics_dt_s)
            path = (peer.stamp_s, known)
            self._dead_paths[peer.id] = path
        return path[1]

    def _braked_for(self, peer: PeerState, dead_at: float | None) -> float | None:
        """How old `peer`'s last known state was when the world's braking of it had certainly
        begun, or None if it may not be braked (module docstring)."""
        if self.realtime:
            starts = [self.gone[peer.id] + self.lease_s] if peer.id in self.gone else []
            if peer.id in self.braked_since:
                starts.append(self.braked_since[peer.id])
            return min(starts) - peer.stamp_s + self.physics_dt_s if starts else None
        if dead_at is None:
            return None
        return dead_at - peer.stamp_s + self.braking_after_s

    def accel_bounds_within(self, ids: list[int] | Array, speed_mps: Array, horizon_s: Array) -> Array:
        """Each neighbour's bound on ||y_j''|| over the next `horizon_s` from its reported speed:
        the constant `accel_bound`, or its model's speed-aware bound where it has one."""
        ids = np.asarray(ids, dtype=int)
        bounds = self.accel_bounds[ids]
        aware = self.speed_aware[ids]
        if aware.any():
            bounds = bounds.copy()
            speed, horizon = np.broadcast_to(speed_mps, ids.shape), np.broadcast_to(horizon_s, ids.shape)
            models = [self.models[j] for j in ids]
            for model in {id(m): m for m, a in zip(models, aware) if a}.values():  # one call per model
                mask = np.array([m is model for m in models])
                bounds[mask] = model.accel_bound_within(speed[mask], horizon[mask])
        return bounds

    def estimate(self, peer: PeerState, now_s: float, y: Array, placed: bool = True) -> NeighbourEstimate:
        """The estimate of neighbour `peer` that robot i (its safety output at y) uses now.
        `placed=False`: a kinematic neighbour as the estimator brings it forward, the best
        guess of where it is (a formation's reference), not the safe one (module docstring)."""
        known = self._known_otherwise(peer, now_s, y)
        if known is not None:
            return known
        estimate = self.estimator.estimate(peer, now_s, y, float(self.accel_bounds[peer.id]))
        return self._placed(peer, estimate, self.margin_is_bound) if placed else estimate

    def _placed(self, peer: PeerState, e: NeighbourEstimate, margin_is_bound: bool) -> NeighbourEstimate:
        """A kinematic neighbour's estimate where its state says it was (module docstring)."""
        speed_bound = np.inf if self.kinematic_speeds is None else float(self.kinematic_speeds[peer.id])
        if not np.isfinite(speed_bound):
            return e
        placed = e if e.extrapolation == "none" else dataclasses.replace(e, p=peer.p, extrapolation="none")
        if not margin_is_bound:
            return placed
        ramp = None if self.kinematic_ramps is None else self.kinematic_ramps[[peer.id]]
        pos_err, _ = kinematic_error_bound(np.array([e.age_s]), np.array([e.speed_mps]), np.array([speed_bound]),
                                           ["none"], ramp)
        return dataclasses.replace(placed, margin_m=float(pos_err[0]))

    def _placed_many(self, table: PeerTable, e: Estimates) -> Estimates:
        """`_placed` for a table's estimates, with one extrapolation per row where they differ."""
        if self.kinematic_speeds is None:
            return e
        speed_bound = self.kinematic_speeds[table.ids]
        jumps = np.isfinite(speed_bound)
        if not jumps.any():
            return e
        changes: dict = {}
        rows = (e.extrapolation,) * len(jumps) if isinstance(e.extrapolation, str) else tuple(e.extrapolation)
        forward = jumps & np.array([kind != "none" for kind in rows])
        if forward.any():
            p = np.array(e.p, dtype=float)
            p[forward] = table.p[forward]
            changes["p"] = p
            changes["extrapolation"] = tuple("none" if f else kind for kind, f in zip(rows, forward))
        if self.margin_is_bound:
            margin = np.array(e.margin_m, dtype=float)
            ramp = None if self.kinematic_ramps is None else self.kinematic_ramps[table.ids][jumps]
            margin[jumps] = kinematic_error_bound(e.age_s[jumps], e.speed_mps[jumps], speed_bound[jumps],
                                                  ["none"] * int(jumps.sum()), ramp)[0]
            changes["margin_m"] = margin
        return dataclasses.replace(e, **changes) if changes else e

    def estimate_all(self, peers: list[PeerState], now_s: float, y: Array,
                     table: PeerTable | None = None) -> list[NeighbourEstimate] | Estimates:
        """`estimate` of each of `peers`, in their order: as one `Estimates` when the estimator
        has `estimate_many` and each of them is left to it (none dead, braked or silent), else
        as a list. `table`: the peers' `PeerTable`, if the caller has it."""
        many = getattr(self.estimator, "estimate_many", None)
        flagged = (self.dead_since.keys() | self.braked_since.keys() | self.gone.keys()
                   if self.dead_since or self.braked_since or self.gone else ())
        if many is not None and not any(q.id in flagged for q in peers):
            table = table if table is not None else PeerTable.of(peers)
            if not (now_s - table.stamp_s > self.neighbour_timeout_s).any():
                return self._placed_many(table, many(table, now_s, y, self.accel_bounds[table.ids]))
        return [self.estimate(q, now_s, y) for q in peers]

    def _known_otherwise(self, peer: PeerState, now_s: float, y: Array) -> NeighbourEstimate | None:
        """A dead, braked or silent neighbour's estimate (module docstring); None when the
        estimator's is the one."""
        bound = float(self.accel_bounds[peer.id])
        dead_at = self.dead_since.get(peer.id)  # lockstep (realtime keeps braked_since and gone)
        # Its last answer was to the tick two periods before it left the alive list.
        if dead_at is not None and self.exact_dead and peer.stamp_s >= dead_at - 2 * self.period_s - 1e-9:
            path = self._on_braked_path(peer, self.models[peer.id].braked_path)
            if path is not None:
                ts, ps, vs, us = path
                k = min(int(np.searchsorted(ts, now_s - peer.stamp_s - 1e-9)), len(ts) - 1)
                speed = float(np.sqrt(vs[k] @ vs[k]))
                return NeighbourEstimate(ps[k], vs[k], us[k], speed_mps=speed)
        braked_for = self._braked_for(peer, dead_at)
        if braked_for is not None:
            centre, radius = braked_disc(peer.p, peer.v, braked_for, bound)
            zero = np.zeros(len(peer.p))
            return NeighbourEstimate(centre, zero, zero, fixed_radius_m=radius)
        if now_s - peer.stamp_s > self.neighbour_timeout_s:
            return self._placed(peer, silent_neighbour(peer, now_s, y, bound), margin_is_bound=True)
        return None
