"""`swarm bench codec`: both codecs timed on the same messages, which encode to the same bytes."""

from __future__ import annotations

import subprocess
import sys

from hocbf_swarm.bench_codec import bench_codec, sample_messages
from hocbf_swarm.protocol.messages import decode, decode_reference, encode


def test_every_sample_decodes_alike_by_both_codecs_and_is_timed():
    for _, msg, kind, dims in sample_messages():
        data = encode(msg)
        assert repr(decode(data, kind, dims, msg.id)) == repr(decode_reference(data, kind, dims, msg.id))
    rows = bench_codec(iterations=20, repeats=1)
    assert [r["message"] for r in rows] == [m[0] for m in sample_messages()]
    for r in rows:
        assert r["bytes"] > 20 and all(r[k] > 0 for k in ("encode_us", "encode_reference_us", "decode_us",
                                                          "decode_reference_us"))


def test_the_command_prints_a_row_per_message():
    out = subprocess.run([sys.executable, "-m", "hocbf_swarm", "bench", "codec", "--iterations", "10"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "act, 60 neighbours" in out.stdout and out.stdout.count("\n") == len(sample_messages()) + 2
