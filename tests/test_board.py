"""The in-process share board (agents/board.py) against each node's own subscription: the same
node state after the run, field by field, and the same trajectory."""

from __future__ import annotations

import contextlib
import io
import json

import numpy as np
import pytest

from hocbf_swarm import inproc
from hocbf_swarm.agents.board import ShareBoard
from hocbf_swarm.agents.share_fates import BERNOULLI, BURSTS
from hocbf_swarm.scenario import load

FAST = ["time.mode=lockstep", "time.transport=inproc", "world.figures=false", "world.recording=false"]


def _run(tmp_path, name: str, sets: list[str], board: bool, monkeypatch) -> tuple[list, dict]:
    """One in-process run; its nodes (as the host had them) and its summary."""
    hosts = []

    class Recording(inproc.NodeHost):
        def __init__(self, nodes, *args):
            super().__init__(nodes, *args)
            hosts.append(self)

    monkeypatch.setattr(inproc, "NodeHost", Recording)
    out = tmp_path / ("board" if board else "nodes")
    with contextlib.redirect_stdout(io.StringIO()):
        assert inproc.run_inproc(load(name, FAST + sets), out, share_board=board) == 0
    monkeypatch.undo()
    return hosts[0].nodes, json.loads((out / "summary.json").read_text())


def _state(node) -> dict:
    """What a node's share path leaves behind: its peers in their order, its sequence and
    delay bookkeeping, its links' statistics and generators, its refusals."""
    stats = node.stats()
    inj = node.injector.stats["share"]
    delays = inj.delays
    return {
        "peers": [(p.id, p.seq, p.stamp_s, p.p.tolist(), p.v.tolist(), p.u.tolist(), p.u_stamp_s,
                   None if p.pvu is None else p.pvu.tolist()) for p in node.peers.values()],
        "raw": dict(node.raw_share_seq), "last": dict(node.share_seq.last), "counts": dict(node.share_seq.counts),
        "tally": (node.delays_ms["share"].count, node.delays_ms["share"].total, node.delays_ms["share"].max),
        "injector": inj.as_dict(), "zero_delays": inj.zero_delays,
        "delays": (delays.count, delays.total, delays.min, delays.max, delays.mean, delays.std),
        "generators": {j: _generator_state(node, j, link) for (channel, j), link in node.injector._links.items()
                       if channel == "share"},
        "links": stats.links, "rejects": node.rejects.as_dict(),
    }


def _generator_state(node, sender: int, link) -> dict:
    """A link's generator state after the draws its messages took: the board's block-drawing
    links draw ahead (agents/share_fates.py), so a fresh generator is advanced by as many."""
    fates = node.board._fates.get(node.id) if node.board is not None else None
    if fates is not None and fates.kind[sender] in (BERNOULLI, BURSTS) and sender in fates.links:
        rng = np.random.default_rng(link.seed)
        rng.random(node.board.draws_taken(node.id, sender))
        return rng.bit_generator.state["state"]
    return link.rng.bit_generator.state["state"]


@pytest.mark.parametrize("name,sets", [
    ("swap_circle", ["duration_s=4", "network.delay=0.1", "network.loss=0.2"]),
    ("case_study", ["duration_s=4", "network.delay=0.05", "network.jitter=0.03", "network.jitter_distribution=normal",
                    "network.reorder=0.2", "network.loss_model=gilbert_elliott", "network.ge_p=0.1",
                    "network.ge_r=0.3"]),
    ("leader_failure", ["duration_s=4", "network.loss=0.1"]),  # robot 0 killed at 2.5 s: it leaves the board
    # the stress suite's bursts, with and without a delay: uniforms drawn in blocks (agents/share_fates.py)
    ("swap_circle", ["duration_s=4", "network.loss_model=gilbert_elliott", "network.ge_p=0.05", "network.ge_r=0.2",
                     "network.ge_1_h=1.0", "network.ge_1_k=0.0"]),
    ("stress/swap12", ["duration_s=3", "network.delay=0.1", "network.loss_model=gilbert_elliott", "network.ge_p=0.05",
                       "network.ge_r=0.2", "network.ge_1_h=1.0", "network.ge_1_k=0.0"]),
    # some links clean and some not into the same receivers: a batch through the clean fast path
    # for some and link by link for others
    ("swap_circle", ["duration_s=3", "network.links=[{src=1, delay=0.05, loss=0.3}, {src=3, dst=0, jitter=0.02}]"]),
    ("swap_circle", ["duration_s=2", "control.core=compiled", "control.barrier=backup", "control.margin=auto",
                     "estimator=split_predict"]),
])
def test_the_board_leaves_every_node_as_its_own_subscription_does(tmp_path, monkeypatch, name, sets):
    with_board, summary_board = _run(tmp_path, name, sets, True, monkeypatch)
    alone, summary_alone = _run(tmp_path, name, sets, False, monkeypatch)
    assert with_board[0].board is not None and alone[0].board is None
    assert summary_board["trajectory_sha256"] == summary_alone["trajectory_sha256"]
    assert summary_board["network"] == summary_alone["network"]
    for a, b in zip(with_board, alone):
        state_a, state_b = _state(a), _state(b)
        assert state_a.keys() == state_b.keys()
        for key in state_a:
            assert state_a[key] == state_b[key], (a.id, key)
    assert any(node.peers for node in with_board) and sum(n.injector.stats["share"].received for n in alone) > 0


def test_the_board_serves_only_runs_it_reproduces():
    served = lambda *sets: ShareBoard.serves(load("swap_circle", ["time.mode=lockstep", *sets]))  # noqa: E731
    assert served("network.delay=0.1", "network.loss=0.3")
    assert served("network.jitter=0.02", "network.reorder=0.1", "network.loss_model=gilbert_elliott")
    assert not served("network.duplicate=0.1")  # a copy draws of its own
    assert not served("network.corrupt=0.1")  # a flipped byte is decoded again
    assert not served("network.partitions=[{start_s=1.0, end_s=2.0, groups=[[0], [1, 2]]}]")
    assert not served("network.neighbour_states=sensed")
    assert not served("network.share_scope=cells")
    assert not ShareBoard.serves(load("swap_circle", ["time.mode=realtime"]))
    # faults on other channels only leave the share links alone
    assert served("network.channels=[\"act\"]", "network.corrupt=0.1")


def test_a_shared_peer_state_is_one_object_for_every_receiver(tmp_path, monkeypatch):
    nodes, _ = _run(tmp_path, "swap_circle", ["duration_s=1"], True, monkeypatch)
    of_robot_1 = [node.peers[1] for node in nodes if node.id != 1]
    assert all(p is of_robot_1[0] for p in of_robot_1) and not of_robot_1[0].p.flags.writeable
    assert np.array_equal(of_robot_1[0].pvu, np.concatenate([of_robot_1[0].p, of_robot_1[0].v, of_robot_1[0].u]))
