"""`swarm rerun RUN_DIR`: a rerun recording built from a finished run's record (world/recorder.py),
for runs recorded without `--rerun` and runs from before it existed.

The recording holds what a live view holds (world/live.py: the workspace, obstacles and goals,
robot positions and headings, min h_ij, min h_obs and min h_wall on the `sim_time` timeline at
its rate), and from the record also each robot's velocity (an arrow of 0.2 s of motion), its
QP status as a colour (solved green, infeasible orange, failed red, backup blue; braked by the
world grey), h_ij (3.29) of the three closest pairs at each frame (`safety/pairs/i-j`), and the
world's contact events (`events/contacts`, from summary.json).
Written to RUN_DIR/recording.rrd unless told otherwise (`rerun RUN_DIR/recording.rrd` opens
it), or streamed to a spawned viewer. Every run writes it at its end (world/process.finish_run)
unless `world.recording = false` or RERUN=off (under which rerun-sdk writes nothing at all).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from hocbf_swarm.geometry.obstacles import pair_h, pair_indices
from hocbf_swarm.spec import Scenario
from hocbf_swarm.world.live import RerunView
from hocbf_swarm.world.recorder import load_safety, load_trajectories

STATUS_COLOURS = np.array([[40, 160, 60], [240, 140, 20], [210, 30, 30], [40, 90, 220]], dtype=np.uint8)
BRAKED_COLOUR = np.array([130, 130, 130], dtype=np.uint8)
ARROW_S = 0.2  # a velocity arrow shows where the robot is 0.2 s later at that velocity
CLOSEST_PAIRS = 3  # h_ij logged per frame for this many of the closest pairs


def status_colours(qp_status: np.ndarray, braked: np.ndarray | None) -> np.ndarray:
    """(N, 3) colours of the robots' QP statuses (0 solved ... 3 backup); grey where braked."""
    colours = STATUS_COLOURS[np.clip(qp_status.astype(int), 0, len(STATUS_COLOURS) - 1)]
    if braked is not None:
        colours[braked.astype(bool)] = BRAKED_COLOUR
    return colours


def replay(run_dir: Path, scenario: Scenario, target: str | None = None) -> Path | None:
    """Build the recording of `run_dir` (whose scenario.json is `scenario`) into `target` (a .rrd
    path, default RUN_DIR/recording.rrd, or "spawn"); returns the file written (None when
    spawned). Raises FileNotFoundError for a directory without a record."""
    run_dir = Path(run_dir)
    if not (run_dir / "timeseries").is_dir():
        raise FileNotFoundError(f"{run_dir} holds no run record (timeseries/)")
    summary = json.loads((run_dir / "summary.json").read_text()) if (run_dir / "summary.json").exists() else {}
    out = target or str(run_dir / "recording.rrd")
    view = RerunView(out, str(summary.get("run_id") or run_dir.name), scenario)
    traj = load_trajectories(run_dir)
    safety = load_safety(run_dir)
    t, p, v = traj["t"], traj["p"], traj["v"]
    steps, n = traj["qp_status"].shape
    braked = traj.get("braked")
    by_step = {int(s): k for k, s in enumerate(safety["step"])}
    first = int(safety["step"][0]) if len(safety["step"]) else 0
    rr, rec = view.rr, view.rec
    i_of, j_of = pair_indices(n)
    for event in summary.get("collision_events", []):  # contacts, as the world's monitor saw them
        rec.set_time("sim_time", duration=float(event["t_s"]))
        other = f" and {event['other']}" if event.get("other") is not None else ""
        rec.log("events/contacts", rr.TextLog(f"{event['kind']} contact: robot {event['robot']}{other}, "
                                              f"h = {event['h']:.4g}", level="WARN"))
    for k in range(steps):
        if t[k] + 1e-12 < view.next_t:
            continue
        j = by_step.get(first + k)
        min_h = tuple(float(safety[name][j]) if j is not None else np.nan
                      for name in ("min_h_robot", "min_h_obstacle", "min_h_wall"))
        extras = traj["theta"][k][:, None] if "theta" in traj else None
        colours = status_colours(traj["qp_status"][k], braked[k] if braked is not None else None)
        view.log(float(t[k]), p[k], min_h, extras, colours)  # sets sim_time, moves next_t on by 1 / RATE_HZ
        rec.log("world/velocities", rr.Arrows2D(origins=p[k, :, :2], vectors=v[k, :, :2] * ARROW_S))
        if n > 1:  # h_ij of the closest pairs now, each pair its own series
            h = pair_h(p[k], scenario.robots.d_safe)
            for q in np.argsort(h, kind="stable")[:CLOSEST_PAIRS]:
                rec.log(f"safety/pairs/{i_of[q]}-{j_of[q]}", rr.Scalars(float(h[q])))
    view.close()
    return None if out == "spawn" else Path(out)
