"""`swarm summarize RUN_DIR`: rebuild summary.json from what a run recorded.

A world killed with SIGKILL writes no summary; its Parquet parts (one per
`world.record_period_s` of simulated time) survive. This replays the safety monitor over the
recorded states and inputs, so collisions, min h, violation time, goals and times to goal are
the ones the world would have reported over the same record; `simulated_s` is as far as the
record goes, and `status` says "crashed" (or what the caller asks). What only the live world
knew is left out or marked: per-command QP statuses (the record has the status held at each
physics step: `qp_status_steps`), link statistics, rejections, the trajectory hash (it hashes
the states as the world integrated them, batches included). The processes already listed by
the world's placeholder summary are kept.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq

from hocbf_swarm.spec import parse, read_file
from hocbf_swarm.world.monitor import AssumptionMonitor, SafetyMonitor
from hocbf_swarm.world.recorder import STATUS_CODES, load_trajectories


def rebuild_summary(run_dir: Path, status: str = "crashed") -> dict[str, Any]:
    from hocbf_swarm.world.summary import safety_summary

    run_dir = Path(run_dir)
    s = parse(read_file(run_dir / "scenario.json"))  # a run's resolved scenario: checked when it ran
    try:
        traj = load_trajectories(run_dir)
    except (OSError, ValueError, KeyError) as exc:  # no part was ever written
        traj = None
        reason = f"no time series ({type(exc).__name__})"
    monitor = SafetyMonitor.for_scenario(s)
    t_end, p_end = 0.0, s.starts
    counts: dict[str, int] = {}
    if traj is not None and len(traj["t"]):
        for k in range(len(traj["t"])):
            monitor.observe(float(traj["t"][k]), traj["p"][k], traj["u"][k])
        t_end, p_end = float(traj["t"][-1]), traj["p"][-1]
        codes = {v: k for k, v in STATUS_CODES.items()}
        values, n = np.unique(traj["qp_status"], return_counts=True)
        counts = {codes.get(int(v), str(v)): int(c) for v, c in zip(values, n)}
        reason = f"rebuilt from {len(traj['t'])} recorded physics steps"
    assumptions = AssumptionMonitor()
    parts = run_dir / "assumptions"
    if parts.exists() and any(parts.glob("*.parquet")):
        table = pq.read_table(parts)
        assumptions.errors.add_many(table.column("u_hat_error").to_numpy())
        assumptions.ages.add_many(table.column("age_s").to_numpy())
    previous: dict[str, Any] = {}
    try:
        previous = json.loads((run_dir / "summary.json").read_text())
    except (OSError, json.JSONDecodeError):
        pass
    out = safety_summary(s, monitor, status, t_end, p_end)
    out.update({
        "rebuilt": reason,
        "qp_status_steps": counts,
        "u_hat_error": assumptions.summary(),
        "u_hat_age_s": assumptions.age_summary(),
        "trajectory_sha256": None,
        "processes": previous.get("processes", []),
    })
    return out


def summarize(run_dir: Path, status: str = "crashed") -> dict[str, Any]:
    """Rebuild and write run_dir/summary.json (atomically); returns it."""
    from hocbf_swarm.world.recorder import write_json_atomic

    summary = rebuild_summary(run_dir, status)
    write_json_atomic(Path(run_dir) / "summary.json", summary)
    return summary
