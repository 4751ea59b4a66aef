"""`swarm bench scale`: how many robot processes stay healthy on this machine, realtime.

Each run is a layout of `swarm bench` (`ring`: the ring swap of `swarm bench lockstep`, every
robot meeting every other in the middle; `lattice`: pairs swapping on a grid, a crowd of
constant density) with every robot within R in the QP, in realtime at a control rate (or in
lockstep, `--mode lockstep`), with `launch.robots_per_process` = K and shares scoped or not
(`--share-scope`, network.share_scope). Deliveries = shares that reached a robot (used or
not) per robot-control-step. Healthy means: braked fraction of robot-time < 1 %, every
robot's commands received for >= 99 % of its control periods, no robot process exit other
than 0, 0 collisions, and the world's clock slipping <= 1 % of the duration (realtime; a
slipping world makes every rate look met). Printed per run: those
figures, the command age at the world (arrival minus stamp, p50/p99), commands dropped for
their age, CPU per robot-control-step (all processes' user + system time from the world's READY
to the end, over robots x steps: start-up excluded; the last 0.5 s sample before exit) and the
largest RSS of a robot process (sampled every 0.5 s).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from hocbf_swarm.bench import LAYOUTS, _children, _cpu_s, _rss_mb


def scale_once(n: int, rate_hz: float, per_process: int, duration_s: float, tmp: Path, layout: str = "ring",
               scope: str = "all", mode: str = "realtime", sets: list[str] = ()) -> dict:
    data = LAYOUTS[layout](n, duration_s)
    data["time"]["mode"] = mode
    data["control"]["rate_hz"] = rate_hz
    data["launch"] = {"robots_per_process": per_process}
    data["world"] = {"figures": False}
    data["network"] = {"share_scope": scope}
    path = tmp / f"scale_{layout}_{scope}_{n}_{per_process}_{rate_hz:g}.json"
    path.write_text(json.dumps(data))
    out = tmp / path.stem
    overrides = [arg for item in sets for arg in ("--set", item)]
    proc = subprocess.Popen([sys.executable, "-m", "hocbf_swarm", "run", str(path), "--out", str(out), "--quiet",
                             *overrides], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    cpu: dict[int, float] = {}
    at_ready: dict[int, float] | None = None  # CPU spent before the clock starts (imports, connecting)
    rss_robot = 0.0
    world_log = out / "logs" / "world.log"
    while proc.poll() is None:
        for pid in _children(proc.pid):
            cpu[pid] = max(cpu.get(pid, 0.0), _cpu_s(pid))
            cmdline = Path(f"/proc/{pid}/cmdline").read_bytes() if Path(f"/proc/{pid}/cmdline").exists() else b""
            if b"agent" in cmdline:
                rss_robot = max(rss_robot, _rss_mb(pid))
        if at_ready is None and world_log.exists() and "READY" in world_log.read_text():
            at_ready = dict(cpu)
        time.sleep(0.5)
    at_ready = at_ready or {}
    s = json.loads((out / "summary.json").read_text())
    steps = s["simulated_s"] * rate_hz
    received = min(s["commands_received"]) / max(steps, 1)
    exits = [p["exit_code"] for p in s["processes"] if p["role"] == "robot"]
    # The world's clock must keep time too: a slipping world makes every rate look met.
    slip = s["realtime"]["clock_slip_s"] if s.get("realtime") else 0.0
    healthy = (s["braked_fraction"] < 0.01 and received >= 0.99 and all(c == 0 for c in exits)
               and s["collisions"] == 0 and slip <= 0.01 * duration_s)
    age = s.get("command_age_s", {})
    share = s["network"]["share"]
    wire = share.get("received", 0) + share.get("out_of_scope", 0) + share.get("handover_copies", 0)
    cpu_s = sum(c - at_ready.get(pid, 0.0) for pid, c in cpu.items())
    return {"layout": layout, "scope": scope, "deliveries": wire / max(share.get("sent", 0), 1),
            "speed_x": s.get("speed_x"), "robots": n, "rate_hz": rate_hz, "per_process": per_process,
            "healthy": healthy,
            "braked_fraction": s["braked_fraction"], "received_min": received, "collisions": s["collisions"],
            "too_old": sum(s["commands_too_old"]), "age_p50_ms": 1e3 * (age.get("p50") or 0.0),
            "age_p99_ms": 1e3 * (age.get("p99") or 0.0), "slip_s": slip,
            "cpu_per_step_ms": 1e3 * cpu_s / max(n * steps, 1), "rss_robot_mb": rss_robot,
            "processes": len({p["pid"] for p in s["processes"]}),
            "verdict": (s.get("health") or {}).get("verdict", "-")}


def main_scale(robot_counts: list[int], rates: list[float], per_process: list[int], duration_s: float,
               layouts: list[str] = ("ring",), scopes: list[str] = ("all",), mode: str = "realtime",
               sets: list[str] = ()) -> int:
    print(f"{mode} runs{' with ' + ' '.join(sets) if sets else ''}; healthy = braked < 1 %, commands >= 99 %, "
          "exits 0, 0 collisions, clock slip <= 1 % of the duration")
    print(f"{'layout':>7} {'scope':>5} {'robots':>6} {'Hz':>4} {'K':>3} {'procs':>5} {'healthy':>7} {'braked':>7} "
          f"{'cmds min':>8} {'coll':>4} {'too old':>7} {'age p50':>8} {'age p99':>8} {'slip s':>6} {'CPU/step':>9} "
          f"{'deliv':>6} {'speed':>6} {'RSS/proc':>8} {'verdict':>8}")
    with tempfile.TemporaryDirectory() as tmp:
        for layout in layouts:
            for scope in scopes:
                for rate in rates:
                    for n in robot_counts:
                        for k in per_process:
                            r = scale_once(n, rate, min(k, n), duration_s, Path(tmp), layout, scope, mode, sets)
                            print(f"{layout:>7} {scope:>5} {r['robots']:6d} {r['rate_hz']:4g} {r['per_process']:3d} "
                                  f"{r['processes']:5d} {'yes' if r['healthy'] else 'NO':>7} "
                                  f"{100 * r['braked_fraction']:6.1f}% {100 * r['received_min']:7.0f}% "
                                  f"{r['collisions']:4d} {r['too_old']:7d} {r['age_p50_ms']:6.1f}ms "
                                  f"{r['age_p99_ms']:6.0f}ms {r['slip_s']:6.2f} {r['cpu_per_step_ms']:7.2f}ms "
                                  f"{r['deliveries']:6.1f} {r['speed_x'] or 0:5.2f}x {r['rss_robot_mb']:6.0f}MB "
                                  f"{r['verdict']:>8}",
                                  flush=True)
    print("K = robots per process; CPU/step = all processes' CPU per robot-control-step; deliv = shares "
          "delivered per robot-control-step; speed = simulated s per wall s; RSS/proc = largest robot process")
    return 0
