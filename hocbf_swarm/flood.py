"""A junk flooder for `swarm bench flood`: one extra Zenoh session putting junk on a run's keys.

    python -m hocbf_swarm.flood --connect tcp/127.0.0.1:PORT --run-id ID --rate 20000 --seconds 15
                          [--credentials FILE] [--channels share,act,sense,ctl,hello] [--big 0.001]

Junk is random bytes of 16-200 bytes (a fraction `--big` of 1 MiB) on `<channel>/<k>` for
robots k = 0..4 and on `ctl`, round-robin, paced to `--rate` messages per second in bursts of
100. It prints one JSON line: whether a session was granted, how many messages it put and
the rate it achieved. With the run's security on and no `--credentials`, it gets no session.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np
import zenoh


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m hocbf_swarm.flood", description=__doc__.split("\n\n")[0])
    p.add_argument("--connect", required=True, help="the run's router endpoint, e.g. tcp/127.0.0.1:7447")
    p.add_argument("--run-id", required=True, help="the run whose keys to flood")
    p.add_argument("--rate", type=float, required=True, help="junk messages per second")
    p.add_argument("--seconds", type=float, default=15.0, help="how long to flood (default 15)")
    p.add_argument("--credentials", default=None, help="put in this identity's name (an insider)")
    p.add_argument("--channels", default="share,act,sense,ctl,hello", help="comma-separated channels to flood")
    p.add_argument("--robots", type=int, default=5, help="robots k = 0..N-1 whose keys get junk (default 5)")
    p.add_argument("--big", type=float, default=0.001, help="fraction of 1 MiB payloads")
    args = p.parse_args(argv)
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([args.connect]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    if args.credentials:
        from hocbf_swarm.protocol.security import apply_auth, read_credentials

        apply_auth(conf, read_credentials(args.credentials), args.run_id, args.robots, router=False)
    try:
        session = zenoh.open(conf)
    except zenoh.ZError as exc:
        print(json.dumps({"session": False, "error": str(exc)[:80], "sent": 0, "rate": 0.0}))
        return 0
    root = f"swarm/{args.run_id}"
    keys = [f"{root}/ctl" if c == "ctl" else f"{root}/{c}/{k}" for c in args.channels.split(",")
            for k in (range(1) if c == "ctl" else range(args.robots))]
    rng = np.random.default_rng(0)
    small = [rng.bytes(int(n)) for n in rng.integers(16, 200, 64)]
    big = rng.bytes(1 << 20)
    sent = 0
    start = time.monotonic()
    with session:
        while (now := time.monotonic()) - start < args.seconds:
            due = int(args.rate * (now - start)) - sent
            if due <= 0:
                time.sleep(0.001)
                continue
            for _ in range(min(due, 100)):
                payload = big if args.big > 0 and rng.random() < args.big else small[sent % len(small)]
                session.put(keys[sent % len(keys)], payload)
                sent += 1
    elapsed = time.monotonic() - start
    print(json.dumps({"session": True, "sent": sent, "rate": round(sent / elapsed, 1)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
