"""`swarm router`: a standalone Zenoh router for a run, and with `--connect` a router mesh.

The world's embedded router serves a run on one host. For more, routers can be chained:
`swarm router --listen tcp/HOST_A:7447` on one host, `swarm router --listen tcp/HOST_B:7447
--connect tcp/HOST_A:7447` on another; the world connects as a client to one
(`swarm world --mode client --connect ...`), the robots to the router nearest them, and Zenoh
routes every key between them (tests/test_mesh_runs.py runs it across loopback addresses).
Lockstep gives the same trajectory as on one router.

Security: with `--credentials router-K.json --run-id ID --robots N --routers M` (written by
`swarm credentials DIR --robots N --routers M`) a router checks every password against the
run's dictionary and enforces the run's ACL for the sessions that connect to it; routers admit
each other by name where they connect (the listener authenticated them) and by Zenoh id where
they are connected to (usrpwd proves only the connecting side, so each router's id is fixed by
run and name, `security.router_zid`). Without --credentials the router is open
(`security.mode = "off"`).
"""

from __future__ import annotations

import time

import zenoh

from hocbf_swarm.protocol.session import open_session
from hocbf_swarm.protocol.stopping import StopFlag


def run_router(conf: zenoh.Config, poll_s: float = 0.5) -> int:
    """Serve until SIGINT or SIGTERM; prints `ROUTER <zid>` once it listens."""
    with StopFlag() as stop, open_session(conf, timeout_s=30.0) as session:
        print(f"ROUTER {session.info.zid()}", flush=True)
        while not stop.set:
            time.sleep(poll_s)
    return 0
