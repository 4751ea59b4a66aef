"""`swarm bench codec`: encode and decode times of the per-step messages, the reference codec
(msgpack and the checks written out in protocol/messages.py) against the default one (per-kind
bodies and msgspec's typed decoding, protocol/wire.py), in one sitting, pair by pair.

Messages as a run sends them: a share, a sensing message of a lockstep tick (the alive list of
20 robots), and actuations listing 0, 15 and 60 neighbours. Each figure is the median over
`repeats` of the mean over `iterations` calls, in microseconds per message; the ratio is the
default's time over the reference's.
"""

from __future__ import annotations

import statistics
import timeit
from functools import partial
from typing import Any

import numpy as np

from hocbf_swarm.protocol.messages import (
    Actuation,
    Assumed,
    Dims,
    Message,
    Sense,
    Share,
    decode,
    decode_reference,
    encode,
    encode_reference,
)


def sample_messages() -> list[tuple[str, Message, str, Any]]:
    """(label, message, kind, dims) of the messages the benchmark times."""
    rng = np.random.default_rng(0)

    def vec() -> np.ndarray:
        return rng.normal(size=2)

    out: list[tuple[str, Message, str, Any]] = [
        ("share", Share(3, 120, 2.4, vec(), vec(), vec(), 2.41), "share", 2),
        ("sense, 20 alive", Sense(3, 1200, 2.4, vec(), vec(), (), tuple(range(20)), ()), "sense", Dims(2, 2, 0, 19)),
    ]
    for k in (0, 15, 60):
        nbrs = tuple(Assumed(j + 4, vec(), 0.02 * (j % 3)) for j in range(k))
        act = Actuation(3, 120, 2.4, vec(), "solved", 35.0, nbrs, -1, (), 0.25)
        out.append((f"act, {k} neighbours", act, "act", Dims(2, 2, 0, max(k, 1) + 4)))
    return out


def _per_call_us(fn, iterations: int, repeats: int) -> float:
    return statistics.median(timeit.repeat(fn, number=iterations, repeat=repeats)) / iterations * 1e6


def bench_codec(iterations: int = 2000, repeats: int = 5) -> list[dict[str, Any]]:
    """One row per message: bytes, and µs per encode / decode by each codec."""
    rows = []
    for label, msg, kind, dims in sample_messages():
        data = encode(msg)
        assert data == encode_reference(msg)  # the same bytes, or the comparison means nothing
        calls = {"encode_reference_us": partial(encode_reference, msg), "encode_us": partial(encode, msg),
                 "decode_reference_us": partial(decode_reference, data, kind, dims, msg.id),
                 "decode_us": partial(decode, data, kind, dims, msg.id)}
        rows.append({"message": label, "bytes": len(data),
                     **{name: _per_call_us(fn, iterations, repeats) for name, fn in calls.items()}})
    return rows


def main_codec(iterations: int = 2000) -> int:
    rows = bench_codec(iterations)
    print(f"codec, us per message (median of 5 x {iterations} calls); ratio = default / reference")
    print(f"{'message':22s} {'bytes':>6s} {'encode ref':>11s} {'encode':>8s} {'ratio':>6s} "
          f"{'decode ref':>11s} {'decode':>8s} {'ratio':>6s}")
    for r in rows:
        print(f"{r['message']:22s} {r['bytes']:6d} {r['encode_reference_us']:11.1f} {r['encode_us']:8.1f} "
              f"{r['encode_us'] / r['encode_reference_us']:6.2f} {r['decode_reference_us']:11.1f} "
              f"{r['decode_us']:8.1f} {r['decode_us'] / r['decode_reference_us']:6.2f}")
    return 0
