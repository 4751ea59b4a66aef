"""Scoped shares (geometry/cells.py, protocol/scoped.py): the grid's coverage and hand-over
rules, the world's promise against brute force, and a robot crossing cell borders on the
in-process bus never missed by a neighbour within R."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hocbf_swarm.geometry import cells
from hocbf_swarm.protocol import keys
from hocbf_swarm.protocol.inbox import Doorbell
from hocbf_swarm.protocol.inproc import Bus, InprocSession
from hocbf_swarm.protocol.messages import Share, decode, encode
from hocbf_swarm.protocol.scoped import ScopedShares
from hocbf_swarm.scenario import ScenarioError
from hocbf_swarm.scenario import load as load_scenario

R, SPEED, LAG = 3.0, 2.0, 0.25
GRID = cells.Grid(cells.cell_size_needed(R, SPEED, LAG, 2), 2, 2)


def test_chunks_round_trip_and_only_the_canonical_form_is_a_cell() -> None:
    for cell in [(0, 0), (3, -2), (-1000, 999999)]:
        assert cells.parse_chunk(cells.chunk(cell), 2) == cell
    assert cells.parse_chunk(cells.chunk((1, 2, -3)), 3) == (1, 2, -3)
    for text in ["g03_1", "g-0_1", "g1", "g1_2_3", "x1_2", "g1_", "g_1", "g1_٣", "g1_+2", "g1_10000000", "3"]:
        assert cells.parse_chunk(text, 2) is None, text


coords = st.floats(-50, 50, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(coords, coords, st.floats(0, 2 * math.pi), st.floats(0, R), st.floats(0, 2 * math.pi),
       st.floats(0, SPEED * LAG))
def test_a_robot_within_R_is_in_the_block_of_a_cell_computed_up_to_the_lag_ago(x, y, a, r, b, drift) -> None:
    """Coverage: reach * s >= R + v lag, so wherever robot i was when its block was computed
    (up to v lag from where it is now), every position within R of it now is in the block."""
    p_i = np.array([x, y])
    p_j = p_i + r * np.array([math.cos(a), math.sin(a)])
    then = p_i + drift * np.array([math.cos(b), math.sin(b)])
    assert GRID.uses(GRID.cell(then), GRID.cell(p_j))


def test_the_block_after_moving_one_cell_was_already_subscribed() -> None:
    """Hand-over: B(q) lies inside S(q-1) when the cell moves by at most one per axis."""
    own = (4, -7)
    for step in itertools.product((-1, 0, 1), repeat=2):
        new = (own[0] + step[0], own[1] + step[1])
        assert GRID.block(new) <= GRID.subscribed(own)
    assert not GRID.block((own[0] + 2, own[1])) <= GRID.subscribed(own)  # the rule's limit


def test_the_promise_is_the_brute_force_rule() -> None:
    rng = np.random.default_rng(3)
    for _ in range(50):
        n = int(rng.integers(2, 12))
        prev = rng.integers(-4, 4, size=(n, 2))
        cur = prev + rng.integers(-1, 2, size=(n, 2))
        alive = sorted(rng.choice(n, size=int(rng.integers(1, n + 1)), replace=False).tolist())
        got = cells.promised(cur, prev, 2, alive)
        for i in alive:
            want = tuple(j for j in alive if j != i and (
                cells.chebyshev(tuple(cur[j]), tuple(prev[i])) <= 2
                or (tuple(cur[j]) != tuple(prev[j]) and cells.chebyshev(tuple(prev[j]), tuple(prev[i])) <= 2)))
            assert got[i] == want


def _share(robot: int, seq: int, p: np.ndarray) -> bytes:
    return encode(Share(robot, seq, 0.05 * seq, p, np.zeros(2), np.zeros(2), 0.05 * seq))


def test_a_robot_crossing_cell_borders_is_never_missed_within_R_and_is_forgotten_beyond() -> None:
    """Robot 1 drives straight past robot 0 across 14 cells (lockstep rule: a share of seq q
    is judged by robot 0's cell at q - 1). Every share of robot 1 within R + v lag of robot 0
    arrives and counts; once it is beyond robot 0's block, a departure says so."""
    bus = Bus()
    doorbell = Doorbell()
    run = "cells"
    here = np.array([0.3, 0.2])
    watcher = ScopedShares(GRID, run, 0, InprocSession(bus), doorbell, 256, here, {}, ring=False)
    path = [np.array([-20.0 + 0.1 * k, 1.0]) for k in range(400)]  # 40 m at 0.1 m per step
    mover = ScopedShares(GRID, run, 1, InprocSession(bus), doorbell, 256, path[0], {}, ring=False)
    seen: dict[int, str] = {}  # seq -> share or departure (what enters robot 0's link)
    delivered = 0
    for seq, p in enumerate(path, start=1):
        watcher.move(seq, here)  # robot 0 stays put, but publishes each step like any robot
        mover.move(seq, p)
        mover.publish(_share(1, seq, p))
        while (sample := watcher.try_recv()) is not None:
            delivered += 1
            msg = decode(sample.data, "share", 2, 1)
            kind = watcher.classify(sample.key, msg.p, msg.seq)
            if kind in ("share", "departure"):  # a copy's original, or an out-of-scope twin, aside
                assert msg.seq not in seen
                seen[msg.seq] = kind
    for seq, p in enumerate(path, start=1):
        if np.linalg.norm(p - here) <= R:
            assert seen.get(seq) == "share", (seq, p)
    assert mover.resubscriptions >= 13
    kinds = list(seen.values())
    assert kinds.count("departure") == 1  # the share after its last one in range says it left
    last_share = max(q for q, k in seen.items() if k == "share")
    assert seen[last_share + 1] == "departure"
    assert not any(k == "share" for q, k in seen.items() if q > last_share)
    # Deliveries are bounded by the subscribed square, not by the path: most never came.
    assert delivered < 0.6 * len(path)


def test_cell_keys_carry_the_robot_last_so_the_acl_and_the_sender_check_still_hold() -> None:
    key = keys.share_cell_key("r1", cells.chunk((2, -1)), 7)
    assert key == "swarm/r1/share/g2_-1/7"
    assert keys.id_from_key(key) == 7 and keys.cell_chunk_of(key) == "g2_-1"
    assert keys.cell_chunk_of(keys.robot_key("r1", "share", 7)) is None


def _ring(n: int, **network) -> dict:
    from hocbf_swarm.bench import ring_swap_scenario

    data = ring_swap_scenario(n, 5.0)
    data["network"] = network
    return data


def test_scoped_shares_derive_their_grid_and_refuse_what_they_cannot_serve() -> None:
    from hocbf_swarm.models.rules import peak_speed_mps, share_grid
    from hocbf_swarm.scenario import from_dict

    s = from_dict(_ring(20, share_scope="cells"))
    grid = share_grid(s)
    speed = cells.SPEED_FACTOR * peak_speed_mps(s)
    lag = 3 / s.control.rate_hz + cells.SUBSCRIPTION_LAG_S
    assert grid.reach * grid.size_m == pytest.approx(s.robots.sensing_radius + speed * lag)
    assert share_grid(from_dict(_ring(20))) is None
    with pytest.raises(ScenarioError, match=r"network.share_scope: must be 'all' or 'cells' \(got 'grid'\)"):
        from_dict(_ring(20, share_scope="grid"))
    with pytest.raises(ScenarioError, match=r"network.share_cell_m: must be >= .* \(got 1.0\)"):
        from_dict(_ring(20, share_scope="cells", share_cell_m=1.0))
    with pytest.raises(ScenarioError, match="network.share_cell_m: the jitter is unbounded"):
        from_dict(_ring(20, share_scope="cells", jitter="10ms", jitter_distribution="normal"))
    with pytest.raises(ScenarioError, match="network.share_scope: cells scope the shared states"):
        from_dict(_ring(20, share_scope="cells", neighbour_states="sensed"))
    with pytest.raises(ScenarioError, match="network.share_scope: a formation needs"):
        load_scenario("formation_rigid", ["network.share_scope=cells"])
