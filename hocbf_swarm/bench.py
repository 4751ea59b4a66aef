"""Benchmarks (timing, not tests).

`swarm bench qp`: time of one robot's QP (update + solve) on the issue's reference problem,
for each solver (`control.solver`: exact, osqp) in turn, in one sitting.

The problem: robot 0 with 5 neighbours within R, 2 box obstacles and 4 walls (11 HOCBF rows
plus the 16-gon input bound), in R^2. States follow a slowly moving trajectory, as in a
control loop, so warm starting does what it does in a run. Prints p50/p99 of the QP alone
and of the whole control step (rows + QP).

`swarm bench lockstep`: simulated seconds per wall-clock second of complete lockstep runs
(one world and N robot processes over Zenoh) of N robots swapping across a circle.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from hocbf_swarm.agents.controller import Controller
from hocbf_swarm.agents.estimators import PeerState
from hocbf_swarm.scenario import from_dict


def reference_scenario(solver: str = "exact"):
    return from_dict({
        "control": {"solver": solver},
        "name": "bench_qp",
        "workspace": {"lower": [0.0, 0.0], "upper": [10.0, 10.0]},
        "robots": {
            # Robot 0 at the centre, its five neighbours 1.2-1.6 m away, all within R.
            "start": [[5.0, 5.0], [3.6, 5.4], [6.4, 5.6], [5.2, 6.5], [4.0, 3.9], [6.1, 4.0]],
            # Only robot 0's goal matters (the others are its peers); goals must differ.
            "goal": [[9.0, 9.0], [9.0, 7.5], [7.5, 9.0], [1.0, 9.0], [9.0, 1.0], [1.0, 1.0]],
            "sensing_radius": 5.0,
        },
        "obstacles": [
            {"kind": "box", "lower": [2.0, 6.2], "upper": [3.5, 8.0]},
            {"kind": "box", "lower": [6.8, 2.0], "upper": [8.5, 3.2]},
        ],
    })


def bench_qp(iterations: int = 5000, seed: int = 0, idle_s: float = 0.0, solver: str = "exact") -> dict[str, float]:
    """`idle_s` > 0 sleeps that long before each step, as a lockstep robot does between ticks."""
    s = reference_scenario(solver)
    ctrl = Controller(s, 0)
    rng = np.random.default_rng(seed)
    start = np.asarray(s.robots.start, dtype=float)
    qp_times, step_times, statuses = [], [], {}
    for k in range(iterations):
        # Each robot circles its start point (radius 0.2 m, period 4 s: 0.31 m/s, 0.49 m/s^2),
        # sampled as a 50 Hz control loop would: consecutive problems are close, as warm
        # starting expects.
        omega = 2 * np.pi / 4.0
        phase = omega * k / 50.0 + np.arange(6)
        ring = np.stack([np.cos(phase), np.sin(phase)], axis=1)
        p = start + 0.2 * ring
        v = 0.2 * omega * np.stack([-np.sin(phase), np.cos(phase)], axis=1)
        u_peers = -0.2 * omega**2 * ring
        peers = [PeerState(j, k, 0.0, p[j], v[j], u_peers[j] + 0.05 * rng.standard_normal(2))
                 for j in range(1, 6)]
        if idle_s:
            time.sleep(idle_s)
        t0 = time.perf_counter()
        out = ctrl.step(np.concatenate([p[0], v[0]]), peers, 0.0)
        step_times.append(time.perf_counter() - t0)
        qp_times.append(out.solve_time_s)
        statuses[out.status.value] = statuses.get(out.status.value, 0) + 1
        assert len(out.neighbours) == 5
    qp = np.asarray(qp_times[100:]) * 1e6
    st = np.asarray(step_times[100:]) * 1e6
    return {"iterations": iterations, "rows": 11, "qp_p50_us": float(np.percentile(qp, 50)),
            "qp_p99_us": float(np.percentile(qp, 99)), "step_p50_us": float(np.percentile(st, 50)),
            "step_p99_us": float(np.percentile(st, 99)), **{f"status_{k}": v for k, v in statuses.items()}}


# The configurations the crowd bench times: the thesis's, and each other barrier with the
# margins derived and the estimator the docs recommend with it.
CROWD_CONFIGS = {
    "hocbf": {"control": {"barrier": "hocbf", "margin": 0.02}, "estimator": "last"},
    "braking": {"control": {"barrier": "braking", "margin": "auto"}, "estimator": "split_predict"},
    "backup": {"control": {"barrier": "backup", "margin": "auto"}, "estimator": "split_predict"},
}


def crowd_scenario(neighbours: int, barrier: str):
    """Robot 0 at the centre of a crowd: `neighbours` robots on rings 0.9-2.5 m away, all
    within R, plus 2 boxes and 4 walls, with the barrier's configuration (CROWD_CONFIGS)."""
    k = np.arange(neighbours)
    radius = 0.9 + 1.6 * (k % 3) / 2
    per_ring = -(-neighbours // 3)
    angle = 2 * np.pi * (k // 3) / per_ring + 0.5 * (k % 3)
    others = np.stack([5 + radius * np.cos(angle), 5 + radius * np.sin(angle)], axis=1)
    return from_dict({
        "name": f"bench_crowd_{neighbours}",
        "workspace": {"lower": [0.0, 0.0], "upper": [10.0, 10.0]},
        "robots": {"start": [[5.0, 5.0], *others.round(3).tolist()],
                   # Only robot 0's goal matters; the others' goals are spread on a circle.
                   "goal": [[9.0, 9.0], *(5 + 3.8 * np.stack([np.cos(angle), np.sin(angle)], 1)).round(3).tolist()],
                   "d_safe": 0.3, "sensing_radius": 5.0},
        "obstacles": [{"kind": "box", "lower": [8.6, 0.4], "upper": [9.6, 1.2]},
                      {"kind": "box", "lower": [0.4, 8.6], "upper": [1.2, 9.6]}],
        **CROWD_CONFIGS[barrier],
    })


def bench_crowd(neighbours: int, barrier: str, iterations: int = 1000, solver: str = "exact") -> dict[str, float]:
    """Per-step times of robot 0's controller in `crowd_scenario`, the crowd circling slowly."""
    import dataclasses
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the crowd's starts sit closer than any rule would like
        s = crowd_scenario(neighbours, barrier)
    s = dataclasses.replace(s, control=dataclasses.replace(s.control, solver=solver))
    ctrl = Controller(s, 0)
    start = np.asarray(s.robots.start, dtype=float)
    n = len(start)
    qp_times, step_times, rows, statuses = [], [], 0, {}
    for k in range(iterations):
        omega = 2 * np.pi / 4.0
        phase = omega * k / 50.0 + np.arange(n)
        ring = np.stack([np.cos(phase), np.sin(phase)], axis=1)
        p = start + 0.1 * ring
        v = 0.1 * omega * np.stack([-np.sin(phase), np.cos(phase)], axis=1)
        peers = [PeerState(j, k, 0.0, p[j], v[j], -0.1 * omega**2 * ring[j]) for j in range(1, n)]
        t0 = time.perf_counter()
        out = ctrl.step(np.concatenate([p[0], v[0]]), peers, 0.0)
        step_times.append(time.perf_counter() - t0)
        qp_times.append(out.solve_time_s)
        rows = max(rows, out.rows)
        statuses[out.status.value] = statuses.get(out.status.value, 0) + 1
    qp = np.asarray(qp_times[50:]) * 1e6
    st = np.asarray(step_times[50:]) * 1e6
    return {"neighbours": neighbours, "barrier": barrier, "rows": rows, "qp_p50_us": float(np.percentile(qp, 50)),
            "qp_p99_us": float(np.percentile(qp, 99)), "step_p50_us": float(np.percentile(st, 50)),
            "statuses": statuses}


def main_qp(iterations: int, solvers: tuple[str, ...] = ("exact", "osqp")) -> int:
    """Each solver's figures side by side, from one sitting (the same problems in turn)."""
    print("per-robot QP, 5 neighbours + 2 boxes + 4 walls (11 HOCBF rows) + 16-gon, R^2")
    print(f"  iterations {iterations}; solvers {', '.join(solvers)} (control.solver)")
    print(f"  {'solver':6s} {'QP p50 us':>10s} {'QP p99 us':>10s} {'step p50 us':>12s} {'step p99 us':>12s}"
          f" {'idle step p50':>14s}  statuses")
    for solver in solvers:
        r = bench_qp(iterations, solver=solver)
        idle = bench_qp(min(iterations, 1000), idle_s=0.001, solver=solver)  # why lockstep spins: time.wait
        print(f"  {solver:6s} {r['qp_p50_us']:10.1f} {r['qp_p99_us']:10.1f} {r['step_p50_us']:12.1f} "
              f"{r['step_p99_us']:12.1f} {idle['step_p50_us']:14.1f}  "
              f"{({k[7:]: v for k, v in r.items() if k.startswith('status_')})}")
    print("crowds: robot 0 with every neighbour within R in the QP, + 2 boxes + 4 walls + 16-gon")
    print(f"  {'barrier':8s} {'nbrs':>4s} {'rows':>4s} {'solver':6s} {'QP p50 us':>10s} {'QP p99 us':>10s} "
          f"{'step p50 us':>12s}  statuses")
    for barrier in ("hocbf", "braking", "backup"):
        for neighbours in (5, 15, 25):
            for solver in solvers:
                c = bench_crowd(neighbours, barrier, max(200, min(iterations, 1000)), solver)
                print(f"  {barrier:8s} {neighbours:4d} {c['rows']:4d} {solver:6s} {c['qp_p50_us']:10.1f} "
                      f"{c['qp_p99_us']:10.1f} {c['step_p50_us']:12.1f}  {c['statuses']}")
    return 0


def ring_swap_scenario(n: int, duration_s: float, max_neighbours: int | None = None) -> dict:
    """n robots on a circle (radius grows with n) swapping to the antipodes, +6 degrees.
    Every robot within R enters the QP unless `max_neighbours` caps it: with the closest 6
    only, 20 robots collide (4-6 contacts; the world reports them), with all of them none do."""
    radius = max(3.5, 0.25 * n)
    side = 2 * radius + 3.0
    c = side / 2
    a = 2 * np.pi * np.arange(n) / n
    b = a + np.pi + np.deg2rad(6)
    start = np.round(c + radius * np.stack([np.cos(a), np.sin(a)], 1), 4).tolist()
    goal = np.round(c + radius * np.stack([np.cos(b), np.sin(b)], 1), 4).tolist()
    return {
        "name": f"ring_swap_{n}", "duration_s": duration_s,
        "workspace": {"lower": [0.0, 0.0], "upper": [side, side]},
        "robots": {"start": start, "goal": goal, "d_safe": 0.4, "sensing_radius": 4.0},
        "control": {"gamma": 2.0, "keep_right_gain": 0.5,
                    "max_neighbours": n - 1 if max_neighbours is None else max_neighbours},
        "time": {"mode": "lockstep"},
    }


LATTICE_SIDE_M = 2.4  # the two robots of a pair start this far apart and swap places
LATTICE_PITCH_M = 5.0  # pair centre to pair centre: a pair's neighbours within R are next door


def lattice_scenario(n: int, duration_s: float) -> dict:
    """n robots in pairs on a square grid, each pair swapping places (+6 degrees, so that the
    keep-right rule has a side), pairs turned alternately by 90 degrees: a crowd of constant
    density, whatever n (a robot has its partner and a few robots of the next pairs within R),
    so the cost per robot should not grow with n."""
    groups = -(-n // 2)
    cols = int(np.ceil(np.sqrt(groups)))
    rows = -(-groups // cols)
    turn = np.deg2rad(6)
    start, goal = [], []
    for g in range(groups):
        centre = LATTICE_PITCH_M * (np.array([g % cols, g // cols], dtype=float) + 0.5)
        a = (np.pi / 2) * ((g % cols + g // cols) % 2)
        for k in range(min(2, n - 2 * g)):
            b = a + np.pi * k
            start.append(centre + LATTICE_SIDE_M / 2 * np.array([np.cos(b), np.sin(b)]))
            goal.append(centre + LATTICE_SIDE_M / 2 * np.array([np.cos(b + np.pi + turn), np.sin(b + np.pi + turn)]))
    side = LATTICE_PITCH_M * np.array([cols, rows], dtype=float)
    return {
        "name": f"lattice_{n}", "duration_s": duration_s,
        "workspace": {"lower": [0.0, 0.0], "upper": side.tolist()},
        "robots": {"start": np.round(start, 4).tolist(), "goal": np.round(goal, 4).tolist(), "d_safe": 0.4,
                   "sensing_radius": 4.0},
        "control": {"gamma": 2.0, "keep_right_gain": 0.5, "max_neighbours": max(1, n - 1)},
        "time": {"mode": "lockstep"},
    }


LAYOUTS = {"ring": ring_swap_scenario, "lattice": lattice_scenario}


def bench_lockstep(robot_counts: list[int], duration_s: float, transports: tuple[str, ...] = ("zenoh",),
                   pythons: dict[str, str] | None = None, layout: str = "ring",
                   sets: dict[str, list[str]] | None = None) -> list[dict]:
    """One run per robot count, transport and code (`pythons`: label -> interpreter whose
    hocbf_swarm runs it; default this one, labelled "this"; `sets`: label -> its overrides), in turn."""
    rows = []
    pythons = pythons or {"this": sys.executable}
    sets = sets or {}
    with tempfile.TemporaryDirectory() as tmp:
        for n, transport, code in ((n, t, c) for n in robot_counts for t in transports for c in pythons):
            data = LAYOUTS[layout](n, duration_s)
            data.setdefault("time", {})["transport"] = transport
            path = Path(tmp) / f"{layout}_{n}_{transport}.json"
            path.write_text(json.dumps(data))
            out = Path(tmp) / f"run_{n}_{transport}_{code}"
            start = time.monotonic()
            extra = [arg for item in sets.get(code, []) for arg in ("--set", item)]
            proc = subprocess.run([pythons[code], "-m", "hocbf_swarm", "run", str(path), "--out", str(out), "--quiet",
                                   "--set", "world.figures=false", *extra], capture_output=True, text=True,
                                  cwd=tmp)  # not the caller's folder: a checkout there would shadow `pythons`' code
            total = time.monotonic() - start
            summary = json.loads((out / "summary.json").read_text())
            rows.append({"robots": n, "transport": transport, "code": code, "exit": proc.returncode,
                         "simulated_s": summary["simulated_s"], "sha": summary["trajectory_sha256"][:12],
                         "clock_wall_s": summary["wall_s"], "speed_x": summary["speed_x"],
                         "total_wall_s": round(total, 2), "collisions": summary["collisions"],
                         "dead_robots": len(summary["dead_robots"])})
    return rows


def main_lockstep(robot_counts: list[int], duration_s: float, repeat: int = 1,
                  transports: tuple[str, ...] = ("zenoh",), old_python: str | None = None, layout: str = "ring",
                  overrides: list[str] | None = None, against: list[str] | None = None) -> int:
    """Each robot count (and transport) `repeat` times, interleaved (this machine's speed
    drifts by +-10 % from minute to minute, so one run of each is not a comparison); the
    median is printed. With both transports the trajectory hashes are compared as well.
    `old_python`: an older checkout's interpreter, run in turn with this code, each pair's
    speed ratio printed (a before/after from one sitting; hashes may differ between codes).
    `overrides` go to every run; `against`: each case runs again with these as well
    (labelled "set"), in turn, and the ratios set / this are printed."""
    overrides, against = overrides or [], against or []
    pythons = {"this": sys.executable, **({"old": old_python} if old_python else {}),
               **({"set": sys.executable} if against else {})}
    sets = {code: [*overrides, *(against if code == "set" else [])] for code in pythons}
    rows = [r for _ in range(repeat)
            for r in bench_lockstep(robot_counts, duration_s, transports, pythons, layout, sets)]
    print(f"lockstep speed: N robots, layout {layout}; zenoh: one process each over Zenoh, "
          "inproc: one process, the in-process bus" + ("; old: --python's code" if old_python else "")
          + (f"; every run with {' '.join(overrides)}" if overrides else "")
          + (f"; set: this code with {' '.join(against)}" if against else ""))
    print(f"{'robots':>7s} {'transport':>9s} {'code':>5s} {'simulated s':>12s} {'clock wall s':>13s} {'speed x':>8s} "
          f"{'with start-up s':>16s} {'collisions':>11s} {'dead':>5s}  trajectory")
    for r in rows:
        print(f"{r['robots']:7d} {r['transport']:>9s} {r['code']:>5s} {r['simulated_s']:12.1f} "
              f"{r['clock_wall_s']:13.2f} "
              f"{r['speed_x']:8.2f} {r['total_wall_s']:16.2f} {r['collisions']:11d} {r['dead_robots']:5d}  {r['sha']}")
    same = True
    for n in robot_counts:
        for transport in transports:
            for code in pythons:
                speeds = [r["speed_x"] for r in rows if r["robots"] == n and r["transport"] == transport
                          and r["code"] == code]
                if repeat > 1:
                    print(f"{n} robots, {transport}, {code}: median {np.median(speeds):.2f}x real time "
                          f"(min {min(speeds):.2f}, max {max(speeds):.2f}, {len(speeds)} runs)")
            case = [r for r in rows if (r["robots"], r["transport"]) == (n, transport)]
            for top, bottom in (("this", "old"), ("set", "this")):
                if top not in pythons or bottom not in pythons:
                    continue
                ratios = [a["speed_x"] / b["speed_x"] for a, b in zip([r for r in case if r["code"] == top],
                                                                      [r for r in case if r["code"] == bottom])]
                print(f"{n} robots, {transport}: {top} / {bottom} speed, pair by pair: median "
                      f"{np.median(ratios):.2f} ({', '.join(f'{x:.2f}' for x in ratios)})")
        for code in [c for c in pythons if c != "old"]:  # another checkout's code may move the hash
            hashes = {r["sha"] for r in rows if r["robots"] == n and r["code"] == code}
            same = same and len(hashes) == 1
            if len(transports) > 1:
                print(f"{n} robots, {code}: {'the same trajectory' if len(hashes) == 1 else 'DIFFERENT trajectories'}"
                      f" over every transport and run ({', '.join(sorted(hashes))})")
    print("speed x = simulated seconds per wall-clock second of the lockstep clock")
    return 0 if all(r["exit"] == 0 for r in rows) and same else 1


def bench_central(robot_counts: list[int], steps: int = 30) -> list[dict]:
    """Per control step, in one process: the centralized QP (4.15)-(4.18) over all robots
    against the N per-robot QPs (3.42) of the distributed controller, on ring swaps."""
    from hocbf_swarm.agents.centralized import CentralizedController
    from hocbf_swarm.scenario import from_dict

    rows = []
    for n in robot_counts:
        s = from_dict(ring_swap_scenario(n, 10.0, max_neighbours=6))  # QP sizes as in the README table
        rng = np.random.default_rng(n)
        p = np.asarray(s.robots.start, dtype=float)
        central = CentralizedController(s)
        robots = [Controller(s, i) for i in range(n)]
        c_times, d_times = [], []
        u = np.zeros_like(p)
        for k in range(steps):
            p = p + 0.01 * rng.standard_normal(p.shape)
            v = 0.2 * rng.standard_normal(p.shape)
            t0 = time.perf_counter()
            central.step(p, v, u, 0.02 * k)
            c_times.append(time.perf_counter() - t0)
            peers = [PeerState(j, k, 0.0, p[j], v[j], u[j]) for j in range(n)]
            t0 = time.perf_counter()
            for i, ctrl in enumerate(robots):
                ctrl.step(np.concatenate([p[i], v[i]]), [q for q in peers if q.id != i], 0.02 * k)
            d_times.append(time.perf_counter() - t0)
        rows.append({"robots": n, "pairs": n * (n - 1) // 2,
                     "central_ms": float(np.median(c_times[3:]) * 1e3),
                     "distributed_total_ms": float(np.median(d_times[3:]) * 1e3),
                     "distributed_per_robot_ms": float(np.median(d_times[3:]) * 1e3 / n)})
    return rows


def main_central(robot_counts: list[int]) -> int:
    rows = bench_central(robot_counts)
    print("time per control step (median), one process, no network; ring swap of N robots")
    print(f"{'robots':>7s} {'pairs':>6s} {'centralized ms':>15s} {'distributed, all N ms':>22s} "
          f"{'distributed, per robot ms':>26s}")
    for r in rows:
        print(f"{r['robots']:7d} {r['pairs']:6d} {r['central_ms']:15.2f} {r['distributed_total_ms']:22.2f} "
              f"{r['distributed_per_robot_ms']:26.3f}")
    print("per robot = what each robot's own process spends; the centralized QP grows with all pairs")
    return 0


def _children(pid: int) -> list[int]:
    """The pids whose parent is `pid` (a launcher's world and robots), from /proc."""
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(entry.name))
    return out


def _rss_mb(pid: int) -> float:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


def _cpu_s(pid: int) -> float:
    import os

    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except OSError:
        return 0.0


def flood_once(rate: float, security: str, insider: bool, duration_s: float, tmp: Path) -> dict:
    """A default run (case study, realtime) with one extra session flooding junk at `rate`."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    run_id = f"flood{int(rate)}{security}{int(insider)}"
    out = tmp / run_id
    launcher = subprocess.Popen([sys.executable, "-m", "hocbf_swarm", "run", "case_study", "--out", str(out), "--quiet",
                                 "--run-id", run_id, "--listen", f"tcp/127.0.0.1:{port}",
                                 "--set", f"duration_s={duration_s}", "--set", f"security.mode={security}"],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                break
        except OSError:
            time.sleep(0.1)
    time.sleep(1.0)  # robots connect and the clock starts
    creds = ["--credentials", str(out / "secrets" / "robot-1.json")] if insider else []
    channels = "share,act,hello" if insider else "share,act,sense,ctl,hello"
    flooder = subprocess.Popen([sys.executable, "-m", "hocbf_swarm.flood", "--connect", f"tcp/127.0.0.1:{port}",
                                "--run-id", run_id, "--rate", str(rate), "--seconds", str(duration_s),
                                "--channels", channels, *creds], stdout=subprocess.PIPE, text=True)
    procs = _children(launcher.pid)
    cpu0 = {p: _cpu_s(p) for p in procs}
    cpu_last = dict(cpu0)
    peak: dict[int, float] = {}
    while launcher.poll() is None:
        for p in procs:
            peak[p] = max(peak.get(p, 0.0), _rss_mb(p))
            cpu_last[p] = max(cpu_last[p], _cpu_s(p))  # 0 once the process is gone: keep the last reading
        time.sleep(0.5)
    flood = json.loads(flooder.communicate(timeout=120)[0].strip().splitlines()[-1])
    summary = json.loads((out / "summary.json").read_text())
    world_pid = next((p["pid"] for p in summary.get("processes", []) if p["role"] == "world"), None)
    robots = [p for p in procs if p != world_pid]
    braked = 0.0
    try:
        import pyarrow.parquet as pq

        braked = float(pq.read_table(out / "timeseries", columns=["braked"]).column("braked").to_numpy().mean())
    except Exception:  # a run that left no time series reports braked as 0 (and fails the goal check)
        pass
    wall = max(summary.get("wall_s") or duration_s, 1e-9)
    return {"security": security, "flooder": "insider (robot-1)" if insider else "outsider",
            "rate_target": rate, "session": flood["session"], "rate_sent": flood["rate"],
            "exit": launcher.returncode, "collisions": summary.get("collisions"),
            "goals": summary.get("goals_reached"), "braked_pct": round(100 * braked, 3),
            "rejected": sum(summary.get("rejected_messages", {}).values()),
            "rejected_by_robots": sum(sum(r["reasons"].values())
                                      for r in summary.get("rejected_by_robots", {}).values()),
            "world_rss_mb": round(peak.get(world_pid, 0.0), 1),
            "robot_rss_mb_max": round(max((peak.get(p, 0.0) for p in robots), default=0.0), 1),
            "world_cpu_pct": round(100 * (cpu_last.get(world_pid, 0) - cpu0.get(world_pid, 0)) / wall, 1),
            "robot_cpu_pct_max": round(max((100 * (cpu_last.get(p, 0) - cpu0.get(p, 0)) / wall for p in robots),
                                           default=0.0), 1)}


def main_flood(rates: list[float], duration_s: float) -> int:
    """The table of issue 9: per security mode and flooder, the run's outcome at each rate."""
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for security, insider in (("off", False), ("auth", False), ("auth", True)):
            for rate in rates:
                row = flood_once(rate, security, insider, duration_s, Path(tmp))
                ok = row["collisions"] == 0 and row["goals"] == 5 and row["braked_pct"] < 1.0 and row["exit"] == 0
                row["mission_ok"] = ok
                rows.append(row)
                print(json.dumps(row), flush=True)
    print()
    keys = ["security", "flooder", "rate_target", "session", "rate_sent", "collisions", "goals", "braked_pct",
            "rejected", "rejected_by_robots", "world_rss_mb", "robot_rss_mb_max", "world_cpu_pct",
            "robot_cpu_pct_max", "mission_ok"]
    print("| " + " | ".join(keys) + " |")
    print("|" + "---|" * len(keys))
    for r in rows:
        print("| " + " | ".join(str(r[k]) for k in keys) + " |")
    for (security, flooder) in dict.fromkeys((r["security"], r["flooder"]) for r in rows):
        ok = [r["rate_target"] for r in rows
              if r["security"] == security and r["flooder"] == flooder and r["mission_ok"]]
        print(f"{security:5s} {flooder:18s}: highest rate with the mission intact: {max(ok) if ok else 'none'} msg/s")
    return 0
