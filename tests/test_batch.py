"""A batch of robots stepped together (agents/batch.step_many) gives each robot the input it
gets stepped alone, to the last bit, whatever its batch: the barriers' `pair_rows_many`, the
states of one model taken in one call, and every stage after them."""

from __future__ import annotations

import numpy as np
import pytest

from hocbf_swarm.agents.batch import step_many
from hocbf_swarm.agents.controller import Controller
from hocbf_swarm.agents.estimators import PeerState
from hocbf_swarm.scenario import load

CASES = [
    ("stress/swap16", []),
    ("stress/swap16", ["estimator=split_predict", "control.barrier=backup", "control.margin=auto"]),
    ("case_study", ["estimator=predict", "control.margin=auto"]),
    ("case_study", ["estimator=robust", "control.barrier=backup", "control.speed_limit=auto"]),
    ("heterogeneous", []),
    ("stress/sphere12", ["estimator=split"]),
]


def random_swarm(s, rng) -> tuple[list[np.ndarray], list[list[PeerState]]]:
    """Every robot's state near its start, and what each knows of the others (shares of
    random ages, some inputs)."""
    from hocbf_swarm.models.config import robot_models

    models = robot_models(s)
    n, d = s.n_robots, s.dim
    starts = np.asarray(s.robots.start, dtype=float)
    p = starts + rng.normal(scale=0.6, size=starts.shape)
    v = rng.normal(scale=0.5, size=(n, d))
    xs = [models[i].state_from(p[i], v[i], np.zeros(len(models[i].extra_names))) for i in range(n)]
    peers = []
    for i in range(n):
        known = []
        for j in range(n):
            if j != i:
                age = float(rng.uniform(0.0, 0.15))
                u = rng.normal(scale=0.3, size=d)
                known.append(PeerState(j, 3, 1.0 - age, p[j], v[j], u))
        peers.append(known)
    return xs, peers


@pytest.mark.parametrize("name,sets", CASES)
def test_a_robot_stepped_in_a_batch_gets_the_input_it_gets_alone_to_the_bit(name, sets):
    s = load(name, sets)
    rng = np.random.default_rng(7)
    for _ in range(4):
        xs, peers = random_swarm(s, rng)
        alone = [Controller(s, i).step(xs[i], peers[i], 1.0) for i in range(s.n_robots)]
        together = step_many([Controller(s, i) for i in range(s.n_robots)], xs, peers, [1.0] * s.n_robots)
        for a, b in zip(alone, together):
            assert a.u.tobytes() == b.u.tobytes()
            assert a.status is b.status and a.fallback == b.fallback and a.rows == b.rows
            assert [n.id for n in a.neighbours] == [n.id for n in b.neighbours]
        # the pairs did meet: the batch made rows for neighbours
        assert max(out.rows for out in together) > 4


def test_a_batch_of_mixed_models_and_a_robot_without_neighbours_are_stepped_alike():
    s = load("heterogeneous")
    rng = np.random.default_rng(3)
    xs, peers = random_swarm(s, rng)
    peers[0] = []  # robot 0 knows nobody
    order = list(reversed(range(s.n_robots)))  # a batch in another order
    alone = {i: Controller(s, i).step(xs[i], peers[i], 1.0) for i in order}
    together = step_many([Controller(s, i) for i in order], [xs[i] for i in order], [peers[i] for i in order],
                         [1.0] * s.n_robots)
    for i, b in zip(order, together):
        assert alone[i].u.tobytes() == b.u.tobytes()
    assert together[order.index(0)].neighbours == ()
