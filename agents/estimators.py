"""Estimators of a neighbour's input u_j, the u_hat_j of (3.41).

The thesis's rule is `last`: u_hat_j is the last u_j received from j. Estimators are
swappable: each is a small class with `estimate(peer, now_s) -> u_hat_j`, registered by
name in `ESTIMATORS`, and selected by the scenario's top-level `estimator` key.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class PeerState:
    """What robot i knows of neighbour j: the last valid share message it received."""

    id: int
    seq: int
    stamp_s: float  # world time at which j's state and input were valid
    p: Array
    v: Array
    u: Array


class InputEstimator(Protocol):
    name: str

    def estimate(self, peer: PeerState, now_s: float) -> Array: ...


class LastInput:
    """u_hat_j = the last u_j received (the thesis's rule in (3.41))."""

    name = "last"

    def estimate(self, peer: PeerState, now_s: float) -> Array:
        return peer.u


class ZeroInput:
    """u_hat_j = 0: ignore what the neighbour does (a baseline)."""

    name = "zero"

    def estimate(self, peer: PeerState, now_s: float) -> Array:
        return np.zeros_like(peer.u)


ESTIMATORS: dict[str, type] = {cls.name: cls for cls in (LastInput, ZeroInput)}


def make_estimator(name: str) -> InputEstimator:
    try:
        return ESTIMATORS[name]()
    except KeyError:
        raise ValueError(f"unknown estimator {name!r}; choose one of {sorted(ESTIMATORS)}") from None
