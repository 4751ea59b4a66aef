"""Each built-in estimator's `estimate_many` is its `estimate` row by row, to the last bit
(agents/estimators.py), and the neighbour book takes the batch only where no neighbour is
dead, braked or silent (agents/neighbours.py)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hocbf_swarm.agents.estimators import Estimates, PeerState, PeerTable, make_estimator
from hocbf_swarm.agents.neighbours import NeighbourBook
from hocbf_swarm.models.config import robot_models
from hocbf_swarm.scenario import load

BUILT_INS = ["last", "zero", "split", "robust", "predict", "split_predict"]
coord = st.floats(-20.0, 20.0, allow_nan=False)


@st.composite
def tables(draw, dim: int):
    k = draw(st.integers(1, 12))
    rows = [draw(st.lists(coord, min_size=3 * dim, max_size=3 * dim)) for _ in range(k)]
    stamps = draw(st.lists(st.floats(0.0, 5.0), min_size=k, max_size=k))
    peers = [PeerState(j + 1, 7, stamps[j], np.array(r[:dim]), np.array(r[dim:2 * dim]), np.array(r[2 * dim:]))
             for j, r in enumerate(rows)]
    if draw(st.booleans()):  # a neighbour exactly at p_i: the worst-case input has no direction
        peers[0] = PeerState(1, 7, stamps[0], np.zeros(dim), peers[0].v, peers[0].u)
    return peers


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("name", BUILT_INS)
@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_estimate_many_is_estimate_row_by_row(name, dim, data):
    estimator = make_estimator(name)
    peers = data.draw(tables(dim))
    now = data.draw(st.floats(0.0, 6.0))
    u_max = np.array(data.draw(st.lists(st.floats(0.1, 5.0), min_size=len(peers), max_size=len(peers))))
    p_i = np.zeros(dim)
    many = estimator.estimate_many(PeerTable.of(peers), now, p_i, u_max)
    one = [estimator.estimate(q, now, p_i, float(u_max[k])) for k, q in enumerate(peers)]
    for field in ("p", "v", "u_hat", "margin_m", "share", "age_s", "speed_mps"):
        expected = np.array([np.asarray(getattr(e, field), dtype=float) for e in one])
        assert np.array_equal(getattr(many, field), expected), field  # bit for bit, not close
    assert {e.extrapolation for e in one} == {many.extrapolation}


def test_the_book_batches_only_the_neighbours_its_estimator_knows():
    s = load("swap_circle", ["time.mode=lockstep"])
    models = robot_models(s)
    book = NeighbourBook(s, 0, models, make_estimator("predict"))
    peers = [PeerState(j, 3, 1.0, np.array([j, 0.0]), np.array([0.5, 0.0]), np.zeros(2)) for j in (1, 2, 3)]
    assert isinstance(book.estimate_all(peers, 1.1, np.zeros(2)), Estimates)
    silent = s.network.neighbour_timeout + 1.2  # every share older than the timeout: reachable sets
    assert isinstance(book.estimate_all(peers, silent, np.zeros(2)), list)
    book.dead_now = (2,)
    book.note_alive(1.1)  # robot 2 left the tick's alive list: its estimate is the braked one
    listed = book.estimate_all(peers, 1.2, np.zeros(2))
    assert isinstance(listed, list) and listed[1].v.tolist() == book.estimate(peers[1], 1.2, np.zeros(2)).v.tolist()
    book.dead_now = ()
    assert isinstance(book.estimate_all([peers[0], peers[2]], 1.2, np.zeros(2)), Estimates)


@pytest.mark.parametrize("estimator", ["predict", "split_predict"])
def test_a_kinematic_neighbour_is_placed_where_it_was_within_its_speed_bound_over_the_age(estimator):
    # Its velocity jumps with each command: u_max a^2 / 2 of a held input is no bound on where
    # it went, and the disc (|v| + S) a about the forward point holds the disc S a about where
    # it was. One batched, one alone and one silent: each is placed where its share says it
    # was, with the margin S a; a double integrator is brought forward, with u_max a^2 / 2.
    from hocbf_swarm.agents.margins import kinematic_error_bound, state_error_bound

    s = load("heterogeneous", ["time.mode=lockstep"])
    models = robot_models(s)
    book = NeighbourBook(s, 0, models, make_estimator(estimator))
    peers = [PeerState(j, 3, 1.0, np.array([j, 0.0]), np.array([0.3, 0.0]), np.zeros(2)) for j in range(1, 5)]
    now, age = 1.12, 0.12
    many = book.estimate_all(peers, now, np.zeros(2))
    alone = [book.estimate(q, now, np.zeros(2)) for q in peers]
    silent_at = 1.0 + s.network.neighbour_timeout + 0.5
    silent = book.estimate_all(peers, silent_at, np.zeros(2))
    assert isinstance(many, Estimates) and isinstance(silent, list)
    for k, q in enumerate(peers):
        m = models[q.id]
        if m.relative_degree == 1:
            S = np.array([m.speed_bound])
            want = kinematic_error_bound(np.array([age]), np.array([0.3]), S, ["none"])[0][0]
            late = kinematic_error_bound(np.array([silent_at - 1.0]), np.array([0.3]), S, ["none"])[0][0]
            assert want > state_error_bound(age, 0.0, m.accel_bound, "velocity")[0]  # wider than before
            where, kind = q.p, "none"
        else:
            want = state_error_bound(age, 0.0, m.accel_bound, "velocity")[0]
            late = state_error_bound(silent_at - 1.0, 0.0, m.accel_bound, "velocity")[0]
            where, kind = q.p + q.v * age, "velocity"
        assert many.margin_m[k] == pytest.approx(want, rel=1e-12)
        assert alone[k].margin_m == many.margin_m[k]  # bit for bit
        assert many.p[k].tolist() == alone[k].p.tolist() == where.tolist()
        assert many.extrapolation[k] == alone[k].extrapolation == kind
        assert silent[k].margin_m == pytest.approx(late, rel=1e-12)
        assert silent[k].p.tolist() == (q.p if kind == "none" else q.p + q.v * (silent_at - 1.0)).tolist()
        # to track it (a formation's reference): where the estimator brings it, the likeliest place
        assert book.estimate(q, now, np.zeros(2), placed=False).p.tolist() == (q.p + q.v * age).tolist()
    assert {models[q.id].relative_degree for q in peers} == {1, 2}  # both kinds were asked
