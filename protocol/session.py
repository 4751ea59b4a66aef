"""Zenoh session set-up with explicit endpoints, following zenoh's own examples' flags.

Defaults (docs/network.md): multicast scouting off; the world opens a session in
`router` mode listening on one TCP endpoint on loopback (the embedded router: no separate
zenohd is needed), and every robot opens a `client` session that connects to it. Passing
`--connect tcp/host:7447` to every process makes them use an external router instead.

Quality of service per channel, chosen on purpose:
- sense, act, share: latest-value streams. Congestion control DROP (a stale state is worth
  less than a fresh one, and a blocked publisher would stall a control loop), `express`
  (no batching delay), priority REAL_TIME for sensing and actuation, INTERACTIVE_HIGH for
  peer shares. In lockstep they BLOCK, are reliable and are batched instead (see `qos`).
- hello, ctl: rare and important. Congestion control BLOCK, priority DATA.
Subscribers use `RingChannel` handlers drained by the process loop (a `FifoChannel` that
fills up blocks Zenoh's own threads; seen here: it stalls the router for everyone), or a
callback into a deque (`inbox.Inbox`, blocking).
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import zenoh

# Zenoh drops, on receipt, any message that takes more than this to reassemble: the router
# (every robot's only link) never buffers or forwards a 1 MiB junk payload. The codec's own
# limit (protocol.messages.MAX_MESSAGE_BYTES) is half of it and checked first on what is left.
MAX_WIRE_BYTES = 16384


def inbox_capacity(n_robots: int) -> int:
    """Messages a ring-buffered subscription holds: a few per robot and step, so that its
    bytes are bounded by capacity x MAX_WIRE_BYTES (64 x 16 KiB = 1 MiB for a small swarm)."""
    return max(64, 4 * n_robots)


QOS: dict[str, dict[str, Any]] = {
    "sense": dict(congestion_control=zenoh.CongestionControl.DROP, express=True,
                  priority=zenoh.Priority.REAL_TIME),
    "act": dict(congestion_control=zenoh.CongestionControl.DROP, express=True,
                priority=zenoh.Priority.REAL_TIME),
    "share": dict(congestion_control=zenoh.CongestionControl.DROP, express=True,
                  priority=zenoh.Priority.INTERACTIVE_HIGH),
    "hello": dict(congestion_control=zenoh.CongestionControl.BLOCK, priority=zenoh.Priority.DATA),
    "ctl": dict(congestion_control=zenoh.CongestionControl.BLOCK, priority=zenoh.Priority.DATA),
}


def qos(channel: str, time_mode: str = "realtime", express: bool = True) -> dict[str, Any]:
    """Publisher options for a channel. In lockstep every message of sense, act and share
    counts (the world and the robots wait for them), so they BLOCK instead of DROP; faults
    are injected by the receivers, never by the transport. Lockstep also lets Zenoh batch
    them (not `express`): wall-clock latency is not part of the experiment there, CPU is,
    and the router's fan-out of shares batches (measured: 5 robots ~10 % faster)."""
    options = dict(QOS[channel])
    if not express and "express" in options:  # `network.express = false`: Zenoh batches them
        options["express"] = False
    if time_mode == "lockstep" and channel in ("sense", "act", "share"):
        options["congestion_control"] = zenoh.CongestionControl.BLOCK
        options["reliability"] = zenoh.Reliability.RELIABLE
        options["express"] = False
        # One priority, one queue: a robot's share of step k leaves before its actuation of
        # step k, so a world that has the actuation knows the share is on the wire (a process
        # fault killing the robot then never races its last share; world/process_faults.py).
        options["priority"] = zenoh.Priority.REAL_TIME
    return options


def add_zenoh_args(parser: argparse.ArgumentParser, default_mode: str) -> None:
    """The flags of zenoh's examples: --mode, --connect, --listen, --config, --cfg."""
    group = parser.add_argument_group("zenoh")
    group.add_argument("--mode", "-m", choices=["peer", "client", "router"], default=default_mode,
                       help=f"zenoh session mode (default: {default_mode})")
    group.add_argument("--connect", "-e", action="append", default=[], metavar="ENDPOINT",
                       help="endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)")
    group.add_argument("--listen", "-l", action="append", default=[], metavar="ENDPOINT",
                       help="endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable)")
    group.add_argument("--config", "-c", metavar="FILE", help="a zenoh JSON5 configuration file")
    group.add_argument("--cfg", action="append", default=[], metavar="KEY:VALUE",
                       help="a zenoh configuration key and JSON5 value, e.g. "
                            "'scouting/multicast/enabled:true' (repeatable)")


def zenoh_config(mode: str, connect: list[str], listen: list[str],
                 config_file: str | None = None, cfg: list[str] | None = None) -> zenoh.Config:
    """A zenoh.Config with explicit endpoints and multicast scouting off unless asked."""
    conf = zenoh.Config.from_file(config_file) if config_file else zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    if not config_file:
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("transport/link/rx/max_message_size", str(MAX_WIRE_BYTES))
        # No shared-memory transport (our messages are small): with it on, a router ran out of
        # SHM counters at 351 sessions ("No available SHM counters") and refused the rest.
        conf.insert_json5("transport/shared_memory/enabled", "false")
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(connect))
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(listen))
    for item in cfg or []:
        key, sep, value = item.partition(":")
        if not sep:
            raise ValueError(f"--cfg expects KEY:VALUE. Got: {item!r}")
        conf.insert_json5(key, value)
    return conf


def config_from_args(args: argparse.Namespace) -> zenoh.Config:
    return zenoh_config(args.mode, args.connect, args.listen, args.config, args.cfg)


def open_session(conf: zenoh.Config, timeout_s: float = 30.0) -> zenoh.Session:
    """Open a session, retrying while the router it connects to is not up yet."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return zenoh.open(conf)
        except zenoh.ZError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)  # a refused connection fails in ~3 ms: the retry costs little
