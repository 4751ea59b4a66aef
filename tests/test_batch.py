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
    # kinematic neighbours placed where they were, double integrators brought forward
    ("heterogeneous", ["estimator=split_predict", "control.barrier=backup", "control.margin=auto"]),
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


def test_the_walls_of_many_robots_are_each_robots_walls_to_the_bit():
    from hocbf_swarm.agents import hocbf

    rng = np.random.default_rng(11)
    for d in (2, 3):
        p = rng.uniform(-1.0, 11.0, size=(200, d))  # some outside the workspace
        v = rng.normal(size=(200, d))
        v[::7] = 0.0  # at rest: signed zeros
        lower, upper = np.zeros(d), np.full(d, 10.0)
        many = hocbf.wall_barrier_many(p, v, lower, upper, 0.3)
        rows = hocbf.hocbf_rows(many, 0.8)
        for r in range(len(p)):
            one = hocbf.wall_barrier(p[r], v[r], lower, upper, 0.3)
            for a, b in zip(one, many):  # equal values; h' of a robot at rest may differ in a zero's sign
                assert np.array_equal(a, b[r])
            alone = hocbf.hocbf_rows(one, 0.8)  # ... which no row keeps: the rows are equal to the bit
            assert alone.A.tobytes() == rows.A[r].tobytes() and alone.b.tobytes() == rows.b[r].tobytes()


def test_a_step_of_many_assumptions_records_what_each_command_would_alone():
    from hocbf_swarm.protocol.messages import Assumed
    from hocbf_swarm.world.monitor import AssumptionMonitor

    rng = np.random.default_rng(5)
    applied = rng.normal(size=(6, 2))
    commands = [(i, tuple(Assumed(j, rng.normal(size=2), float(rng.uniform(0, 0.2))) for j in range(6) if j != i))
                for i in range(6)]
    commands.append((2, (Assumed(2, np.zeros(2), 0.0), Assumed(9, np.zeros(2), 0.0))))  # itself, unknown: ignored
    alone, together = AssumptionMonitor(), AssumptionMonitor()
    for i, assumed in commands:
        alone.observe(0.5, i, assumed, applied)
    together.observe_many(0.5, commands, applied)
    assert together.take_rows() == alone.take_rows() and len(together.pending) == 0
    assert together.summary() == alone.summary() and together.errors.count == 30


def test_the_sidesteps_of_many_robots_are_each_robots_sidestep_to_the_bit():
    from hocbf_swarm.agents.nominal import keep_right_bias, keep_right_biases

    rng = np.random.default_rng(2)
    for d in (2, 3):
        for _ in range(50):
            B = int(rng.integers(1, 9))
            p, goals = rng.uniform(0, 10, size=(B, d)), rng.uniform(0, 10, size=(B, d))
            nbrs = [p[r] + rng.normal(scale=1.5, size=(int(rng.integers(0, 6)), d)) for r in range(B)]
            many = keep_right_biases(p, nbrs, goals, 0.8, 2.0, 0.5)
            for r in range(B):
                alone = keep_right_bias(p[r], nbrs[r], goals[r], 0.8, 2.0, 0.5)
                assert alone.tobytes() == many[r].tobytes()
                assert len(nbrs[r]) or not many[r].any()  # nobody near: no sidestep
