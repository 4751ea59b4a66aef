"""`swarm bench qp --model M`: the per-robot QP of each robot model (agents/controller.py).

The reference problem of `swarm bench qp` (robot 0 with five neighbours 1.2-1.6 m away, two
boxes, four walls), every robot of model M. Everyone circles its start (radius 0.2 m, period
4 s) sampled at 50 Hz, robot 0 facing along its motion, so consecutive QPs are close, as warm
starting expects. Printed: the QP's update + solve (for the dynamic unicycle, its guide QP's
too) and the whole control step (rows, estimator, nominal, QP), p50 and p99.
"""

from __future__ import annotations

import time

import numpy as np

from hocbf_swarm.agents.controller import Controller
from hocbf_swarm.agents.estimators import PeerState
from hocbf_swarm.models.config import known_models

TARGET_P50_US = 80.0


def _scenario(model: str):
    from hocbf_swarm.bench import reference_scenario
    from hocbf_swarm.scenario import from_dict

    data = reference_scenario().to_dict()
    data["robots"]["model"] = model
    return from_dict(data)


def bench_model_qp(model: str, iterations: int = 3000) -> dict[str, float]:
    s = _scenario(model)
    ctrl = Controller(s, 0)
    m = ctrl.model
    start = np.asarray(s.robots.start, dtype=float)
    omega = 2 * np.pi / 4.0
    qp_times, step_times, statuses = [], [], {}
    for k in range(iterations):
        phase = omega * k / 50.0 + np.arange(len(start))
        ring = np.stack([np.cos(phase), np.sin(phase)], axis=1)
        p = start + 0.2 * ring
        v = 0.2 * omega * np.stack([-np.sin(phase), np.cos(phase)], axis=1)
        peers = [PeerState(j, k, 0.0, p[j], v[j], -0.2 * omega**2 * ring[j]) for j in range(1, len(start))]
        # each robot circles its start: facing along the circle, at the circle's speed
        extra = {"theta": phase[0] + np.pi / 2, "s": 0.2 * omega}
        x = m.state_from(p[0], v[0], np.array([extra[name] for name in m.extra_names]))
        t0 = time.perf_counter()
        out = ctrl.step(x, peers, 0.0)
        step_times.append(time.perf_counter() - t0)
        qp_times.append(out.solve_time_s)
        statuses[out.status.value] = statuses.get(out.status.value, 0) + 1
    qp = np.asarray(qp_times[100:]) * 1e6
    st = np.asarray(step_times[100:]) * 1e6
    return {"iterations": iterations, "qp_p50_us": float(np.percentile(qp, 50)),
            "qp_p99_us": float(np.percentile(qp, 99)), "step_p50_us": float(np.percentile(st, 50)),
            "step_p99_us": float(np.percentile(st, 99)), **{f"status_{k}": v for k, v in statuses.items()}}


def main_model_qp(models: list[str], iterations: int) -> int:
    known = known_models()
    unknown = [m for m in models if m not in known]
    if unknown:
        print(f"error: unknown model(s) {unknown}; known: {known}")
        return 2
    print("per-robot QP by robot model: 5 neighbours + 2 boxes + 4 walls, the model's input polytope")
    print(f"  {'model':18s} {'QP p50 us':>10s} {'QP p99 us':>10s} {'step p50 us':>12s} {'step p99 us':>12s}  "
          f"target QP p50 <= {TARGET_P50_US:.0f} us   statuses")
    for name in models:
        r = bench_model_qp(name, iterations)
        ok = "ok " if r["qp_p50_us"] <= TARGET_P50_US else "MISS"
        statuses = {k[7:]: v for k, v in r.items() if k.startswith("status_")}
        print(f"  {name:18s} {r['qp_p50_us']:10.1f} {r['qp_p99_us']:10.1f} {r['step_p50_us']:12.1f} "
              f"{r['step_p99_us']:12.1f}  {ok}  {statuses}")
    return 0


# The runs of tests/test_model_runs.py, as a table: (label, scenario, overrides).
MODEL_RUNS = [
    ("case_study, unicycle", "case_study", ["robots.model=unicycle"]),
    ("case_study, diff_drive", "case_study", ["robots.model=diff_drive"]),
    ("case_study, omni", "case_study", ["robots.model=omni"]),
    ("case_study, unicycle_dynamic (deadlock_after_s=1, 30 s)", "case_study",
     ["robots.model=unicycle_dynamic", "control.deadlock_after_s=1.0", "duration_s=30"]),
    ("heterogeneous (one of each model)", "heterogeneous", []),
    ("robotarium_like (8 GRITSbots)", "robotarium_like", []),
    ("formation_rigid, unicycle (Example 4.1)", "formation_rigid", ["robots.model=unicycle"]),
]


def main_model_runs(mode: str = "lockstep") -> int:
    """Each run of MODEL_RUNS over real processes; one row each."""
    import json
    import subprocess
    import sys
    import tempfile
    from pathlib import Path

    print(f"robot-model runs over real processes ({mode}): world + one process per robot")
    print(f"  {'run':58s} {'coll':>4s} {'goals':>6s} {'min h_robot':>11s} {'min h_obs':>9s} {'infeas':>6s} "
          f"{'form err':>8s} {'wall s':>7s}")
    with tempfile.TemporaryDirectory() as tmp:
        for k, (label, scenario, sets) in enumerate(MODEL_RUNS):
            out = Path(tmp) / str(k)
            args = [sys.executable, "-m", "hocbf_swarm", "run", scenario, "--quiet", "--out", str(out),
                    "--set", f"time.mode={mode}"]
            for s in sets:
                args += ["--set", s]
            subprocess.run(args, capture_output=True, text=True, timeout=900)
            s = json.loads((out / "summary.json").read_text())
            form = s.get("formation_error_final")
            print(f"  {label:58s} {s['collisions']:4d} {s['goals_reached']:>3d}/{s['robots']:<2d} "
                  f"{s['min_h_robot']:11.4f} "
                  f"{s['min_h_obstacle'] if s['min_h_obstacle'] is not None else float('nan'):9.4f} "
                  f"{s['qp_infeasible_steps']:6d} {'' if form is None else f'{form:.1e}':>8s} {s['wall_s']:7.1f}",
                  flush=True)
    return 0


# The equivalence matrix of `swarm bench equivalence` (issue 12): every cell runs over
# processes and in process, and the trajectories must be the same bit for bit.
EQUIVALENCE_SCENARIOS = ["case_study", "swap_circle", "formation_rigid", "formation_gap"]
EQUIVALENCE_NETWORKS = {
    "none": [],
    "delay_100ms": ["network.delay=100ms"],
    "loss_30": ["network.loss=30%"],
    "bursts": ["network.loss_model=gilbert_elliott", "network.ge_p=5%", "network.ge_r=20%", "network.ge_1_h=100%",
               "network.ge_1_k=0%"],
    "partition": ["network.partitions=[{start_s=1.0, end_s=3.0, groups=[[0, 1], [2, 3, 4]]}]"],
}
EQUIVALENCE_ESTIMATORS = ["last", "zero", "split", "robust", "predict"]


def main_equivalence(duration_s: float = 6.0, jobs: int = 1) -> int:
    """Every scenario x network x estimator, in process and over processes (lockstep)."""
    import json
    import subprocess
    import sys
    import tempfile
    import time
    from concurrent.futures import ThreadPoolExecutor
    from pathlib import Path

    cells = [(sc, net, est) for sc in EQUIVALENCE_SCENARIOS for net in EQUIVALENCE_NETWORKS
             for est in EQUIVALENCE_ESTIMATORS]
    print(f"equivalence: {len(cells)} cells ({len(EQUIVALENCE_SCENARIOS)} scenarios x {len(EQUIVALENCE_NETWORKS)} "
          f"networks x {len(EQUIVALENCE_ESTIMATORS)} estimators), {duration_s:g} s each, lockstep, "
          "time.transport = zenoh and inproc", flush=True)
    same = 0
    walls = {"zenoh": 0.0, "inproc": 0.0}
    with tempfile.TemporaryDirectory() as tmp:
        def run(cell, transport):
            sc, net, est = cell
            out = Path(tmp) / f"{sc}_{net}_{est}_{transport}"
            args = [sys.executable, "-m", "hocbf_swarm", "run", sc, "--quiet", "--out", str(out), "--set",
                    "time.mode=lockstep", "--set", f"time.transport={transport}", "--set", f"duration_s={duration_s}",
                    "--set", f"estimator={est}"]
            for item in EQUIVALENCE_NETWORKS[net]:
                args += ["--set", item]
            start = time.monotonic()
            subprocess.run(args, capture_output=True, text=True, timeout=900)
            walls[transport] += time.monotonic() - start
            try:
                return json.loads((out / "summary.json").read_text()).get("trajectory_sha256")
            except (OSError, ValueError):
                return None

        with ThreadPoolExecutor(max_workers=jobs) as pool:
            for k, cell in enumerate(cells):
                a, b = pool.submit(run, cell, "zenoh"), pool.submit(run, cell, "inproc")
                ha, hb = a.result(), b.result()
                ok = ha is not None and ha == hb
                same += ok
                print(f"  [{k + 1:3d}/{len(cells)}] {cell[0]:16s} {cell[1]:12s} {cell[2]:8s} "
                      f"{'same' if ok else 'DIFFERENT'}  {str(ha)[:12]} {str(hb)[:12]}", flush=True)
    print(f"{same} of {len(cells)} cells: the same trajectory_sha256 in process and over processes; "
          f"wall (with start-up): zenoh {walls['zenoh']:.0f} s, inproc {walls['inproc']:.0f} s")
    return 0 if same == len(cells) else 1
