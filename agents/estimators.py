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
- `predict`  extrapolate j's state over the message age a with its last input, and widen
             the safety distance by u_max a^2, the largest position error that an input
             differing by at most 2 u_max can build up in a (an ISSf-style bounded error).

Selected by the scenario's top-level `estimator` key; register new ones in `ESTIMATORS`.
A neighbour silent for longer than `network.neighbour_timeout` is handled in the
controller, not here: it is replaced by its reachable set (see `silent_neighbour`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class PeerState:
    """What robot i knows of neighbour j."""

    id: int
    seq: int
    stamp_s: float  # world time at which p and v were valid
    p: Array
    v: Array
    u: Array  # j's last input as received
    u_stamp_s: float | None = None  # world time of the message u came in (default: stamp_s)

    @property
    def input_stamp_s(self) -> float:
        return self.stamp_s if self.u_stamp_s is None else self.u_stamp_s


@dataclass(frozen=True)
class NeighbourEstimate:
    p: Array
    v: Array
    u_hat: Array
    margin_m: float = 0.0
    share: float = 1.0


class Estimator(Protocol):
    name: str

    def estimate(self, peer: PeerState, now_s: float, p_i: Array, u_max: float) -> NeighbourEstimate: ...


class LastInput:
    name = "last"

    def estimate(self, peer: PeerState, now_s: float, p_i: Array, u_max: float) -> NeighbourEstimate:
        return NeighbourEstimate(peer.p, peer.v, peer.u)


class ZeroInput:
    name = "zero"

    def estimate(self, peer: PeerState, now_s: float, p_i: Array, u_max: float) -> NeighbourEstimate:
        return NeighbourEstimate(peer.p, peer.v, np.zeros_like(peer.u))


class SplitResponsibility:
    name = "split"

    def estimate(self, peer: PeerState, now_s: float, p_i: Array, u_max: float) -> NeighbourEstimate:
        return NeighbourEstimate(peer.p, peer.v, np.zeros_like(peer.u), share=0.5)


def worst_case_input(p_i: Array, p_j: Array, u_max: float) -> Array:
    """The input of j that decreases ||p_i - p_j|| fastest: u_max towards i."""
    gap = np.asarray(p_i) - np.asarray(p_j)
    norm = float(np.linalg.norm(gap))
    return np.zeros_like(gap) if norm == 0.0 else u_max * gap / norm


class RobustInput:
    name = "robust"

    def estimate(self, peer: PeerState, now_s: float, p_i: Array, u_max: float) -> NeighbourEstimate:
        return NeighbourEstimate(peer.p, peer.v, worst_case_input(p_i, peer.p, u_max))


class PredictState:
    name = "predict"

    def estimate(self, peer: PeerState, now_s: float, p_i: Array, u_max: float) -> NeighbourEstimate:
        age = max(0.0, now_s - peer.stamp_s)
        p = peer.p + peer.v * age + 0.5 * peer.u * age**2
        v = peer.v + peer.u * age
        return NeighbourEstimate(p, v, peer.u, margin_m=u_max * age**2)


def silent_neighbour(peer: PeerState, now_s: float, p_i: Array, u_max: float) -> NeighbourEstimate:
    """A neighbour not heard of for long: it may be anywhere within u_max a^2 / 2 of where its
    last velocity would have taken it, doing the worst it can."""
    age = max(0.0, now_s - peer.stamp_s)
    p = peer.p + peer.v * age
    return NeighbourEstimate(p, peer.v, worst_case_input(p_i, p, u_max), margin_m=0.5 * u_max * age**2)


ESTIMATORS: dict[str, type] = {cls.name: cls for cls in
                               (LastInput, ZeroInput, SplitResponsibility, RobustInput, PredictState)}


def make_estimator(name: str) -> Estimator:
    try:
        return ESTIMATORS[name]()
    except KeyError:
        raise ValueError(f"unknown estimator {name!r}; choose one of {sorted(ESTIMATORS)}") from None
