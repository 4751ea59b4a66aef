"""The codec against hostile bytes: `decode` raises nothing but `Rejected`, for any input.

Property-based (Hypothesis): arbitrary bytes; structure-aware near-valid maps (every kind,
keys dropped, added, of the wrong type, values replaced by anything msgpack can carry: huge
ints, nan, deep nesting, mixed types); and mutations of real encoded messages re-sealed with
a valid checksum, so that they get past the CRC into the parser and the validators.
Bounded to seconds (`max_examples`); run longer with HYPOTHESIS_PROFILE=long.
"""

from __future__ import annotations

import zlib

import msgpack
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hocbf_swarm.protocol.keys import id_from_key
from hocbf_swarm.protocol.messages import (
    SCHEMA_VERSION,
    Actuation,
    Assumed,
    Hello,
    Rejected,
    Sense,
    Sensed,
    Share,
    Stats,
    Stop,
    decode,
    decode_from_robot,
    encode,
)

V = np.array([1.0, 2.0])
REAL = {
    "sense": Sense(0, 10, 0.1, V, V, (Sensed(1, V, V),), (0, 1)),
    "act": Actuation(0, 5, 0.1, V, "solved", 50.0, (Assumed(1, V, 0.02),)),
    "share": Share(0, 5, 0.1, V, V, V, 0.1),
    "hello": Hello(0, 123, "host"),
    "stop": Stop("completed"),
    "stats": Stats(0, {"share": 3}, {"share": {"received": 2.0}}, {"steps": 10.0}, {"share:checksum": 1.0},
                   {"share/1": 1.0}),
}
KINDS = list(REAL)


def seal(body: bytes) -> bytes:
    return body + zlib.crc32(body).to_bytes(4, "little")


def plain_body(kind: str) -> dict:
    return msgpack.unpackb(encode(REAL[kind])[:-4], raw=False)


scalars = st.one_of(
    st.none(), st.booleans(), st.integers(min_value=-2**64, max_value=2**64 - 1),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=300), st.binary(max_size=16),
)
values = st.recursive(scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=8), st.dictionaries(st.one_of(st.text(max_size=8), st.binary(max_size=2)), inner,
                                                 max_size=6)), max_leaves=40)
keys = st.one_of(st.sampled_from(["schema", "kind", "id", "seq", "t", "p", "v", "u", "nbrs", "alive", "step", "x",
                                  "leader", "status", "solve_us", "t_sent", "sent", "links", "control", "reason",
                                  "pid", "host"]), st.text(max_size=6), st.binary(max_size=2))


def accepts_or_rejects(data: bytes, kind: str, key_id: int | None = 0) -> None:
    try:
        msg = decode(data, kind, 2, key_id)
    except Rejected:
        return
    assert type(msg) is type(REAL[kind])


@given(st.binary(max_size=600), st.sampled_from(KINDS), st.booleans())
def test_arbitrary_bytes_are_rejected_or_decoded_never_a_crash(data, kind, sealed):
    accepts_or_rejects(seal(data) if sealed else data, kind)


@given(st.sampled_from(KINDS), st.sampled_from(KINDS), st.data())
def test_near_valid_maps_are_rejected_or_decoded_never_a_crash(kind, as_kind, data):
    body = plain_body(kind)
    for _ in range(data.draw(st.integers(0, 4))):
        action = data.draw(st.sampled_from(["drop", "add", "replace", "nest"]))
        if action == "drop" and body:
            body.pop(data.draw(st.sampled_from(sorted(body, key=repr))))
        elif action == "add":
            body[data.draw(keys)] = data.draw(values)
        elif action == "replace" and body:
            body[data.draw(st.sampled_from(sorted(body, key=repr)))] = data.draw(values)
        elif action == "nest" and body:
            key = data.draw(st.sampled_from(sorted(body, key=repr)))
            body[key] = [body[key]] * data.draw(st.integers(1, 3))
    try:
        packed = msgpack.packb(body, use_bin_type=True)
    except (OverflowError, ValueError, TypeError):
        return  # not representable in msgpack at all: nothing an attacker can send
    accepts_or_rejects(seal(packed), as_kind)


@given(st.sampled_from(KINDS), st.lists(st.tuples(st.integers(0, 400), st.integers(0, 255)), min_size=1, max_size=6),
       st.integers(0, 400))
def test_mutated_real_messages_resealed_are_rejected_or_decoded(kind, flips, cut):
    body = bytearray(encode(REAL[kind])[:-4])
    for pos, value in flips:
        body[pos % len(body)] = value
    accepts_or_rejects(seal(bytes(body[: max(1, len(body) - cut % 8)])), kind)


@given(st.text(max_size=40), st.binary(max_size=200))
def test_any_key_expression_with_any_bytes_is_rejected_or_decoded(key, data):
    try:
        rid, msg = decode_from_robot(key, seal(data), "share", 2, 16)
    except Rejected:
        return
    assert 0 <= rid < 16 and msg.id == rid


def test_the_mixed_key_type_message_that_crashed_receivers_is_rejected():
    body = {"schema": SCHEMA_VERSION, "kind": "share", b"": 1, "extra": 2}
    with pytest.raises(Rejected, match="bad_fields"):
        decode(seal(msgpack.packb(body, use_bin_type=True)), "share", 2, 0)


@pytest.mark.parametrize("schema", [True, float(SCHEMA_VERSION), str(SCHEMA_VERSION), SCHEMA_VERSION - 1,
                                    SCHEMA_VERSION + 1, None])
def test_the_schema_version_is_the_current_integer_exactly(schema):
    body = {**plain_body("stop"), "schema": schema}
    with pytest.raises(Rejected, match="schema_version"):
        decode(seal(msgpack.packb(body, use_bin_type=True)), "stop", 2)


@pytest.mark.parametrize("key,expected", [("swarm/r/share/3", 3), ("swarm/r/share/0", 0), ("swarm/r/share/03", None),
                                          ("swarm/r/share/\u0663", None), ("swarm/r/share/-1", None),
                                          ("swarm/r/share/1234567", None), ("swarm/r/share/", None)])
def test_only_canonical_ascii_ids_name_a_robot(key, expected):
    assert id_from_key(key) == expected


_item_values = st.one_of(st.integers(-2, 2**54), st.floats(allow_nan=True, allow_infinity=True), st.booleans(),
                         st.text(max_size=3), st.none())
_u_hat = st.one_of(st.lists(st.one_of(st.floats(-5, 5), st.integers(-3, 3)), min_size=2, max_size=2),
                   st.lists(_item_values, max_size=3), _item_values)
_items = st.one_of(st.fixed_dictionaries({"id": st.one_of(st.integers(0, 40), _item_values), "u_hat": _u_hat,
                                          "age_s": st.one_of(st.floats(0, 1), _item_values)}),
                   st.dictionaries(st.sampled_from(["id", "u_hat", "age_s", "x"]), _item_values, max_size=4),
                   _item_values)


@given(st.lists(_items, max_size=6))
def test_an_actuations_neighbours_checked_a_column_at_a_time_are_checked_as_one_by_one(items):
    """The column-wise fast path of _assumed_all says what the item-by-item check says: the same
    neighbours, or the same first reason."""
    from hocbf_swarm.protocol.messages import _assumed_all, _assumed_each

    def verdict(fn):
        try:
            return [(a.id, a.u_hat.tolist(), a.age_s) for a in fn(items, 2)]
        except Rejected as err:
            return err.reason
        except (OverflowError, ValueError, TypeError) as err:  # decode turns these into "malformed"
            return type(err).__name__

    assert verdict(_assumed_all) == verdict(_assumed_each)
