"""Estimators of a neighbour's state and input for the pair constraint (3.41).

The thesis's rule is `last`: u_hat_j is the last u_j received from j, and j's state is
taken as received. Each estimator maps what robot i knows of j (`PeerState`) to a
`NeighbourEstimate`: the position and velocity to use, u_hat_j, an extra safety margin
(m), and i's share of the pair constraint (1: i enforces all of it; 1/2: reciprocal).

- `last`     u_hat_j = last u_j received; state as received (thesis).
- `zero`     u_hat_j = 0.
- `split`    reciprocal responsibility (Wang, Ames and Egerstedt 2017): each robot of the
             pair enforces half of psi_2 >= 0 and assumes nothing of the other's input.
- `robust`   the worst case over ||u_j|| <= u_max: u_hat_j = u_max (p_i - p_j)/||p_i - p_j||,
             the input that closes the gap fastest.
- `predict`  extrapolate j's position over the message age a at its velocity, keep u_hat_j =
             its last input, and widen the safety distance by u_max a^2 / 2, the largest
             position error that an input of norm <= u_max builds up in a (an ISSf-style
             bounded error). (Until 2026-12-13 it extrapolated with u_j too; see the class.)
- `split_predict`  `split`'s reciprocal responsibility on `predict`'s extrapolated position:
             the estimator the docs recommend with the backup barrier.

Each estimator also says how it treats j's state (`extrapolation`: "none" as received,
"velocity" brought forward at j's velocity), which fixes the worst-case error of that state
(`margins.state_error_bound`); `predict`'s margin and `control.margin = "auto"` use it.

Selected by the scenario's top-level `estimator` key; a new one is a class with `name`,
`extrapolation` and `estimate`, registered by an entry point (spec/registry.py). It may also
have `estimate_many`: the estimates of k neighbours at once, from a `PeerTable` (their states
as arrays) to an `Estimates` (arrays, one row each), which the controller then takes instead of
k calls of `estimate` (`estimate_all`); each built-in's equals its `estimate` row by row, bit
for bit (tests/test_estimators.py), as a user's must.
A neighbour silent for longer than `network.neighbour_timeout` is handled in the
controller, not here: it is replaced by its reachable set (see `silent_neighbour`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np
import numpy.typing as npt

from hocbf_swarm.agents.margins import state_error_bound
from hocbf_swarm.protocol.messages import Share
from hocbf_swarm.spec import registry

Array = npt.NDArray[np.float64]


class PeerState(NamedTuple):
    """What robot i knows of neighbour j (a named tuple: every receiver makes one for every
    share it takes, so it must be cheap to make)."""

    id: int
    seq: int
    stamp_s: float  # world time at which p and v were valid
    p: Array
    v: Array
    u: Array  # j's last input as received
    u_stamp_s: float | None = None  # world time of the message u came in (default: stamp_s)
    # [p, v, u] as one array when p, v, u are its thirds (a share as decoded): the compiled step
    # (agents/compiled.py) gathers every peer in one concatenation; None otherwise
    pvu: Array | None = None

    @property
    def input_stamp_s(self) -> float:
        return self.stamp_s if self.u_stamp_s is None else self.u_stamp_s


def peer_of_share(sender: int, msg: Share) -> PeerState:
    """What a share says of its sender, as a receiver keeps it when peers' states are shared
    (not sensed): the same for every receiver (a decoded share's arrays are read-only)."""
    base = msg.p.base  # a decoded share's p, v, u are thirds of one array (protocol/messages.py)
    whole = base if base is not None and msg.v.base is base and msg.u.base is base else None
    return PeerState(sender, msg.seq, msg.t, msg.p, msg.v, msg.u, None, whole)


@dataclass(frozen=True)
class NeighbourEstimate:
    p: Array
    v: Array
    u_hat: Array
    margin_m: float = 0.0  # the estimator's own widening of the safety distance
    share: float = 1.0
    age_s: float = 0.0  # how old the state behind p and v is
    extrapolation: str = "none"  # how p and v were brought forward over age_s (margins.py)
    speed_mps: float = 0.0  # the speed j reported, which bounds how far it moved since
    fixed_radius_m: float = 0.0  # a robot known braked: the disc it stays in (agents/topology.braked_disc)


@dataclass(frozen=True)
class PeerTable:
    """k neighbours' `PeerState`s as arrays, one row each, in their order."""

    ids: npt.NDArray[np.intp]
    p: Array  # (k, d)
    v: Array  # (k, d)
    u: Array  # (k, d)
    stamp_s: Array  # (k,)

    @classmethod
    def of(cls, peers: list[PeerState]) -> PeerTable:
        return cls(np.array([q.id for q in peers], dtype=np.intp), np.array([q.p for q in peers]),
                   np.array([q.v for q in peers]), np.array([q.u for q in peers]),
                   np.array([q.stamp_s for q in peers], dtype=float))

    def take(self, rows: list[int]) -> PeerTable:
        """The table of `rows` of this one, in that order."""
        return PeerTable(self.ids[rows], self.p[rows], self.v[rows], self.u[rows], self.stamp_s[rows])


@dataclass(frozen=True)
class Estimates:
    """k `NeighbourEstimate`s as arrays, one row each (none of them a braked disc)."""

    p: Array  # (k, d)
    v: Array  # (k, d)
    u_hat: Array  # (k, d)
    margin_m: Array  # (k,)
    share: Array  # (k,)
    age_s: Array  # (k,)
    speed_mps: Array  # (k,)
    extrapolation: str | tuple[str, ...]  # one for all rows, or one per row (agents/neighbours.py)


class Estimator(Protocol):
    name: str
    extrapolation: str

    def estimate(self, peer: PeerState, now_s: float, p_i: Array, u_max: float) -> NeighbourEstimate: ...


def _speeds(v: Array) -> Array:
    # (v * v).sum(axis=1) is v @ v row by row to the last bit (an einsum is not, in 3-D)
    return np.sqrt((v * v).sum(axis=1))


def _ages(table: PeerTable, now_s: float) -> Array:
    return np.maximum(0.0, now_s - table.stamp_s)


def _received_many(table: PeerTable, now_s: float, u_hat: Array, share: float = 1.0) -> Estimates:
    """`_as_received` for a table."""
    k = len(table.ids)
    return Estimates(table.p, table.v, u_hat, np.zeros(k), np.full(k, share), _ages(table, now_s), _speeds(table.v),
                     "none")


def _as_received(peer: PeerState, now_s: float, u_hat: Array, share: float = 1.0) -> NeighbourEstimate:
    return NeighbourEstimate(peer.p, peer.v, u_hat, share=share, age_s=max(0.0, now_s - peer.stamp_s),
                             speed_mps=float(np.sqrt(peer.v @ peer.v)))


class LastInput:
    name = "last"
    extrapolation = "none"

    def estimate(self, peer: PeerState, now_s: float, p_i: Array, u_max: float) -> NeighbourEstimate:
        return _as_received(peer, now_s, peer.u)

    def estimate_many(self, table: PeerTable, now_s: float, p_i: Array, u_max: Array) -> Estimates:
        return _received_many(table, now_s, table.u)


class ZeroInput:
    name = "zero"
    extrapolation = "none"

    def estimate(self, peer: PeerState, now_s: float, p_i: Array, u_max: float) -> NeighbourEstimate:
        return _as_received(peer, now_s, np.zeros_like(peer.u))

    def estimate_many(self, table: PeerTable, now_s: float, p_i: Array, u_max: Array) -> Estimates:
        return _received_many(table, now_s, np.zeros_like(table.u))


class SplitResponsibility:
    name = "split"
    extrapolation = "none"

    def estimate(self, peer: PeerState, now_s: float, p_i: Array, u_max: float) -> NeighbourEstimate:
        return _as_received(peer, now_s, np.zeros_like(peer.u), share=0.5)

    def estimate_many(self, table: PeerTable, now_s: float, p_i: Array, u_max: Array) -> Estimates:
        return _received_many(table, now_s, np.zeros_like(table.u), share=0.5)


def worst_case_input(p_i: Array, p_j: Array, u_max: float) -> Array:
    """The input of j that decreases ||p_i - p_j|| fastest: u_max towards i."""
    gap = np.asarray(p_i) - np.asarray(p_j)
    norm = float(np.linalg.norm(gap))
    return np.zeros_like(gap) if norm == 0.0 else u_max * gap / norm


class RobustInput:
    name = "robust"
    extrapolation = "none"

    def estimate(self, peer: PeerState, now_s: float, p_i: Array, u_max: float) -> NeighbourEstimate:
        return _as_received(peer, now_s, worst_case_input(p_i, peer.p, u_max))

    def estimate_many(self, table: PeerTable, now_s: float, p_i: Array, u_max: Array) -> Estimates:
        gap = np.asarray(p_i) - table.p
        norm = _speeds(gap)[:, None]
        with np.errstate(invalid="ignore", divide="ignore"):
            u_hat = np.where(norm == 0.0, 0.0, u_max[:, None] * gap / norm)
        return _received_many(table, now_s, u_hat)


class SplitPredict:
    name = "split_predict"
    extrapolation = "velocity"
    margin_is_bound = True  # its margin_m is state_error_bound's (agents/neighbours.py: kinematic neighbours)

    def estimate(self, peer: PeerState, now_s: float, p_i: Array, u_max: float) -> NeighbourEstimate:
        return _predicted(peer, now_s, u_max, np.zeros_like(peer.u), 0.5)

    def estimate_many(self, table: PeerTable, now_s: float, p_i: Array, u_max: Array) -> Estimates:
        return _predicted_many(table, now_s, u_max, np.zeros_like(table.u), 0.5)


def _predicted(peer: PeerState, now_s: float, u_max: float, u_hat: Array, share: float) -> NeighbourEstimate:
    """j's position brought forward over the age of its state at its reported velocity, the
    safety distance widened by the largest error that leaves (u_max a^2 / 2)."""
    age = max(0.0, now_s - peer.stamp_s)
    margin = float(state_error_bound(age, 0.0, u_max, "velocity")[0])
    return NeighbourEstimate(peer.p + peer.v * age, peer.v, u_hat, margin_m=margin, share=share, age_s=age,
                             extrapolation="velocity", speed_mps=float(np.sqrt(peer.v @ peer.v)))


def _predicted_many(table: PeerTable, now_s: float, u_max: Array, u_hat: Array, share: float) -> Estimates:
    """`_predicted` for a table."""
    age = _ages(table, now_s)
    margin = state_error_bound(age, 0.0, u_max, "velocity")[0]
    return Estimates(table.p + table.v * age[:, None], table.v, u_hat, margin, np.full(len(age), share), age,
                     _speeds(table.v), "velocity")


class PredictState:
    """Extrapolation uses j's velocity only, not its last input: u_hat_j already enters the
    row of (3.41), and feeding it through the state as well closed a second loop through the
    neighbour's reaction; two robots facing each other in a corridor then locked into a
    period-2 cycle (u alternating +-1.96 m/s^2 every step, half the QPs infeasible)."""

    name = "predict"
    extrapolation = "velocity"
    margin_is_bound = True

    def estimate(self, peer: PeerState, now_s: float, p_i: Array, u_max: float) -> NeighbourEstimate:
        return _predicted(peer, now_s, u_max, peer.u, 1.0)

    def estimate_many(self, table: PeerTable, now_s: float, p_i: Array, u_max: Array) -> Estimates:
        return _predicted_many(table, now_s, u_max, table.u, 1.0)


def silent_neighbour(peer: PeerState, now_s: float, p_i: Array, u_max: float) -> NeighbourEstimate:
    """A neighbour not heard of for long: it may be anywhere within u_max a^2 / 2 of where its
    last velocity would have taken it, doing the worst it can."""
    age = max(0.0, now_s - peer.stamp_s)
    p = peer.p + peer.v * age
    margin = float(state_error_bound(age, 0.0, u_max, "velocity")[0])  # u_max age^2 / 2
    return NeighbourEstimate(p, peer.v, worst_case_input(p_i, p, u_max), margin_m=margin,
                             age_s=age, extrapolation="velocity", speed_mps=float(np.sqrt(peer.v @ peer.v)))


def make_estimator(name: str) -> Estimator:
    """The estimator registered as `name` (spec/registry.py: the built-ins above are entry
    points of the group hocbf_swarm.estimators, as a user's are)."""
    try:
        return registry.load("estimator", name)()
    except registry.RegistryError as exc:
        raise ValueError(str(exc)) from None
