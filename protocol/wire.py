"""The typed wire forms of the three messages every robot handles every control step (share,
sensing, actuation), for msgspec: the same msgpack maps as protocol/messages.py writes, field
for field and in the same order, so msgspec reads them in one typed pass (~1-6 us, against
~12-90 us for msgpack's generic unpacking and the reference checks written in Python).

This module holds types only; protocol/messages.py decides what a decoded form may be (ranges,
lengths, finiteness, the key's id) and when the reference decoder must look at the bytes
instead. A form here is a fast way to *accept* an honest message: whatever msgspec refuses, or
the checks after it do not like, goes to the reference decoder, which names the reason.

The rule that makes the two decoders agree: the typed path accepts a message only if msgspec's
encoding of the decoded form is the received body, byte for byte (`canonical`). Honest senders
write exactly that (protocol/messages.encode). It closes the traps of typed decoding:
- A map may repeat a key. msgpack keeps the last value, as msgspec does, but the reference's
  map-length limit (32) refuses a long map of repeats that msgspec would take. A repeat makes
  the body longer than its re-encoding, so it goes to the reference.
- msgspec takes an integer where a float is expected (as the reference does: float(value)),
  a float32 for a float, a longer header than needed: each re-encodes differently, and goes to
  the reference, which accepts it with the same values.
- msgspec refuses a bool for an int or a float, as the reference does.
- Arrays and strings have no length limit here: messages.py bounds each as the reference does.
A share holds no nested map, so for it one byte suffices: its map header must be the fixmap of
exactly its nine fields (`SHARE_HEADER`), which leaves no room for a repeated key; integers,
float32 and the like give the reference's values.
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
    nbrs: list[SensedForm]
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
    nbrs: list[AssumedForm]
    leader: int
    cell: list[int]
    lease_s: float


FORMS: dict[str, type[msgspec.Struct]] = {"share": ShareForm, "sense": SenseForm, "act": ActForm}
DECODERS = {kind: msgspec.msgpack.Decoder(form) for kind, form in FORMS.items()}
# Encodes a message body (a dict in field order, or a form) to the same bytes as
# msgpack.packb(body, use_bin_type=True): floats as float64, integers and strings in their
# shortest form (tests/test_wire.py compares the two byte for byte).
ENCODER = msgspec.msgpack.Encoder()
DecodeError = msgspec.DecodeError
SHARE_HEADER = 0x80 | len(ShareForm.__struct_fields__)  # a fixmap of exactly the share's fields


def canonical(form: msgspec.Struct, body: bytes) -> bool:
    """Whether `body` is exactly the encoding of its decoded `form` (module docstring)."""
    return ENCODER.encode(form) == body
