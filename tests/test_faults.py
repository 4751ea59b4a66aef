"""Fault injection: each fault measured, in the injector and on a real Zenoh wire."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from hocbf_swarm.protocol.faults import (
    WORLD,
    FaultInjector,
    Faults,
    LinkRule,
    NetworkModel,
    Partition,
    SequenceTracker,
    network_model,
)
from hocbf_swarm.protocol.messages import Rejected, Share, decode, encode
from hocbf_swarm.scenario import ScenarioError, load


def share(seq: int, t: float = 0.0) -> bytes:
    return encode(Share(1, seq, t, np.zeros(2), np.zeros(2), np.zeros(2), t))


def injector(faults: Faults, seed: int = 0, **model) -> FaultInjector:
    return FaultInjector(NetworkModel((LinkRule(faults, channels=("share",)),), seed=seed, **model), receiver=0)


def feed(inj: FaultInjector, n: int, period_s: float = 0.01) -> list[tuple[float, int]]:
    """Send n messages at a fixed period; return (release time, seq) of what comes out."""
    out = []
    for k in range(n):
        now = k * period_s
        inj.receive("share", 1, share(k + 1, now), now)
        out += [(now, decode(d, "share", 2, 1).seq) for _, _, d, _ in inj.release(now)]
    out += [(n * period_s + 10, decode(d, "share", 2, 1).seq) for _, _, d, _ in inj.release(n * period_s + 10)]
    return out


def test_bernoulli_loss_30_percent_is_measured_within_3_points():
    inj = injector(Faults(loss=0.3))
    got = feed(inj, 5000)
    assert abs(1 - len(got) / 5000 - 0.3) < 0.03
    assert inj.stats["share"].dropped_loss == 5000 - len(got)


def test_gilbert_elliott_loss_matches_its_stationary_rate_and_comes_in_bursts():
    f = Faults(loss_model="gilbert_elliott", ge_p=0.05, ge_r=0.25, ge_1_h=0.9, ge_1_k=0.01)
    inj = injector(f)
    got = {seq for _, seq in feed(inj, 20000)}
    lost = np.array([k + 1 not in got for k in range(20000)])
    assert abs(lost.mean() - f.expected_loss()) < 0.02
    # Bursty: P(lost | previous lost) far above the overall rate.
    assert lost[1:][lost[:-1]].mean() > 2 * lost.mean()


@pytest.mark.parametrize("dist", ["uniform", "normal", "pareto"])
def test_delay_mean_and_jitter_match(dist):
    inj = injector(Faults(delay_s=0.05, jitter_s=0.01, jitter_distribution=dist))
    for k in range(4000):
        inj.receive("share", 1, share(k + 1), 0.0)
    d = inj.stats["share"].delays  # streaming: count, mean, std, min, max
    assert d.count == 4000
    expected_mean = 0.05 + (0.01 if dist == "pareto" else 0.0)
    assert d.mean == pytest.approx(expected_mean, abs=0.001)
    expected_sd = {"uniform": 0.01 / np.sqrt(3), "normal": 0.01}.get(dist)
    if expected_sd:
        assert d.std == pytest.approx(expected_sd, rel=0.08)
    assert d.min >= 0
    released = inj.release(0.05 + 1e-9)  # nothing due much before the constant delay
    assert (dist == "pareto") or 0 < len(released) < 4000


def test_duplicates_are_delivered_and_then_discarded_by_sequence_numbers():
    inj = injector(Faults(duplicate=0.2))
    got = feed(inj, 3000)
    assert len(got) - 3000 == inj.stats["share"].duplicated
    assert abs(inj.stats["share"].duplicated / 3000 - 0.2) < 0.03
    tracker = SequenceTracker()
    accepted = [seq for _, seq in got if tracker.accept(1, seq)]
    assert accepted == list(range(1, 3001)) and tracker.counts["duplicate"] == inj.stats["share"].duplicated


def test_reordering_lets_messages_overtake_and_stale_ones_are_discarded():
    inj = injector(Faults(delay_s=0.05, reorder=0.25))
    got = [seq for _, seq in feed(inj, 2000)]
    assert sorted(got) == list(range(1, 2001))
    assert got != sorted(got)
    tracker = SequenceTracker()
    for seq in got:
        tracker.accept(1, seq)
    assert tracker.counts["stale"] > 100 and tracker.counts["accepted"] + tracker.counts["stale"] == 2000


def test_corrupted_messages_are_all_rejected_by_the_codec():
    inj = injector(Faults(corrupt=0.3))
    for k in range(2000):
        inj.receive("share", 1, share(k + 1), 0.0, meta="decoded")
    rejected = ok = 0
    for _, _, data, meta in inj.release(1.0):
        if meta is None:  # the injector corrupted this copy: decode it again
            with pytest.raises(Rejected):
                decode(data, "share", 2, 1)
            rejected += 1
        else:
            decode(data, "share", 2, 1)
            ok += 1
    assert rejected == inj.stats["share"].corrupted and abs(rejected / 2000 - 0.3) < 0.03


def test_a_partition_cuts_exactly_its_links_for_exactly_its_window():
    part = Partition(5.0, 8.0, ((0, 1), (2, 3, 4)), ("share",))
    model = NetworkModel(partitions=(part,))
    at = {r: FaultInjector(model, r) for r in range(5)}
    times = np.arange(0.0, 12.0, 0.02)
    for t in times:
        for sender in range(5):
            for receiver in range(5):
                if sender != receiver:
                    at[receiver].receive("share", sender, b"x", float(t))
    in_window = int(np.count_nonzero((times >= 5.0) & (times < 8.0)))
    # 0 and 1 each miss 3 senders, 2..4 each miss 2, for every instant of the window.
    assert [at[r].stats["share"].dropped_partition for r in range(5)] == [3 * in_window] * 2 + [2 * in_window] * 3
    assert not part.cuts("share", 0, 1, 6.0) and not part.cuts("sense", 0, 2, 6.0)
    assert part.cuts("share", 0, 2, 5.0) and not part.cuts("share", 0, 2, 8.0)


def test_faults_are_reproducible_per_seed_and_independent_per_link():
    def fate(seed: int, others: bool) -> list[int]:
        inj = injector(Faults(loss=0.5), seed=seed)
        for k in range(300):
            if others:  # traffic on another link must not change this link's fate
                inj.receive("share", 2, share(k + 1), 0.0)
            inj.receive("share", 1, share(k + 1), 0.0)
        return [decode(d, "share", 2, s).seq for _, s, d, _ in inj.release(1.0) if s == 1]

    assert fate(7, False) == fate(7, True)
    assert fate(7, False) != fate(8, False)


def test_link_overrides_and_channels_come_from_the_scenario():
    s = load(None, ["network.loss=10%", "network.links=[{src=0, dst=1, loss=0.5, delay=\"20ms\"}]",
                    "network.channels=[\"share\", \"act\"]"])
    m = network_model(s.network, s.seed)
    assert m.faults_for("share", 0, 1).loss == 0.5 and m.faults_for("share", 0, 1).delay_s == 0.02
    assert m.faults_for("share", 2, 1).loss == 0.1
    assert m.faults_for("act", 3, WORLD).loss == 0.1 and m.faults_for("sense", WORLD, 3).is_clean


@pytest.mark.parametrize("value,expected", [("50ms", 0.05), ("0.2s", 0.2), ("1500us", 0.0015), (0.03, 0.03)])
def test_durations_take_units(value, expected):
    assert load(None, [f"network.delay={json.dumps(value)}"]).network.delay == pytest.approx(expected)


@pytest.mark.parametrize("override,needle", [
    ("network.delay=fast", "network.delay: must be a duration"),
    ("network.loss=120%", "network.loss: must be a probability in [0, 1]"),
    ("network.loss_model=markov", "network.loss_model: must be bernoulli or gilbert_elliott"),
    ("network.channels=[\"radio\"]", "network.channels: channels must be among"),
    ("time.mode=warp", "time.mode: must be 'realtime' or 'lockstep'"),
    ("network.partitions=[{start_s=5, end_s=4, groups=[[0],[1]]}]", "network.partitions.0.end_s: must exceed"),
])
def test_bad_network_values_name_the_key(override, needle):
    with pytest.raises(ScenarioError) as err:
        load(None, [override])
    assert needle in str(err.value)


@pytest.mark.integration
def test_injected_loss_and_delay_measured_on_a_real_zenoh_wire():
    """Publisher and receiver in two Zenoh sessions over TCP loopback; the receiver injects."""
    import socket

    import zenoh

    from hocbf_swarm.protocol.session import open_session, zenoh_config

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    endpoint = f"tcp/127.0.0.1:{port}"
    inj = injector(Faults(delay_s=0.03, jitter_s=0.005, loss=0.3))
    n = 1500
    arrivals: list[tuple[float, int]] = []
    with open_session(zenoh_config("router", [], [endpoint])) as rx, \
            open_session(zenoh_config("client", [endpoint], [])) as tx:
        sub = rx.declare_subscriber("test/share/1", zenoh.handlers.RingChannel(4096))
        pub = tx.declare_publisher("test/share/1", congestion_control=zenoh.CongestionControl.BLOCK)
        time.sleep(0.3)
        t0 = time.monotonic()
        sent_at = {}
        for k in range(n):
            sent_at[k + 1] = time.monotonic() - t0
            pub.put(share(k + 1, sent_at[k + 1]))
            time.sleep(0.001)
            while (sample := sub.try_recv()) is not None:
                inj.receive("share", 1, sample.payload.to_bytes(), time.monotonic() - t0)
            for _, _, data, _ in inj.release(time.monotonic() - t0):
                arrivals.append((time.monotonic() - t0, decode(data, "share", 2, 1).seq))
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            while (sample := sub.try_recv()) is not None:
                inj.receive("share", 1, sample.payload.to_bytes(), time.monotonic() - t0)
            for _, _, data, _ in inj.release(time.monotonic() - t0):
                arrivals.append((time.monotonic() - t0, decode(data, "share", 2, 1).seq))
            time.sleep(0.002)
    assert inj.stats["share"].received == n  # the wire itself lost nothing
    assert abs(1 - len(arrivals) / n - 0.3) < 0.04
    delays = np.array([t - sent_at[seq] for t, seq in arrivals])
    assert 0.03 <= np.median(delays) < 0.045  # 30 ms injected, plus the wire and the polling


def test_strict_channels_are_released_only_after_the_instant_they_were_sent():
    # Lockstep: a share sent at tick t is not visible at t (it raced the receiver's own
    # computation), but the tick's own sensing is.
    inj = FaultInjector(NetworkModel((), seed=0), receiver=0)
    inj.receive("share", 1, share(1, 0.02), 0.02)
    inj.receive("sense", WORLD, b"tick", 0.02)
    assert [c for c, *_ in inj.release(0.02, strictly_before=("share",))] == ["sense"]
    assert inj.pending == 1
    assert [c for c, *_ in inj.release(0.04, strictly_before=("share",))] == ["share"]
    assert inj.pending == 0


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_events = st.lists(st.one_of(
    st.tuples(st.just("recv"), st.sampled_from(["share", "sense"]), st.integers(1, 4), st.integers(0, 40)),
    st.tuples(st.just("release"), st.booleans(), st.integers(0, 45))), max_size=60)


@settings(max_examples=200, deadline=None)
@given(_events)
def test_the_clean_links_list_and_the_heap_release_what_one_heap_would(events):
    """Clean links' messages skip the heap (FaultInjector._lane); what comes out, and in what
    order, is what a single heap by (due, arrival) gives: a reference model checks it, with
    robots 1 and 2 clean, 3 and 4 delayed 30 ms, and arrival times that sometimes run back."""
    delayed = Faults(delay_s=0.03)
    model = NetworkModel((LinkRule(delayed, src=3, channels=("share", "sense")),
                          LinkRule(delayed, src=4, channels=("share", "sense"))), seed=1)
    inj = FaultInjector(model, receiver=0)
    heap: list = []
    arrivals = 0
    for event in events:
        if event[0] == "recv":
            _, channel, sender, ms = event
            arrivals += 1
            due = ms * 1e-2 + (0.03 if sender >= 3 else 0.0)
            heap.append((due, arrivals, channel, sender))
            inj.receive(channel, sender, f"{arrivals}".encode(), ms * 1e-2)
        else:
            _, strict, ms = event
            now = ms * 1e-2
            strict_channels = ("share",) if strict else ()
            heap.sort()
            expected = [e for e in heap if e[0] <= now and not (e[2] in strict_channels and e[0] > now - 1e-9)]
            heap = [e for e in heap if e not in expected]
            got = inj.release(now, strictly_before=strict_channels, with_due=True)
            assert [(c, s, int(p)) for c, s, p, _, _ in got] == [(c, s, a) for _, a, c, s in expected]
            assert inj.pending == len(heap)
    assert inj.next_due() == (min(e[0] for e in heap) if heap else None)


def test_a_simple_links_shortcut_draws_and_releases_as_the_general_path():
    """Bernoulli loss with a fixed delay goes past `lost` and `delay`: the same fates, the same
    order of release, the same counts as the general path on the same link seeds."""
    from hocbf_swarm.protocol.faults import FaultInjector, Faults, LinkRule, NetworkModel

    model = NetworkModel((LinkRule(Faults(delay_s=0.03, loss=0.3), None, None, ("share",)),), (), seed=4)
    fast, general = FaultInjector(model, receiver=0), FaultInjector(model, receiver=0)
    out = {}
    for name, inj in (("fast", fast), ("general", general)):
        released = []
        for k in range(400):
            for sender in (1, 2, 3):
                if name == "general":
                    inj.link("share", sender).simple = False
                inj.receive("share", sender, bytes([k % 256, sender]), k * 0.01)
            released += inj.release(k * 0.01)
        out[name] = (released, inj.stats["share"].as_dict())
    assert fast.link("share", 1).simple
    assert out["fast"] == out["general"]
    assert 0.2 < out["fast"][1]["injected_loss"] < 0.4 and out["fast"][1]["released"] > 0
