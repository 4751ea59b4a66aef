"""The typed wire forms of the three messages every robot handles every control step (share,
sensing, actuation), for msgspec: the same msgpack maps as protocol/messages.py writes, field
for field and in the same order, so msgspec reads them in one typed pass (~1-6 us, against
~12-90 us for msgpack's generic unpacking and the reference checks written in Python).

This module holds types only; protocol/messages.py decides what a decoded form may be (ranges,
lengths, finiteness, the key's id) and when the reference decoder must look at the bytes
instead. A form here is a fast way to *accept* an honest message: whatever msgspec refuses, or
the checks after it do not like, goes to the reference decoder, which names the reason.

Three traps of typed decoding, closed here or in messages.py:
- A map may repeat a key. msgpack keeps the last value, as msgspec does, but the reference's
  map-length limit (32) would refuse a long map of repeats that msgspec takes. So the top-level
  map header must name exactly the form's field count (`HEADERS`: a fixmap byte), and nested
  items are kept raw (`msgspec.Raw`) and decoded only when theirs names exactly their fields.
  With every field required and no unknown field allowed, n entries naming n distinct fields
  leave no room for a repeat.
- msgspec takes an integer where a float is expected (as the reference does: float(value)),
  and refuses a bool for an int or a float (as the reference does).
- Arrays and strings have no length limit here: messages.py bounds each as the reference does.
"""

from __future__ import annotations

import msgspec


class ShareForm(msgspec.Struct, forbid_unknown_fields=True):
    schema: int
    kind: str
    id: int
    seq: int
    t: float
    p: list[float]
    v: list[float]
    u: list[float]
    t_sent: float


class SensedForm(msgspec.Struct, forbid_unknown_fields=True):
    id: int
    p: list[float]
    v: list[float]


class SenseForm(msgspec.Struct, forbid_unknown_fields=True):
    schema: int
    kind: str
    id: int
    step: int
    t: float
    p: list[float]
    v: list[float]
    nbrs: list[msgspec.Raw]
    alive: list[int]
    dead: list[int]
    x: list[float]


class AssumedForm(msgspec.Struct, forbid_unknown_fields=True):
    id: int
    u_hat: list[float]
    age_s: float


class ActForm(msgspec.Struct, forbid_unknown_fields=True):
    schema: int
    kind: str
    id: int
    seq: int
    t: float
    u: list[float]
    status: str
    solve_us: float
    nbrs: list[msgspec.Raw]
    leader: int
    cell: list[int]
    lease_s: float


def _fixmap(form: type[msgspec.Struct]) -> int:
    """The msgpack fixmap byte of a map with exactly the form's fields."""
    n = len(form.__struct_fields__)
    assert n <= 15, form  # a fixmap holds up to 15 entries
    return 0x80 | n


FORMS: dict[str, type[msgspec.Struct]] = {"share": ShareForm, "sense": SenseForm, "act": ActForm}
DECODERS = {kind: msgspec.msgpack.Decoder(form) for kind, form in FORMS.items()}
HEADERS = {kind: _fixmap(form) for kind, form in FORMS.items()}
SENSED = msgspec.msgpack.Decoder(SensedForm)
SENSED_HEADER = _fixmap(SensedForm)
ASSUMED = msgspec.msgpack.Decoder(AssumedForm)
ASSUMED_HEADER = _fixmap(AssumedForm)
# Encodes a message body (a dict in field order) to the same bytes as msgpack.packb(body,
# use_bin_type=True): floats as float64, integers and strings in their shortest form
# (tests/test_wire.py compares the two byte for byte).
ENCODER = msgspec.msgpack.Encoder()
DecodeError = msgspec.DecodeError
