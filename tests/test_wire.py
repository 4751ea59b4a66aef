"""The typed codec (protocol/wire.py, `messages._typed`, `messages._BODIES`) against the reference:
the same bytes out of `encode` as `encode_reference`, and from `decode` the same verdict as
`decode_reference` for every input: both reject with the same reason, or both accept with the
same values. Honest messages (random values, odd-but-valid encodings: integers for floats,
float32, a longer map header) and hostile ones (near-valid maps, repeated keys, nested maps
beyond the reference's limits) alike."""

from __future__ import annotations

import zlib

import msgpack
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hocbf_swarm.protocol import wire
from hocbf_swarm.protocol.messages import (
    SCHEMA_VERSION,
    Actuation,
    Assumed,
    Dims,
    Rejected,
    Sense,
    Sensed,
    Share,
    _typed,
    decode,
    decode_reference,
    encode,
    encode_reference,
)

DIMS = {"share": 2, "sense": Dims(2, 2, 1, 8), "act": Dims(2, 2, 0, 8)}
finite = st.floats(allow_nan=False, allow_infinity=False)
vec2 = st.lists(finite, min_size=2, max_size=2).map(np.array)
ids = st.integers(0, 9)


def seal(body: bytes) -> bytes:
    return body + zlib.crc32(body).to_bytes(4, "little")


def plain(value):
    """A decoded message as nested lists, floats kept exactly (arrays compared by value and dtype)."""
    if isinstance(value, np.ndarray):
        assert value.dtype == np.float64
        return ("array", value.shape, value.tolist())
    if isinstance(value, tuple):  # a message's tuples, Assumed and Sensed (named tuples) included
        return (type(value).__name__, [plain(v) for v in value])
    if hasattr(value, "__dataclass_fields__"):
        return (type(value).__name__, {k: plain(v) for k, v in vars(value).items()})
    return (type(value).__name__, value)


def verdict(data: bytes, kind: str, key_id: int | None = 1):
    """What `decode` and `decode_reference` say of the bytes, each as ("ok", values) or the reason."""
    out = []
    for fn in (decode, decode_reference):
        try:
            out.append(("ok", plain(fn(data, kind, DIMS[kind], key_id))))
        except Rejected as err:
            out.append(("rejected", err.reason))
    return out


def assert_same(data: bytes, kind: str, key_id: int | None = 1):
    typed, reference = verdict(data, kind, key_id)
    assert typed == reference
    return typed


shares = st.builds(Share, ids, st.integers(0, 2**53), finite, vec2, vec2, vec2, finite)
senses = st.builds(Sense, ids, st.integers(0, 2**53), finite, vec2, vec2,
                   st.lists(st.builds(Sensed, ids, vec2, vec2), max_size=8).map(tuple),
                   st.lists(ids, max_size=10).map(tuple), st.lists(ids, max_size=3).map(tuple),
                   st.lists(finite, min_size=1, max_size=1).map(np.array))
acts = st.builds(Actuation, ids, st.integers(0, 2**53), finite, vec2,
                 st.sampled_from(["solved", "infeasible", "failed", "backup", "braking"]), finite,
                 st.lists(st.builds(Assumed, ids, vec2, finite), max_size=8).map(tuple), st.integers(-1, 9),
                 st.one_of(st.just(()), st.tuples(st.integers(-5, 5), st.integers(-5, 5))),
                 st.floats(1e-3, 60.0))
messages = st.one_of(shares, senses, acts)
KIND = {Share: "share", Sense: "sense", Actuation: "act"}


@given(messages)
def test_encode_writes_the_reference_bytes(msg):
    assert encode(msg) == encode_reference(msg)


@given(messages)
def test_an_honest_message_decodes_to_the_same_values_by_both_paths(msg):
    data = encode(msg)
    kind = KIND[type(msg)]
    assert assert_same(data, kind, msg.id)[0] == "ok"
    assert _typed(data[:-4], kind, Dims.of(DIMS[kind]), msg.id) is not None  # the typed path read it


def test_values_the_fast_bodies_cannot_write_go_to_the_reference():
    """A numpy integer id, an integer array, float32 and a list for an array: the same bytes."""
    msgs = [Share(np.int64(1), 3, 0.5, np.array([1, 2]), np.zeros(2, np.float32), [0.0, 1.0], np.float64(0.5)),
            Actuation(1, np.int32(3), 0.5, np.zeros(2), "solved", 1.0,
                      (Assumed(np.int64(2), np.array([1, 0]), np.float32(0.1)),)),
            Sense(1, 2, 0.5, np.zeros(2), np.zeros(2), (Sensed(np.int64(0), np.zeros(2), np.ones(2)),),
                  (np.int64(0),), (), np.zeros(1))]
    for msg in msgs:
        assert encode(msg) == encode_reference(msg)


def body_of(msg) -> dict:
    return msgpack.unpackb(encode(msg)[:-4], raw=False)


REAL = {"share": Share(1, 5, 0.1, np.array([1.0, 2.0]), np.zeros(2), np.ones(2), 0.1),
        "sense": Sense(1, 10, 0.1, np.ones(2), np.zeros(2), (Sensed(2, np.ones(2), np.zeros(2)),), (0, 2), (),
                       np.zeros(1)),
        "act": Actuation(1, 5, 0.1, np.ones(2), "solved", 50.0, (Assumed(2, np.ones(2), 0.02),), -1, (), 0.25)}
anything = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(-2**63, 2**64 - 1), st.floats(), st.text(max_size=20)),
    lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=6), inner, max_size=4)),
    max_leaves=12)


@pytest.mark.parametrize("kind", list(REAL))
@given(data=st.data())
def test_near_valid_maps_get_the_same_verdict_by_both_paths(kind, data):
    body = body_of(REAL[kind])
    field = data.draw(st.sampled_from(sorted(body)))
    action = data.draw(st.sampled_from(["replace", "drop", "add", "nested"]))
    if action == "replace":
        body[field] = data.draw(anything)
    elif action == "drop":
        del body[field]
    elif action == "add":
        body[data.draw(st.text(max_size=6))] = data.draw(anything)
    elif body.get("nbrs"):  # one field of a neighbour's item
        item = body["nbrs"][0]
        name = data.draw(st.sampled_from(sorted(item)))
        item[name] = data.draw(anything)
    assert_same(seal(msgpack.packb(body, use_bin_type=True)), kind)


def packed_map(entries: list[tuple[str, object]], header: int | None = None) -> bytes:
    """A msgpack map of `entries` in order (a key may repeat), with a map header of `header`
    entries written in its shortest form, or as map16 when header is None and the map is short."""
    packer = msgpack.Packer(use_bin_type=True)
    out = bytearray()
    n = len(entries)
    out += packer.pack_map_header(n) if header is None else b"\xde" + header.to_bytes(2, "big")
    for key, value in entries:
        out += packer.pack(key) + (value if isinstance(value, bytes) else packer.pack(value))
    return bytes(out)


def test_a_repeated_key_takes_the_last_value_by_both_paths():
    body = body_of(REAL["share"])
    entries = list(body.items()) + [("p", [9.0, 9.0])]
    data = seal(packed_map(entries))
    assert assert_same(data, "share")[0] == "ok"
    assert decode(data, "share", 2, 1).p.tolist() == [9.0, 9.0]


def test_a_map_beyond_the_references_limit_is_refused_by_both_paths_even_of_repeats():
    """The reference's msgpack refuses a map of more than 32 entries; msgspec alone would take
    40 repeats of "id" in a neighbour's item (last wins). The typed path accepts only bytes that
    are the encoding of what it decoded (wire.canonical), so both refuse it."""
    body = body_of(REAL["act"])
    item = list(body["nbrs"][0].items())
    nested = packed_map(item + [("id", 2)] * 40)
    entries = [(k, v) if k != "nbrs" else (k, b"\x91" + nested) for k, v in body.items()]
    assert assert_same(seal(packed_map(entries)), "act") == ("rejected", "malformed")
    top = list(body.items()) + [("seq", 5)] * 40
    assert assert_same(seal(packed_map(top)), "act") == ("rejected", "malformed")


def test_odd_but_valid_encodings_are_accepted_by_both_paths():
    """Integers for floats, a float32, a map16 header for nine entries: the reference takes them,
    the typed path takes them or passes them on, and the values agree."""
    body = body_of(REAL["share"])
    body.update(t=1, p=[1, 2])
    assert assert_same(seal(msgpack.packb(body)), "share")[0] == "ok"
    f32 = b"\xca" + np.float32(0.5).tobytes()[::-1]
    entries = [(k, v if k != "t" else f32) for k, v in body_of(REAL["share"]).items()]
    assert assert_same(seal(packed_map(entries)), "share")[0] == "ok"
    assert assert_same(seal(packed_map(list(body_of(REAL["share"]).items()), header=9)), "share")[0] == "ok"


def test_the_typed_forms_hold_exactly_the_reference_fields():
    """A field added to a message but not to its form (or the other way) would send every
    message to the slow path or, worse, drop a field: the forms and the dataclasses agree."""
    for kind, msg in REAL.items():
        assert list(wire.FORMS[kind].__struct_fields__) == ["schema", "kind", *vars(msg)]
    assert list(wire.SensedForm.__struct_fields__) == list(Sensed._fields)
    assert list(wire.AssumedForm.__struct_fields__) == list(Assumed._fields)
    assert body_of(REAL["share"])["schema"] == SCHEMA_VERSION
