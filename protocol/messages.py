"""Message schemas and the msgpack codec with validation.

Every message is a msgpack map with `schema` (the version, `SCHEMA_VERSION`) and `kind`,
followed by a 4-byte CRC-32 of the map (little endian): a flipped byte would otherwise often
leave a valid message with a wrong number in it. Decoding untrusted bytes checks, in order:
total size, the checksum, msgpack limits (strings, arrays,
maps, no bin/ext), the exact key set of the kind, each value's type, vector lengths
(the scenario's dimension), that every float is finite, and that the `id` inside matches
the key expression it arrived on. Anything else raises `Rejected` with a short reason;
the receiver counts it (`RejectCounter`) and drops it.

Schema 2 (2026-12-14) carries any robot model (models/): sensing adds `x`, the robot's state
beyond p and v (theta, and the dynamic unicycle's speed s; empty for a double integrator),
and an actuation's `u` has the sender's model's number of inputs (wheel speeds, [v, omega]).
Shares stay world-frame whatever the model: p, v, u are the sender's safety output, its
velocity and its acceleration (models/base.py), so receivers need no model of the sender
to use them, and the estimators stay model-agnostic. `Dims` says what lengths to expect.

Times are world time in seconds (the world's clock, carried by sensing messages), so ages
are meaningful across processes and hosts without synchronised wall clocks.
"""

from __future__ import annotations

import logging
import math
import typing
import zlib
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import msgpack
import numpy as np
import numpy.typing as npt

from hocbf_swarm.geometry.cells import MAX_CELL_INDEX
from hocbf_swarm.protocol import wire
from hocbf_swarm.protocol.keys import id_from_key

Array = npt.NDArray[np.float64]
# 3: actuation carries `leader` (formation topologies); 4: `cell`, sensing `dead`; 5: a stats
# report's rejects nested per channel and its senders as a list (both always within the codec's limits);
# 6: actuation carries `lease_s` (how long after its stamp it may be applied)
SCHEMA_VERSION = 6
DEFAULT_LEASE_S = 0.25  # world.command_timeout_s's default: what the world's rule implied before schema 6
MAX_LEASE_S = 60.0
MAX_MESSAGE_BYTES = 8192
MAX_NEIGHBOURS_IN_MESSAGE = 128
MAX_ROBOT_ID = 100_000
QP_STATUSES = ("solved", "infeasible", "failed", "backup", "braking")  # braking: the world is silent
log = logging.getLogger("protocol")


# Every reason a receiver can reject a message for (counted per `channel:reason`).
REJECT_REASONS = ("oversized", "checksum", "malformed", "bad_type", "schema_version", "wrong_kind", "bad_fields",
                  "out_of_range", "not_finite", "bad_length", "too_long", "bad_value", "id_mismatch",
                  "unknown_sender", "input_bound", "own_id", "seq_ahead", "step_ahead", "time_ahead",
                  "time_negative", "inconsistent_time", "unknown_robot", "too_old")
REJECT_CHANNELS = ("sense", "act", "share", "hello", "stats", "ctl")


class Rejected(ValueError):
    """A message that must not be applied; `reason` is a short, countable label."""

    def __init__(self, reason: str, detail: str = "") -> None:
        assert reason in REJECT_REASONS, reason  # a new reason is added to REJECT_REASONS
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason, self.detail = reason, detail


class Dims(NamedTuple):
    """Vector lengths a receiver expects: the scenario's dimension d, the sender's number of
    inputs (an actuation's u), the length of its state beyond p and v (sensing's x), and the
    most neighbours an actuation may list."""

    dim: int
    nu: int
    extra: int = 0
    # the most neighbours an actuation may list (the run's robots but one): an actuation's size
    # is bounded by it before anything is unpacked (`act_byte_limit`)
    peers: int = MAX_NEIGHBOURS_IN_MESSAGE

    @classmethod
    def of(cls, dims: int | Dims) -> Dims:
        return dims if isinstance(dims, Dims) else cls(dims, dims, 0)


def _no_extra() -> Array:
    return np.zeros(0)


class Sensed(NamedTuple):
    """A neighbour's true state, when the world senses neighbours for the robots. (A named
    tuple, as `Assumed`: a message holds one per neighbour, and a frozen dataclass costs ~1.6 us
    to build against ~0.3.)"""

    id: int
    p: Array
    v: Array


@dataclass(frozen=True)
class Sense:
    id: int
    step: int
    t: float
    p: Array
    v: Array
    nbrs: tuple[Sensed, ...] = ()  # neighbours' safety outputs y_j and velocities y_j'
    # lockstep: the robots whose shares of the previous step this robot is promised (they
    # answered it; with scoped shares only those it hears, geometry/cells.py)
    alive: tuple[int, ...] = ()
    dead: tuple[int, ...] = ()  # lockstep: the robots the world counts dead (it brakes them)
    x: Array = field(default_factory=_no_extra)  # the model's state beyond p and v (theta, s)


class Assumed(NamedTuple):
    """What a robot assumed of neighbour j, as its actuation reports it (agents/controller.py)."""

    id: int  # neighbour j
    u_hat: Array
    age_s: float


class Reports:
    """An actuation's neighbour reports, a column each: `ids` (k robots), `u_hat` (k, d), the
    input assumed of each, and `age_s` (k); on the wire the list of {id, u_hat, age_s} maps.
    As a sequence it is the k `Assumed` (made when asked for: the world reads the columns).
    Read-only by convention: a decoded message's arrays are not copied for each reader."""

    __slots__ = ("ids", "u_hat", "age_s")

    def __init__(self, ids: tuple[int, ...], u_hat: Array, age_s: tuple[float, ...]) -> None:
        self.ids, self.u_hat, self.age_s = ids, u_hat, age_s

    @classmethod
    def of(cls, nbrs: Reports | tuple | list) -> Reports:
        """`nbrs` as reports: the same object, or made from `Assumed`-like (id, u_hat, age_s) items."""
        if type(nbrs) is Reports:
            return nbrs
        if not nbrs:
            return EMPTY_REPORTS
        ids, rows, ages = zip(*nbrs)
        return cls(ids, np.array(rows, dtype=float).reshape(len(ids), -1), ages)

    def __len__(self) -> int:
        return len(self.ids)

    def __iter__(self):
        return map(Assumed._make, zip(self.ids, self.u_hat, self.age_s))

    def __getitem__(self, k: int) -> Assumed:
        return Assumed(self.ids[k], self.u_hat[k], self.age_s[k])

    def __eq__(self, other: object) -> bool:
        if isinstance(other, (tuple, list)):
            other = Reports.of(other) if other else EMPTY_REPORTS
        if not isinstance(other, Reports):
            return NotImplemented
        return (list(self.ids) == list(other.ids) and list(self.age_s) == list(other.age_s)
                and (not self.ids or bool(np.array_equal(self.u_hat, other.u_hat))))

    __hash__ = None  # type: ignore[assignment]  # arrays inside

    def __repr__(self) -> str:
        return f"Reports(ids={list(self.ids)}, u_hat={self.u_hat.tolist()}, age_s={list(self.age_s)})"


EMPTY_REPORTS = Reports((), np.zeros((0, 0)), ())


@dataclass(frozen=True)
class Actuation:
    id: int
    seq: int
    t: float
    u: Array
    status: str
    solve_us: float
    nbrs: Reports | tuple[Assumed, ...]  # decoded: Reports
    leader: int = -1  # the leader (or root) the robot follows now; -1: none (agents/topology.py)
    cell: tuple[int, ...] = ()  # scoped shares: the grid cell its share went under (geometry/cells.py)
    # s after `t` until which the world may apply it (then it brakes the robot); the world
    # honours at most the scenario's lease (Scenario.command_lease_s)
    lease_s: float = DEFAULT_LEASE_S


@dataclass(frozen=True)
class Share:
    id: int
    seq: int
    t: float  # world time at which p and v were sensed
    p: Array
    v: Array
    u: Array
    t_sent: float  # the sender's world-time estimate when it published


@dataclass(frozen=True)
class Stats:
    """A robot's link and controller statistics, sent to the world once at the end of a run."""

    id: int
    sent: dict[str, int]
    links: dict[str, dict[str, float]]
    control: dict[str, float]
    rejects: dict[str, float]  # what it rejected, per "channel:reason"
    rejects_from: dict[str, float]  # ... and per sender named by the key, "channel/<id>" (the largest)


@dataclass(frozen=True)
class Hello:
    id: int
    pid: int
    host: str


@dataclass(frozen=True)
class Stop:
    reason: str


@dataclass(frozen=True)
class Waiting:
    """Lockstep: the world is still at tick `step`, waiting for the live but slow `robots`
    (sent on the control key every time.deadline_s while it waits, so that the others do not
    take its silence for a vanished world)."""

    step: int
    robots: tuple[int, ...]


Message = Sense | Actuation | Share | Hello | Stop | Stats | Waiting
_KIND = {Sense: "sense", Actuation: "act", Share: "share", Hello: "hello", Stop: "stop", Stats: "stats",
         Waiting: "wait"}
STAT_CHANNELS = ("share", "sense", "act")
STAT_COUNTERS = ("received", "dropped_loss", "dropped_partition", "duplicated", "corrupted", "released",
                 "rejected", "stale", "duplicate", "gap_messages", "accepted", "delay_ms_sum",
                 "delay_ms_count", "delay_ms_max", "age_ms_sum", "held", "held_corrupted",
                 "out_of_scope", "handover_copies", "departures")
# What a robot's controller counted over the run (agents/node.py, RobotNode.stats).
CONTROL_COUNTERS = ("steps", "not_solved", "cap_exceeded_steps", "candidates_max", "rows_max", "detours",
                    "braking_steps", "resubscriptions", "reject_senders_omitted", "promised_share_timeouts",
                    "periods_missed", "acts_resent")
# A stats report lists at most this many senders of rejected messages (the largest counts); the
# rest are summed in control["reject_senders_omitted"]. Totals per channel:reason are complete.
MAX_REJECT_SENDERS = 64


def encode(msg: Message) -> bytes:
    """The msgpack bytes of a message (arrays as lists of floats): `encode_reference`'s bytes,
    written for a share, a sensing message or an actuation by their own body (`_BODIES`) and
    msgspec's encoder (protocol/wire.py), ~4x faster. A value the fast body cannot write as the
    reference would (a numpy integer id, a list for an array) goes to the reference."""
    body_of = _BODIES.get(type(msg))
    if body_of is not None:
        try:
            packed = wire.ENCODER.encode(body_of(msg))
        except (TypeError, AttributeError):
            return encode_reference(msg)
        return packed + zlib.crc32(packed).to_bytes(4, "little")
    return encode_reference(msg)


def encode_reference(msg: Message) -> bytes:
    """The reference encoder: every field through `_plain`, packed by msgpack."""
    body: dict[str, Any] = {"schema": SCHEMA_VERSION, "kind": _KIND[type(msg)]}
    for name, value in vars(msg).items():
        body[name] = _plain(value)
    if isinstance(msg, Stats):  # maps stay within max_map_len however many labels and senders
        nested: dict[str, dict[str, float]] = {}
        for label, count in msg.rejects.items():
            channel, _, reason = label.partition(":")
            nested.setdefault(channel, {})[reason] = count
        body["rejects"] = nested
        largest = sorted(msg.rejects_from.items(), key=lambda kv: -kv[1])[:MAX_REJECT_SENDERS]
        body["rejects_from"] = [[key, count] for key, count in largest]
    packed = msgpack.packb(body, use_bin_type=True)
    return packed + zlib.crc32(packed).to_bytes(4, "little")


def _plain(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return (value if value.dtype == np.float64 else value.astype(np.float64)).tolist()
    if type(value) is Reports:
        return [_plain_item(a) for a in value]
    if isinstance(value, tuple):
        if value and type(value[0]) is Assumed:  # an actuation's neighbours: one per robot in R
            return [{"id": int(a.id), "u_hat": _plain(a.u_hat), "age_s": float(a.age_s)} for a in value]
        if all(type(a) is int for a in value):  # a tick's alive and dead lists
            return list(value)
        return [_plain_item(a) for a in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    return value


def _floats(a: Array) -> list[float]:
    """An array as the reference writes it: a list of float64 (AttributeError if not an array)."""
    return (a if a.dtype == np.float64 else a.astype(np.float64)).tolist()


def _share_body(m: Share) -> dict[str, Any]:
    return {"schema": SCHEMA_VERSION, "kind": "share", "id": m.id, "seq": m.seq, "t": m.t, "p": _floats(m.p),
            "v": _floats(m.v), "u": _floats(m.u), "t_sent": m.t_sent}


def _sense_body(m: Sense) -> dict[str, Any]:
    return {"schema": SCHEMA_VERSION, "kind": "sense", "id": m.id, "step": m.step, "t": m.t, "p": _floats(m.p),
            "v": _floats(m.v), "nbrs": [{"id": int(n.id), "p": _floats(n.p), "v": _floats(n.v)} for n in m.nbrs],
            "alive": list(m.alive), "dead": list(m.dead), "x": _floats(m.x)}


def _act_body(m: Actuation) -> dict[str, Any]:
    return {"schema": SCHEMA_VERSION, "kind": "act", "id": m.id, "seq": m.seq, "t": m.t, "u": _floats(m.u),
            "status": m.status, "solve_us": m.solve_us,
            "nbrs": _reports_body(m.nbrs),
            "leader": m.leader, "cell": list(m.cell), "lease_s": m.lease_s}


def _reports_body(nbrs: Reports | tuple[Assumed, ...]) -> list[dict[str, Any]]:
    if type(nbrs) is not Reports:
        return [{"id": int(a.id), "u_hat": _floats(a.u_hat), "age_s": float(a.age_s)} for a in nbrs]
    if not nbrs.ids:
        return []
    # one tolist for every row; ids and ages as the reference writes them (int, float)
    return [{"id": int(j), "u_hat": row, "age_s": float(a)}
            for j, row, a in zip(nbrs.ids, _floats(nbrs.u_hat), nbrs.age_s)]


_BODIES: dict[type, Callable[[Any], dict[str, Any]]] = {Share: _share_body, Sense: _sense_body, Actuation: _act_body}


def _plain_item(item: Any) -> Any:
    if isinstance(item, Assumed):
        return {"id": int(item.id), "u_hat": _plain(item.u_hat), "age_s": float(item.age_s)}
    if isinstance(item, Sensed):
        return {"id": int(item.id), "p": _plain(item.p), "v": _plain(item.v)}
    return _plain(item)


# -- validation --------------------------------------------------------------------------

_EXPECTED: dict[tuple[str, ...], frozenset[str]] = {}

# msgpack gives exactly int, float, str, list, dict, bool and None; `type(x) is int` leaves
# bool out. The checks are written out (no helper per number) because every robot decodes a
# handful of these per control step.

def _int(value: Any, name: str, lo: int = 0, hi: int = 2**53) -> int:
    if type(value) is not int:
        raise Rejected("bad_type", f"{name} must be an integer")
    if not lo <= value <= hi:
        raise Rejected("out_of_range", f"{name}={value}")
    return value


def _float(value: Any, name: str) -> float:
    kind = type(value)
    if kind is float:
        if value - value != 0.0:  # nan or +-inf
            raise Rejected("not_finite", name)
        return value
    if kind is int:
        return float(value)
    raise Rejected("bad_type", f"{name} must be a number")


def _vec(value: Any, name: str, dim: int) -> Array:
    return np.array(_numbers(value, name, dim), dtype=float)


def _numbers(value: Any, name: str, dim: int) -> list:
    """`value` checked to be a list of `dim` finite numbers (as it came: make the array later)."""
    if type(value) is not list:
        raise Rejected("bad_type", f"{name} must be an array")
    if len(value) != dim:
        raise Rejected("bad_length", f"{name} has {len(value)} components, expected {dim}")
    for x in value:
        kind = type(x)
        if kind is float:
            if x - x != 0.0:
                raise Rejected("not_finite", name)
        elif kind is not int:
            raise Rejected("bad_type", f"{name} must be a number")
    return value


def _str(value: Any, name: str, max_len: int = 128) -> str:
    if not isinstance(value, str):
        raise Rejected("bad_type", f"{name} must be a string")
    if len(value) > max_len:
        raise Rejected("too_long", name)
    return value


def _fields(body: dict, names: tuple[str, ...]) -> None:
    expected = _EXPECTED.get(names)
    if expected is None:
        expected = _EXPECTED[names] = frozenset({"schema", "kind", *names})
    if body.keys() != expected:
        # Sorted by repr: the keys of a hostile map need not be of one type (str and bytes).
        missing = sorted(expected - set(body))
        extra = sorted(map(repr, set(body) - expected))
        raise Rejected("bad_fields", f"missing {missing} extra {extra}")


def _list(value: Any, name: str, max_len: int = MAX_NEIGHBOURS_IN_MESSAGE) -> list:
    if not isinstance(value, list) or len(value) > max_len:
        raise Rejected("bad_type", f"{name} must be an array of at most {max_len} items")
    return value


def _sensed(item: Any, dim: int) -> Sensed:
    if not isinstance(item, dict) or set(item) != {"id", "p", "v"}:
        raise Rejected("bad_fields", "nbrs items are {id, p, v}")
    return Sensed(_int(item["id"], "nbrs.id", hi=MAX_ROBOT_ID), _vec(item["p"], "nbrs.p", dim),
                  _vec(item["v"], "nbrs.v", dim))


def _sense(b: dict, dims: Dims) -> Sense:
    _fields(b, ("id", "step", "t", "p", "v", "nbrs", "alive", "dead", "x"))
    dim = dims.dim
    return Sense(_int(b["id"], "id", hi=MAX_ROBOT_ID), _int(b["step"], "step"),
                 _float(b["t"], "t"), _vec(b["p"], "p", dim), _vec(b["v"], "v", dim),
                 tuple(_sensed(x, dim) for x in _list(b["nbrs"], "nbrs")),
                 _ids(b["alive"], "alive"), _ids(b["dead"], "dead"),
                 _vec(b["x"], "x", dims.extra))


def _ids(value: Any, name: str) -> tuple[int, ...]:
    """A list of robot ids (a tick's alive or dead list), checked."""
    items = _list(value, name, MAX_ROBOT_ID + 1)
    if all(type(x) is int and 0 <= x <= MAX_ROBOT_ID for x in items):
        return tuple(items)
    return tuple(_int(x, name, hi=MAX_ROBOT_ID) for x in items)  # names the first bad one


_ASSUMED_KEYS = frozenset({"id", "u_hat", "age_s"})


def _assumed_all(items: list, dim: int) -> Reports:
    """An actuation's neighbour list, each item checked, as `Reports` (their u_hat one (k, dim)
    array)."""
    if all(type(item) is dict and item.keys() == _ASSUMED_KEYS for item in items):
        # the common case, checked a column at a time; anything odd is checked item by item
        # below, which names the first bad item as it always did
        ids = [item["id"] for item in items]
        rows = [item["u_hat"] for item in items]
        ages = [item["age_s"] for item in items]
        if (all(type(j) is int and 0 <= j <= MAX_ROBOT_ID for j in ids)
                and all(type(u) is list and len(u) == dim for u in rows)
                and all(type(x) is float or type(x) is int for u in rows for x in u)
                and all(type(a) is float or type(a) is int for a in ages)):
            u_hat = np.array(rows, dtype=float).reshape(len(rows), dim)
            times = np.array(ages, dtype=float)
            if np.isfinite(u_hat).all() and np.isfinite(times).all():
                return Reports(tuple(ids), u_hat, tuple(map(float, ages))) if ids else EMPTY_REPORTS
    return _assumed_each(items, dim)


def _assumed_each(items: list, dim: int) -> Reports:
    """`_assumed_all` item by item: the first bad item's reason."""
    checked = []
    for item in items:
        if not isinstance(item, dict) or item.keys() != _ASSUMED_KEYS:
            raise Rejected("bad_fields", "nbrs items are {id, u_hat, age_s}")
        checked.append((_int(item["id"], "nbrs.id", hi=MAX_ROBOT_ID), _numbers(item["u_hat"], "nbrs.u_hat", dim),
                        _float(item["age_s"], "nbrs.age_s")))
    if not checked:
        return EMPTY_REPORTS
    u_hat = np.array([u for _, u, _ in checked], dtype=float).reshape(len(checked), dim)
    return Reports(tuple(j for j, _, _ in checked), u_hat, tuple(age for _, _, age in checked))


def act_byte_limit(dims: Dims) -> int:
    """The largest actuation an honest robot sends: its fixed part (ACT_FIXED_BYTES, with the
    longest status, a 3-d cell and every number at its widest encoding) plus, per neighbour
    listed, {"id", "u_hat" (d floats), "age_s"}. Checked before unpacking: a flood of valid
    actuations listing 128 neighbours cost the world ~0.4 ms each to decode."""
    return ACT_FIXED_BYTES + 9 * dims.nu + dims.peers * (32 + 9 * dims.dim)


ACT_FIXED_BYTES = 256


def _act(b: dict, dims: Dims) -> Actuation:
    _fields(b, ("id", "seq", "t", "u", "status", "solve_us", "nbrs", "leader", "cell", "lease_s"))
    status = _str(b["status"], "status")
    if status not in QP_STATUSES:
        raise Rejected("bad_value", f"status={status!r}")
    nbrs = b["nbrs"]
    if not isinstance(nbrs, list):
        raise Rejected("bad_type", "nbrs must be a short array")
    if len(nbrs) > min(dims.peers, MAX_NEIGHBOURS_IN_MESSAGE):
        raise Rejected("too_long", f"{len(nbrs)} neighbours listed, at most {dims.peers} in this run")
    return Actuation(_int(b["id"], "id", hi=MAX_ROBOT_ID), _int(b["seq"], "seq"), _float(b["t"], "t"),
                     _vec(b["u"], "u", dims.nu), status, _float(b["solve_us"], "solve_us"),
                     _assumed_all(nbrs, dims.dim), _int(b["leader"], "leader", lo=-1, hi=MAX_ROBOT_ID),
                     _cell(b["cell"], dims.dim), _lease(b["lease_s"]))


def _lease(value: Any) -> float:
    lease = _float(value, "lease_s")
    if not 0.0 < lease <= MAX_LEASE_S:
        raise Rejected("out_of_range", f"lease_s={lease!r}")
    return lease


def _cell(value: Any, dim: int) -> tuple[int, ...]:
    """An actuation's share cell: empty (shares not scoped) or `dim` bounded integers."""
    items = _list(value, "cell", 3)
    if items and len(items) != dim:
        raise Rejected("bad_length", f"cell has {len(items)} of {dim} indices")
    return tuple(_int(x, "cell", lo=-MAX_CELL_INDEX, hi=MAX_CELL_INDEX) for x in items)


def _share(b: dict, dims: Dims) -> Share:
    dim = dims.dim
    _fields(b, ("id", "seq", "t", "p", "v", "u", "t_sent"))
    return Share(_int(b["id"], "id", hi=MAX_ROBOT_ID), _int(b["seq"], "seq"), _float(b["t"], "t"),
                 _vec(b["p"], "p", dim), _vec(b["v"], "v", dim), _vec(b["u"], "u", dim),
                 _float(b["t_sent"], "t_sent"))


def _counters(value: Any, allowed: tuple[str, ...] | frozenset[str], name: str) -> dict[str, float]:
    if not isinstance(value, dict) or len(value) > len(allowed):
        raise Rejected("bad_type", f"{name} must be a small map")
    out = {}
    for key, number in value.items():
        if key not in allowed:
            raise Rejected("bad_fields", f"{name}.{key}")
        out[key] = _float(number, f"{name}.{key}")
    return out


REJECT_LABELS = frozenset(f"{c}:{r}" for c in REJECT_CHANNELS for r in REJECT_REASONS)


def _stats(b: dict, dims: Dims) -> Stats:
    _fields(b, ("id", "sent", "links", "control", "rejects", "rejects_from"))
    links = b["links"]
    if not isinstance(links, dict) or not set(links) <= set(STAT_CHANNELS):
        raise Rejected("bad_fields", "links must map channels to counters")
    rejects = b["rejects"]
    if not isinstance(rejects, dict) or not set(rejects) <= set(REJECT_CHANNELS):
        raise Rejected("bad_fields", "rejects must map channels to reasons")
    flat = {f"{c}:{r}": n for c in rejects for r, n in _counters(rejects[c], REJECT_REASONS, f"rejects.{c}").items()}
    return Stats(_int(b["id"], "id", hi=MAX_ROBOT_ID),
                 {k: int(v) for k, v in _counters(b["sent"], STAT_CHANNELS, "sent").items()},
                 {c: _counters(links[c], STAT_COUNTERS, f"links.{c}") for c in links},
                 _counters(b["control"], CONTROL_COUNTERS, "control"), flat, _senders(b["rejects_from"]))


def _senders(value: Any) -> dict[str, float]:
    """A stats report's `rejects_from`: [["channel/<id>", count], ...], at most MAX_REJECT_SENDERS."""
    if not isinstance(value, list) or len(value) > MAX_REJECT_SENDERS:
        raise Rejected("bad_type", "rejects_from must be a short array")
    out = {}
    for pair in value:
        if not isinstance(pair, list) or len(pair) != 2:
            raise Rejected("bad_type", "rejects_from holds [sender, count] pairs")
        key, number = pair
        channel, _, rid = key.partition("/") if isinstance(key, str) else ("", "", "")
        if channel not in REJECT_CHANNELS or not (rid.isascii() and rid.isdigit()) or len(rid) > 6 or key in out:
            raise Rejected("bad_fields", f"rejects_from {key!r}")
        out[key] = _float(number, f"rejects_from {key}")
    return out


def _hello(b: dict, dims: Dims) -> Hello:
    _fields(b, ("id", "pid", "host"))
    return Hello(_int(b["id"], "id", hi=MAX_ROBOT_ID), _int(b["pid"], "pid", hi=2**31), _str(b["host"], "host"))


def _stop(b: dict, dims: Dims) -> Stop:
    _fields(b, ("reason",))
    return Stop(_str(b["reason"], "reason"))


def _wait(b: dict, dims: Dims) -> Waiting:
    _fields(b, ("step", "robots"))
    robots = tuple(_int(x, "robots", hi=MAX_ROBOT_ID) for x in _list(b["robots"], "robots", 1024))
    return Waiting(_int(b["step"], "step"), robots)


_DECODERS: dict[str, Callable[[dict, Dims], Message]] = {
    "sense": _sense, "act": _act, "share": _share, "hello": _hello, "stop": _stop, "stats": _stats,
    "wait": _wait,
}


def decode_control(data: bytes) -> Stop | Waiting:
    """A message on the control key: a stop, or (lockstep) the world's `Waiting`."""
    try:
        return typing.cast(Stop, decode(data, "stop", 0))
    except Rejected as err:
        if err.reason != "wrong_kind":
            raise
    return typing.cast(Waiting, decode(data, "wait", 0))


def check_input_bound(u: Array, u_max: float) -> None:
    """Reject an input beyond the scenario's ||u|| <= u_max: finite but absurd commands
    (1e308) would otherwise pass every type check."""
    norm = math.hypot(*u.tolist())  # no overflow for absurd inputs (1e308): finite and still rejected
    if not norm <= u_max * (1.0 + 1e-6):
        raise Rejected("input_bound", f"||u|| = {norm:.4g} > u_max = {u_max}")


def decode(data: bytes, kind: str, dim: int | Dims, key_id: int | None = None) -> Message:
    """Validate and decode untrusted bytes expected to be a message of `kind` (a share that
    reaches several robots of one process is decoded once for all: protocol/intake.py).

    `dim`: the scenario's dimension (a double integrator's message), or the `Dims` of the
    sender's model (an actuation) or of the receiver's (a sensing message). `key_id` is the
    robot id named by the key expression the bytes arrived on; the id inside the message must
    equal it. Raises `Rejected`.

    A share, a sensing message or an actuation is read first by its typed form (protocol/wire.py,
    `_typed`), which only accepts: what it does not accept, `decode_reference` reads, and names
    the reason if it rejects. Both accept the same messages and give the same values
    (tests/test_wire.py).
    """
    dims = Dims.of(dim)
    packed = _check_envelope(data, kind, dim)
    if kind in wire.DECODERS:
        msg = _typed(packed, kind, dims, key_id)
        if msg is not None:
            return msg
    return _decode_body(packed, kind, dims, key_id)


def decode_reference(data: bytes, kind: str, dim: int | Dims, key_id: int | None = None) -> Message:
    """`decode` by msgpack and the checks written out here alone: the reference decoder."""
    return _decode_body(_check_envelope(data, kind, dim), kind, Dims.of(dim), key_id)


def _check_envelope(data: bytes, kind: str, dim: int | Dims) -> bytes:
    """The total size (and an actuation's, by its run's `Dims`) and the checksum; returns the
    msgpack body the checksum covers."""
    if len(data) > MAX_MESSAGE_BYTES:
        raise Rejected("oversized", f"{len(data)} bytes > {MAX_MESSAGE_BYTES}")
    if kind == "act" and not isinstance(dim, int) and len(data) > act_byte_limit(dim):
        raise Rejected("oversized", f"{len(data)} bytes > {act_byte_limit(dim)} for an actuation in this run")
    packed = data[:-4]
    if len(data) < 5 or zlib.crc32(packed) != int.from_bytes(data[-4:], "little"):
        raise Rejected("checksum", f"{len(data)} bytes")
    return packed


def _decode_body(packed: bytes, kind: str, dims: Dims, key_id: int | None) -> Message:
    """The reference's read of a checked envelope's msgpack body (`decode`)."""
    try:
        body = msgpack.unpackb(
            packed, raw=False, strict_map_key=True, use_list=True,
            max_str_len=256, max_bin_len=0, max_ext_len=0, max_array_len=MAX_ARRAY_LEN, max_map_len=32,
        )
    except Exception as exc:  # msgpack raises several unrelated types for malformed input
        raise Rejected("malformed", type(exc).__name__) from None
    if not isinstance(body, dict):
        raise Rejected("bad_type", "message must be a map")
    schema = body.get("schema")
    if type(schema) is not int or schema != SCHEMA_VERSION:  # True and 1.0 equal 1, and are not it
        raise Rejected("schema_version", f"schema={schema!r}, expected {SCHEMA_VERSION}")
    if body.get("kind") != kind:
        raise Rejected("wrong_kind", f"kind={body.get('kind')!r}, expected {kind!r}")
    try:
        msg = _DECODERS[kind](body, dims)
    except Rejected:
        raise
    except (TypeError, ValueError, KeyError, AttributeError, OverflowError) as exc:
        # Defence in depth: the decoders check structure before use, and the fuzzer
        # (tests/test_codec_fuzz.py) finds no input that gets here; should one, it is
        # malformed input, to be counted and dropped, not a crash of the receiver.
        raise Rejected("malformed", f"{type(exc).__name__} in the {kind} decoder") from None
    if key_id is not None and getattr(msg, "id", key_id) != key_id:
        raise Rejected("id_mismatch", f"id {getattr(msg, 'id', None)} arrived on the key of robot {key_id}")
    return msg


# -- the typed path (protocol/wire.py): it accepts or passes to the reference, never rejects --

MAX_ARRAY_LEN = 1024  # the reference's msgpack limit on any array


def _typed(body: bytes, kind: str, dims: Dims, key_id: int | None) -> Message | None:
    """The message in a checked envelope's msgpack `body`, if its typed form (protocol/wire.py)
    and the reference's value checks accept it; else None. Every check here is one the
    reference makes (or its msgpack limits): a message only this path would accept cannot
    exist, one only the reference accepts merely costs the slower read."""
    try:
        form: Any = wire.DECODERS[kind].decode(body)
    except wire.DecodeError:  # a ValidationError too
        return None
    if not (body[0] == wire.SHARE_HEADER if kind == "share" else wire.canonical(form, body)):
        return None  # a repeated key, or (nested) a map the reference's limits refuse (wire.py)
    if form.schema != SCHEMA_VERSION or form.kind != kind or not 0 <= form.id <= MAX_ROBOT_ID:
        return None
    if key_id is not None and form.id != key_id:
        return None
    return _TYPED[kind](form, dims)


def _finite(*numbers: float) -> bool:
    """Whether every number is finite: if their sum is (an inf or a nan never sums to a finite
    number), else one by one (finite numbers near 1e308 may sum to inf)."""
    return math.isfinite(sum(numbers)) or all(map(math.isfinite, numbers))


def _typed_share(f: wire.ShareForm, dims: Dims) -> Share | None:
    dim = dims.dim
    if not (0 <= f.seq <= 2**53 and len(f.p) == dim and len(f.v) == dim and len(f.u) == dim
            and _finite(f.t, f.t_sent, *f.p, *f.v, *f.u)):
        return None
    pvu = np.array(f.p + f.v + f.u, dtype=float)  # one array, three views: p, v, u
    return Share(f.id, f.seq, f.t, pvu[:dim], pvu[dim:2 * dim], pvu[2 * dim:], f.t_sent)


def _typed_ids(ids: list[int]) -> bool:
    """Robot ids (msgspec's ints) within the reference's limits: all of them are in range
    exactly when the smallest and the largest are (each sensing message lists every robot alive)."""
    return len(ids) <= MAX_ARRAY_LEN and (not ids or (min(ids) >= 0 and max(ids) <= MAX_ROBOT_ID))


def _typed_sense(f: wire.SenseForm, dims: Dims) -> Sense | None:
    dim = dims.dim
    if not (0 <= f.step <= 2**53 and len(f.p) == dim and len(f.v) == dim and len(f.x) == dims.extra
            and len(f.nbrs) <= MAX_NEIGHBOURS_IN_MESSAGE and _typed_ids(f.alive) and _typed_ids(f.dead)
            and _finite(f.t, *f.p, *f.v, *f.x)):
        return None
    nbrs = []
    for item in f.nbrs:
        if not (0 <= item.id <= MAX_ROBOT_ID and len(item.p) == dim and len(item.v) == dim
                and _finite(*item.p, *item.v)):
            return None
        nbrs.append(Sensed(item.id, np.array(item.p, dtype=float), np.array(item.v, dtype=float)))
    return Sense(f.id, f.step, f.t, np.array(f.p, dtype=float), np.array(f.v, dtype=float), tuple(nbrs),
                 tuple(f.alive), tuple(f.dead), np.array(f.x, dtype=float))


def _typed_act(f: wire.ActForm, dims: Dims) -> Actuation | None:
    dim = dims.dim
    cell = f.cell
    if not (0 <= f.seq <= 2**53 and len(f.u) == dims.nu and f.status in QP_STATUSES
            and len(f.nbrs) <= min(dims.peers, MAX_NEIGHBOURS_IN_MESSAGE) and -1 <= f.leader <= MAX_ROBOT_ID
            and (not cell or len(cell) == dim) and len(cell) <= 3
            and all(-MAX_CELL_INDEX <= c <= MAX_CELL_INDEX for c in cell)
            and 0.0 < f.lease_s <= MAX_LEASE_S and _finite(f.t, f.solve_us, *f.u)):
        return None
    items = f.nbrs
    nbrs = EMPTY_REPORTS
    if items:
        ids = tuple([a.id for a in items])
        if not (0 <= min(ids) and max(ids) <= MAX_ROBOT_ID and all([len(a.u_hat) == dim for a in items])):
            return None
        flat = [x for a in items for x in a.u_hat]
        ages = tuple([a.age_s for a in items])
        if not _finite(*flat, *ages):
            return None
        nbrs = Reports(ids, np.array(flat, dtype=float).reshape(len(ids), dim), ages)
    return Actuation(f.id, f.seq, f.t, np.array(f.u, dtype=float), f.status, f.solve_us, nbrs, f.leader,
                     tuple(cell), f.lease_s)


_TYPED: dict[str, Callable[[Any, Dims], Message | None]] = {"share": _typed_share, "sense": _typed_sense,
                                                             "act": _typed_act}


def decode_from_robot(key: str, data: bytes, kind: str, dim: int | Dims, n_robots: int,
                      dims_of: Callable[[int], Dims] | None = None) -> tuple[int, Message]:
    """Decode a message that arrived on a robot's key (`.../<kind>/<i>`): the key must name
    a robot of the run, and the message's id must match it; `dims_of(i)`, when given, is
    robot i's `Dims` (its model's input count). Raises `Rejected`."""
    rid = id_from_key(key)
    if rid is None or rid >= n_robots:
        raise Rejected("unknown_sender", key)
    return rid, decode(data, kind, dim if dims_of is None else dims_of(rid), rid)


class RejectCounter:
    """Counts rejected messages by channel and reason, and by the sender the key names
    (`channel/<id>`, when it names a robot of the run); logs the first few of each reason
    and nothing after, so a flood costs a counter increment per message."""

    def __init__(self, logger: logging.Logger = log, log_first: int = 5) -> None:
        self.counts: Counter[str] = Counter()
        self.by_sender: Counter[str] = Counter()
        self._logger = logger
        self._log_first = log_first

    def reject(self, channel: str, key: str, err: Rejected) -> None:
        label = f"{channel}:{err.reason}"
        self.counts[label] += 1
        sender = id_from_key(key)
        if sender is not None and sender <= MAX_ROBOT_ID:
            self.by_sender[f"{channel}/{sender}"] += 1
        if self.counts[label] <= self._log_first:
            self._logger.warning("rejected %s message on %s: %s", channel, key, err)

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def as_dict(self) -> dict[str, int]:
        return dict(sorted(self.counts.items()))

    def senders(self) -> dict[str, int]:
        return dict(sorted(self.by_sender.items()))

    def omitted_senders(self) -> int:
        """Rejections whose sender a stats report leaves out (beyond its MAX_REJECT_SENDERS largest)."""
        counts = sorted(self.by_sender.values(), reverse=True)
        return sum(counts[MAX_REJECT_SENDERS:])
