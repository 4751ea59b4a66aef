"""The per-robot controller (3.42): what it computes must not depend on message order."""

from __future__ import annotations

import numpy as np

from agents.controller import RobotController
from agents.estimators import PeerState
from swarm.scenario import load


def test_the_input_does_not_depend_on_the_order_peers_are_listed_in():
    # Two neighbours mirrored about robot 0's heading are exactly equidistant: their rows
    # must still enter the QP in one order, or lockstep runs stop being bit-identical.
    s = load("crossing")
    p, v = np.array([5.0, 5.0]), np.array([0.3, 0.3])
    a = PeerState(1, 3, 0.0, np.array([6.0, 5.5]), np.array([-0.2, 0.1]), np.array([0.5, -0.1]))
    b = PeerState(2, 3, 0.0, np.array([5.5, 6.0]), np.array([0.1, -0.2]), np.array([-0.1, 0.5]))
    assert np.linalg.norm(a.p - p) == np.linalg.norm(b.p - p)
    first = RobotController(s, 0).step(p, v, [a, b], 0.0)
    second = RobotController(s, 0).step(p, v, [b, a], 0.0)
    assert first.u.tobytes() == second.u.tobytes()
    assert [n.id for n in first.neighbours] == [n.id for n in second.neighbours] == [1, 2]
