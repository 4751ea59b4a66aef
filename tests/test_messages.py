"""The msgpack codec: round trips, and rejection of malformed or hostile messages."""

from __future__ import annotations

import zlib
from dataclasses import replace

import msgpack
import numpy as np
import pytest

from hocbf_swarm.protocol import keys
from hocbf_swarm.protocol.messages import (
    MAX_MESSAGE_BYTES,
    SCHEMA_VERSION,
    Actuation,
    Assumed,
    Dims,
    Hello,
    RejectCounter,
    Rejected,
    Reports,
    Sense,
    Sensed,
    Share,
    Stats,
    Stop,
    decode,
    encode,
    encode_reference,
)

SHARE = Share(3, 17, 1.25, np.array([1.0, 2.0]), np.array([0.1, -0.2]), np.array([0.5, 0.0]), 1.26)
ACT = Actuation(2, 5, 0.5, np.array([0.1, 0.2]), "solved", 42.0,
                (Assumed(1, np.array([0.3, 0.4]), 0.02), Assumed(4, np.array([0.0, -1.0]), 0.03)))


def framed(body_bytes: bytes) -> bytes:
    """msgpack bytes with the codec's CRC-32 trailer, to test what lies behind the checksum."""
    return body_bytes + zlib.crc32(body_bytes).to_bytes(4, "little")


def packed(obj, **kw) -> bytes:
    return framed(msgpack.packb(obj, **kw))


def raw(**fields):
    body = {"schema": SCHEMA_VERSION, "kind": "share", "id": 3, "seq": 17, "t": 1.25, "p": [1.0, 2.0],
            "v": [0.1, -0.2], "u": [0.5, 0.0], "t_sent": 1.26}
    body.update(fields)
    return packed({k: v for k, v in body.items() if v is not ...})


def assert_rejected(data, reason, kind="share", dim=2, key_id=3):
    with pytest.raises(Rejected) as err:
        decode(data, kind, dim, key_id)
    assert err.value.reason == reason


def test_share_round_trip():
    msg = decode(encode(SHARE), "share", 2, 3)
    assert (msg.id, msg.seq, msg.t) == (3, 17, 1.25)
    np.testing.assert_array_equal(msg.p, SHARE.p)
    np.testing.assert_array_equal(msg.u, SHARE.u)


def test_actuation_round_trip_keeps_the_assumptions():
    msg = decode(encode(ACT), "act", 2, 2)
    assert msg.status == "solved" and msg.solve_us == 42.0
    assert [a.id for a in msg.nbrs] == [1, 4]
    np.testing.assert_array_equal(msg.nbrs[1].u_hat, [0.0, -1.0])


def test_an_actuations_reports_are_its_neighbour_list_a_column_each():
    """Decoded, an actuation's neighbours are `Reports` (ids, a (k, d) u_hat, ages); as a
    sequence they are the `Assumed` it was built from, and either form encodes to one set of bytes."""
    rng = np.random.default_rng(3)
    listed = tuple(Assumed(j, rng.normal(size=2), float(rng.uniform(0, 0.1))) for j in (0, 1, 4, 7))
    reports = Reports.of(listed)
    assert reports.ids == (0, 1, 4, 7) and reports.u_hat.shape == (4, 2)
    assert reports == listed and reports[2].id == 4
    for mine, theirs in zip(reports, listed, strict=True):
        assert type(mine) is Assumed and mine.id == theirs.id and mine.age_s == theirs.age_s
        assert mine.u_hat.tolist() == theirs.u_hat.tolist()
    act = replace(ACT, nbrs=listed)
    assert encode(replace(act, nbrs=reports)) == encode(act) == encode_reference(act)
    assert encode_reference(replace(act, nbrs=reports)) == encode(act)
    decoded = decode(encode(act), "act", Dims(2, 2, 0, 8), 2).nbrs
    assert type(decoded) is Reports and decoded == reports and decoded.u_hat.tolist() == reports.u_hat.tolist()
    assert Reports.of(()) == () and not Reports.of(()) and decode(encode(replace(ACT, nbrs=())), "act", 2, 2).nbrs == ()
    assert reports != listed[:3] and reports != Reports.of(listed[:3] + (Assumed(7, np.ones(2), listed[3].age_s),))


@pytest.mark.parametrize("msg,kind,key_id", [
    (Sense(1, 10, 0.02, np.array([1.0, 2.0, 3.0]), np.zeros(3),
           (Sensed(2, np.ones(3), np.zeros(3)),), (0, 1, 2)), "sense", 1),
    (Stats(2, {"share": 10, "act": 10}, {"share": {"received": 9.0, "dropped_loss": 3.0}},
           {"steps": 100.0, "cap_exceeded_steps": 4.0, "rows_max": 19.0}, {"share:checksum": 3.0},
           {"share/3": 3.0}), "stats", 2),
    (Hello(4, 1234, "host-a"), "hello", 4),
    (Stop("completed"), "stop", None),
])
def test_other_messages_round_trip(msg, kind, key_id):
    dim = 3 if kind == "sense" else 2
    back = decode(encode(msg), kind, dim, key_id)
    assert back.__class__ is msg.__class__
    assert encode(back) == encode(msg)


def test_truncated_messages_are_rejected():
    data = encode(SHARE)
    for cut in range(1, len(data)):
        with pytest.raises(Rejected):
            decode(data[:cut], "share", 2, 3)


def test_wrong_types_are_rejected():
    assert_rejected(raw(seq="17"), "bad_type")
    assert_rejected(raw(seq=True), "bad_type")
    assert_rejected(raw(p="1,2"), "bad_type")
    assert_rejected(raw(t=[1.0]), "bad_type")
    assert_rejected(packed([1, 2, 3]), "bad_type")


def test_non_finite_numbers_are_rejected():
    assert_rejected(raw(p=[float("nan"), 0.0]), "not_finite")
    assert_rejected(raw(u=[0.0, float("inf")]), "not_finite")
    assert_rejected(raw(t=float("-inf")), "not_finite")


def test_wrong_lengths_and_fields_are_rejected():
    assert_rejected(raw(p=[1.0, 2.0, 3.0]), "bad_length")
    assert_rejected(raw(extra=1), "bad_fields")
    assert_rejected(raw(u=...), "bad_fields")


def test_oversized_messages_are_rejected():
    assert_rejected(b"\x00" * (MAX_MESSAGE_BYTES + 1), "oversized")
    assert_rejected(msgpack.packb({"schema": SCHEMA_VERSION}), "checksum")  # no trailer
    assert_rejected(raw(p=[0.0] * 5000), "oversized")
    assert_rejected(raw(p=[0] * 1100), "malformed")  # small in bytes, beyond the array limit
    assert_rejected(packed({"schema": SCHEMA_VERSION, "kind": "share", "x" * 300: 1}), "malformed")


def test_an_id_that_does_not_match_its_key_is_rejected():
    assert_rejected(encode(SHARE), "id_mismatch", key_id=2)


def test_schema_version_and_kind_are_checked():
    assert_rejected(raw(schema=1), "schema_version")  # schema 1 had no model state in sensing
    assert_rejected(raw(schema=2), "schema_version")  # schema 2 had no leader in actuation
    assert_rejected(raw(schema=SCHEMA_VERSION + 1), "schema_version")
    assert_rejected(raw(kind="act"), "wrong_kind")
    assert_rejected(encode(SHARE), "wrong_kind", kind="act")


def test_binary_and_extension_types_are_rejected():
    assert_rejected(packed({"schema": SCHEMA_VERSION, "kind": "share", "p": b"\x00" * 8}, use_bin_type=True),
                    "malformed")
    assert_rejected(packed(msgpack.ExtType(1, b"abc")), "malformed")


def test_every_single_flipped_byte_is_caught(rng):
    data = encode(ACT)
    for k in range(len(data)):
        for _ in range(3):
            flipped = bytearray(data)
            flipped[k] ^= int(rng.integers(1, 256))
            with pytest.raises(Rejected):
                decode(bytes(flipped), "act", 2, 2)


def test_random_bytes_never_raise_anything_but_rejected(rng):
    base = encode(ACT)[:-4]  # mutate the body, then frame it: the parser sees every mutation
    for _ in range(3000):
        data = bytearray(base)
        for _ in range(int(rng.integers(1, 6))):
            data[int(rng.integers(0, len(data)))] = int(rng.integers(0, 256))
        try:
            msg = decode(framed(bytes(data)), "act", 2, 2)
        except Rejected:
            continue
        assert all(np.all(np.isfinite(x)) for x in (msg.u, msg.t, msg.solve_us))
    for _ in range(500):
        with pytest.raises(Rejected):
            decode(framed(rng.bytes(int(rng.integers(0, 64)))), "share", 2, 3)


def test_reject_counter_counts_by_channel_and_reason():
    counter = RejectCounter()
    for _ in range(7):
        counter.reject("share", "swarm/x/share/1", Rejected("not_finite"))
    counter.reject("act", "swarm/x/act/9", Rejected("unknown_sender"))
    assert counter.as_dict() == {"act:unknown_sender": 1, "share:not_finite": 7}
    assert counter.total == 8


def test_keys_are_scoped_by_run_and_carry_the_robot_id():
    assert keys.robot_key("run1", "share", 4) == "swarm/run1/share/4"
    assert keys.id_from_key("swarm/run1/share/4") == 4
    assert keys.id_from_key("swarm/run1/share/x") is None
    with pytest.raises(ValueError):
        keys.robot_key("bad/run", "share", 1)
    with pytest.raises(ValueError):
        keys.robot_key("run", "shares", 1)


def test_stats_reject_unknown_counters_and_channels():
    good = {"schema": SCHEMA_VERSION, "kind": "stats", "id": 1, "sent": {"share": 3},
            "links": {"share": {"received": 2}}, "control": {"steps": 10, "cap_exceeded_steps": 2},
            "rejects": {"share": {"seq_ahead": 1}}, "rejects_from": [["share/3", 1]]}
    msg = decode(packed(good), "stats", 2, 1)
    assert msg.links["share"]["received"] == 2.0 and msg.control["cap_exceeded_steps"] == 2.0
    assert msg.rejects == {"share:seq_ahead": 1.0} and msg.rejects_from == {"share/3": 1.0}
    for bad in ({"links": {"share": {"bogus": 1}}}, {"links": {"radio": {}}}, {"sent": {"share": "x"}},
                {"control": {"bogus": 1}}, {"control": {"steps": "x"}}, {"rejects": {"share": {"made_up": 1}}},
                {"rejects": {"radio": {"checksum": 1}}}, {"rejects": {"share:seq_ahead": 1}},
                {"rejects_from": [["share/x", 1]]}, {"rejects_from": [[b"", 1]]}, {"rejects_from": {"share/3": 1}},
                {"rejects_from": [["share/3", 1], ["share/3", 2]]}, {"rejects_from": [["share/3"]]}):
        with pytest.raises(Rejected):
            decode(packed({**good, **bad}), "stats", 2, 1)


def test_a_stats_report_with_every_reject_label_and_many_senders_fits_the_codec():
    """Once a flood made robots count more than 32 labels or senders, and every report was
    refused as stats:malformed (msgpack's map limit): the record lost ~400k rejections."""
    from hocbf_swarm.protocol.messages import (
        MAX_REJECT_SENDERS,
        REJECT_CHANNELS,
        REJECT_REASONS,
        RejectCounter,
        Stats,
    )

    assert len(REJECT_REASONS) < 32  # a channel's reasons are one map on the wire
    counter = RejectCounter()
    for c in REJECT_CHANNELS:
        for r in REJECT_REASONS:
            counter.reject(c, f"swarm/x/{c}/7", Rejected(r))
    for j in range(300):
        for _ in range(j + 1):
            counter.reject("share", f"swarm/x/share/{j}", Rejected("checksum"))
    report = Stats(1, {"share": 5}, {"share": {"received": 3.0}}, {"steps": 9.0,
                   "reject_senders_omitted": float(counter.omitted_senders())}, counter.as_dict(), counter.senders())
    data = encode(report)
    assert len(data) <= MAX_MESSAGE_BYTES
    back = decode(data, "stats", 2, 1)
    assert back.rejects == {k: float(v) for k, v in counter.as_dict().items()}  # every label, complete
    assert len(back.rejects_from) == MAX_REJECT_SENDERS
    assert back.rejects_from["share/299"] == 300 and "share/0" not in back.rejects_from  # the largest kept
    kept = sum(back.rejects_from.values())
    assert kept + back.control["reject_senders_omitted"] == sum(counter.senders().values())


def test_an_actuation_listing_more_neighbours_than_the_run_has_robots_is_refused_before_unpacking():
    from hocbf_swarm.protocol.messages import Assumed, Dims, act_byte_limit

    many = tuple(Assumed(j % 5, np.zeros(2), 0.0) for j in range(128))
    big = encode(replace_nbrs(ACT, many))
    with pytest.raises(Rejected, match="oversized"):  # a 5-robot run: the size alone says no
        decode(big, "act", Dims(2, 2, 0, 4), 2)
    assert len(big) > act_byte_limit(Dims(2, 2, 0, 4))
    with pytest.raises(Rejected, match="too_long"):  # within the size, still more than the run's robots
        decode(encode(replace_nbrs(ACT, many[:6])), "act", Dims(2, 2, 0, 4), 2)
    honest = replace_nbrs(ACT, tuple(Assumed(j, np.array([1e6, -1e6]), 1e6) for j in range(4)))
    assert len(encode(honest)) <= act_byte_limit(Dims(2, 2, 0, 4))  # widest numbers still fit
    assert len(decode(encode(honest), "act", Dims(2, 2, 0, 4), 2).nbrs) == 4


def replace_nbrs(msg, nbrs):
    from dataclasses import replace

    from hocbf_swarm.geometry.cells import MAX_CELL_INDEX

    return replace(msg, nbrs=nbrs, status="infeasible", cell=(-MAX_CELL_INDEX, MAX_CELL_INDEX), seq=2**40,
                   t=1e6 + 0.123456789, solve_us=123456.789, leader=99_999)


def test_an_actuation_carries_its_share_cell_and_a_bad_cell_is_rejected():
    """Scoped shares (geometry/cells.py): the world learns where a share went from `cell`."""
    from dataclasses import replace

    from hocbf_swarm.geometry.cells import MAX_CELL_INDEX

    msg = decode(encode(replace(ACT, cell=(3, -2))), "act", 2, 2)
    assert msg.cell == (3, -2)
    assert decode(encode(ACT), "act", 2, 2).cell == ()
    for cell, reason in [((1, 2, 3), "bad_length"), ((1,), "bad_length"), ((0, MAX_CELL_INDEX + 1), "out_of_range"),
                         ((0, 1.5), "bad_type"), ((True, 0), "bad_type")]:
        body = msgpack.unpackb(encode(ACT)[:-4])
        body["cell"] = list(cell)
        with pytest.raises(Rejected) as err:
            decode(packed(body), "act", 2, 2)
        assert err.value.reason == reason, cell


def test_an_actuation_carries_its_lease_and_a_lease_out_of_range_is_rejected():
    from dataclasses import replace

    assert decode(encode(replace(ACT, lease_s=0.08)), "act", 2, 2).lease_s == 0.08
    for lease, reason in [(0.0, "out_of_range"), (-0.1, "out_of_range"), (61.0, "out_of_range"), ("1", "bad_type"),
                          (float("inf"), "not_finite")]:
        body = msgpack.unpackb(encode(ACT)[:-4])
        body["lease_s"] = lease
        with pytest.raises(Rejected) as err:
            decode(packed(body), "act", 2, 2)
        assert err.value.reason == reason, lease
    body = msgpack.unpackb(encode(ACT)[:-4])
    del body["lease_s"]  # a schema-5 actuation, without one
    with pytest.raises(Rejected):
        decode(packed(body), "act", 2, 2)


def test_sensing_lists_the_dead_apart_from_the_promised():
    msg = Sense(1, 10, 0.02, np.zeros(2), np.zeros(2), (), (0, 4), (2, 3))
    back = decode(encode(msg), "sense", 2, 1)
    assert back.alive == (0, 4) and back.dead == (2, 3)
