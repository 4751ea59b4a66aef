"""`swarm rerun RUN_DIR`: a rerun recording built from a finished run's record (world/recorder.py),
for runs recorded without `--rerun` and runs from before it existed.

The recording holds what a live view holds (world/live.py: the workspace, obstacles and goals,
robot positions and headings, min h_ij, min h_obs and min h_wall on the `sim_time` timeline at
its rate, a 3-D view for a 3-D swarm, the blueprint), and from the record also:
- `world/velocities`, `world/inputs`: each robot's velocity (an arrow of 0.2 s of motion) and
  input (the output's y'' held over the step: an arrow of 0.1 m per m/s^2), in 3-D too;
- its QP status as a colour (solved green, infeasible orange, failed red, backup blue; braked
  by the world grey);
- `safety/pairs/i-j`: h_ij (3.29) of the three closest pairs at each frame;
- `world/formation`: the active formation graph (the formation's edges, or the arcs from a
  reference to its follower under a leader or hierarchy: world/topology_figures.py), which
  changes with the topology switches and deaths the world logged;
- `network/age_s/robot_i`: the age of the oldest knowledge robot i used of a neighbour at that
  frame, and `network/missed/robot_i`: how many of its neighbours' shares did not arrive in
  time for a step since the last frame (both from its `assumptions` record: what delay, loss
  and partitions did to that robot's links); `network/age_s/pair_i-j` and
  `network/missed/pair_i-j` for the closest pairs, both directions; `network/totals`, a table
  of the run's messages per channel (sent, dropped by loss and partition, delayed, corrupted,
  refused). The robots count their drops per channel, not per link over time: per link, the
  timeline shows what the drops did (missed steps and age), not the injector's own events;
- `events/contacts`, `events/topology`, `events/deaths`: the world's contacts, topology
  switches and the robots it counted dead, each at its time (summary.json).
Written to RUN_DIR/recording.rrd unless told otherwise (`rerun RUN_DIR/recording.rrd` opens
it), streamed to a spawned viewer, or into a stream `swarm rerun` set up with rerun's own
script flags. Every run writes it at its end (world/process.finish_run) unless
`world.recording = false` or RERUN=off (under which rerun-sdk writes nothing at all).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq

from hocbf_swarm.geometry.obstacles import pair_h, pair_indices
from hocbf_swarm.spec import Scenario
from hocbf_swarm.world.live import RATE_HZ, RerunView
from hocbf_swarm.world.recorder import load_safety, load_trajectories
from hocbf_swarm.world.topology_figures import active_arcs

STATUS_COLOURS = np.array([[40, 160, 60], [240, 140, 20], [210, 30, 30], [40, 90, 220]], dtype=np.uint8)
BRAKED_COLOUR = np.array([130, 130, 130], dtype=np.uint8)
ARROW_S = 0.2  # a velocity arrow shows where the robot is 0.2 s later at that velocity
CLOSEST_PAIRS = 3  # h_ij logged per frame for this many of the closest pairs
INPUT_ARROW_M = 0.1  # an input arrow is 0.1 m long per m/s^2
CHANNEL_COLUMNS = (("sent", "sent"), ("dropped_loss", "lost"), ("dropped_partition", "partitioned"),
                   ("delay_ms_mean", "delay ms (mean)"), ("corrupted", "corrupted"), ("rejected", "refused"))


def status_colours(qp_status: np.ndarray, braked: np.ndarray | None) -> np.ndarray:
    """(N, 3) colours of the robots' QP statuses (0 solved ... 3 backup); grey where braked."""
    colours = STATUS_COLOURS[np.clip(qp_status.astype(int), 0, len(STATUS_COLOURS) - 1)]
    if braked is not None:
        colours[braked.astype(bool)] = BRAKED_COLOUR
    return colours


def knowledge_ages(run_dir: Path, frames: np.ndarray, n: int, period_s: float) -> dict[str, Any]:
    """What the network did to each robot's knowledge, per frame (the steps since the previous
    one), from the run's `assumptions` record (world/recorder.py: per command, the age of what
    robot i knew of each neighbour j in its QP):
    - "age" (F, N): the oldest age robot i used (NaN: no neighbour);
    - "missed" (F, N): how many of its neighbours' shares did not arrive in time for a step
      (the age of a pair's knowledge grew from one control step to the next: lost, or later
      than one period);
    - "pair_age", "pair_missed": the same per ordered pair (i, j), (F,) each."""
    out: dict[str, Any] = {"age": np.full((len(frames), n), np.nan), "missed": np.zeros((len(frames), n)),
                           "pair_age": {}, "pair_missed": {}}
    if not (run_dir / "assumptions").is_dir() or not len(frames):
        return out
    table = pq.read_table(run_dir / "assumptions", columns=["t_s", "robot", "neighbour", "age_s"])
    if not table.num_rows:
        return out
    t, robot, other, age = (table.column(c).to_numpy() for c in ("t_s", "robot", "neighbour", "age_s"))
    robot, other = robot.astype(int), other.astype(int)
    order = np.lexsort((t, other, robot))
    t, robot, other, age = t[order], robot[order], other[order], age[order]
    frame = np.clip(np.searchsorted(frames, t - 1e-9, side="left"), 0, len(frames) - 1)
    same = np.zeros(len(t), dtype=bool)
    same[1:] = (robot[1:] == robot[:-1]) & (other[1:] == other[:-1]) & (t[1:] - t[:-1] < 1.5 * period_s)
    missed = np.zeros(len(t), dtype=bool)
    missed[1:] = same[1:] & (age[1:] > age[:-1] + 1e-9)
    filled = np.full((len(frames), n), -np.inf)
    np.maximum.at(filled, (frame, robot), age)
    out["age"] = np.where(np.isfinite(filled), filled, np.nan)
    np.add.at(out["missed"], (frame, robot), missed)
    for i, j in {(int(a), int(b)) for a, b in zip(robot, other)}:
        sel = (robot == i) & (other == j)
        series = np.full(len(frames), -np.inf)
        np.maximum.at(series, frame[sel], age[sel])
        out["pair_age"][(i, j)] = np.where(np.isfinite(series), series, np.nan)
        counts = np.zeros(len(frames))
        np.add.at(counts, frame[sel], missed[sel])
        out["pair_missed"][(i, j)] = counts
    return out


def network_totals(summary: dict) -> str:
    """The run's messages per channel as a markdown table (summary.json `network`, `rejected_messages`)."""
    network = summary.get("network") or {}
    rows = ["| channel | " + " | ".join(label for _, label in CHANNEL_COLUMNS) + " |",
            "|" + " --- |" * (len(CHANNEL_COLUMNS) + 1)]
    for channel in ("share", "sense", "act"):
        stats = network.get(channel)
        if stats:
            cells = [f"{stats[key]:.4g}" if isinstance(stats.get(key), float) else str(stats.get(key, "-"))
                     for key, _ in CHANNEL_COLUMNS]
            rows.append(f"| {channel} | " + " | ".join(cells) + " |")
    refused = summary.get("rejected_messages")
    if refused:
        rows += ["", f"Refused by the world: `{json.dumps(refused)}`"]
    return "\n".join(rows)


def _log_events(rec, rr, summary: dict) -> None:
    """Contacts, topology switches and deaths as events at their times (summary.json)."""
    for event in summary.get("collision_events", []):  # contacts, as the world's monitor saw them
        rec.set_time("sim_time", duration=float(event["t_s"]))
        other = f" and {event['other']}" if event.get("other") is not None else ""
        rec.log("events/contacts", rr.TextLog(f"{event['kind']} contact: robot {event['robot']}{other}, "
                                              f"h = {event['h']:.4g}", level="WARN"))
    for switch in summary.get("topology_switches", []):
        rec.set_time("sim_time", duration=float(switch["t_s"]))
        rec.log("events/topology", rr.TextLog(f"robot {switch['robot']}: {switch.get('from')} -> {switch.get('to')}",
                                              level="INFO"))
    for robot, t_dead in (summary.get("dead_at_s") or {}).items():
        rec.set_time("sim_time", duration=float(t_dead))
        rec.log("events/deaths", rr.TextLog(f"robot {robot} counted dead by the world", level="ERROR"))


def replay(run_dir: Path, scenario: Scenario, target: str | None = None, rec=None) -> Path | None:
    """Build the recording of `run_dir` (whose scenario.json is `scenario`) into `target` (a .rrd
    path, default RUN_DIR/recording.rrd, or "spawn") or into `rec`, a stream set up by the
    caller; returns the file written (None when spawned or streamed). Raises
    FileNotFoundError for a directory without a record."""
    run_dir = Path(run_dir)
    if not (run_dir / "timeseries").is_dir():
        raise FileNotFoundError(f"{run_dir} holds no run record (timeseries/)")
    summary = json.loads((run_dir / "summary.json").read_text()) if (run_dir / "summary.json").exists() else {}
    out = None if rec is not None else (target or str(run_dir / "recording.rrd"))
    view = RerunView(out, str(summary.get("run_id") or run_dir.name), scenario, rec)
    traj = load_trajectories(run_dir)
    safety = load_safety(run_dir)
    t, p, v, u = traj["t"], traj["p"], traj["v"], traj["u"]
    steps, n = traj["qp_status"].shape
    braked = traj.get("braked")
    by_step = {int(s): k for k, s in enumerate(safety["step"])}
    first = int(safety["step"][0]) if len(safety["step"]) else 0
    rr, rec = view.rr, view.rec
    i_of, j_of = pair_indices(n)
    _log_events(rec, rr, summary)
    rec.log("network/totals", rr.TextDocument(network_totals(summary), media_type="text/markdown"), static=True)
    frames, last = [], -np.inf  # the steps drawn: one per 1 / RATE_HZ, as the view draws them
    for k in range(steps):
        if t[k] + 1e-12 >= last + 1.0 / RATE_HZ or not frames:
            frames.append(k)
            last = t[k]
    known = knowledge_ages(run_dir, t[frames], n, scenario.control_period_s)
    ages, pair_ages, pair_missed = known["age"], known["pair_age"], known["pair_missed"]
    switches, dead_at = summary.get("topology_switches", []), summary.get("dead_at_s") or {}
    draw = rr.Arrows3D if view.three_d else rr.Arrows2D
    cut = slice(None) if view.three_d else slice(0, 2)
    for f, k in enumerate(frames):
        j = by_step.get(first + k)
        min_h = tuple(float(safety[name][j]) if j is not None else np.nan
                      for name in ("min_h_robot", "min_h_obstacle", "min_h_wall"))
        extras = traj["theta"][k][:, None] if "theta" in traj else None
        colours = status_colours(traj["qp_status"][k], braked[k] if braked is not None else None)
        view.next_t = -np.inf  # the frames are chosen above
        view.log(float(t[k]), p[k], min_h, extras, colours)  # sets sim_time
        rec.log("world/velocities", rr.Arrows2D(origins=p[k, :, :2], vectors=v[k, :, :2] * ARROW_S))
        rec.log("world/inputs", rr.Arrows2D(origins=p[k, :, :2], vectors=u[k, :, :2] * INPUT_ARROW_M))
        if view.three_d:
            rec.log("world3d/velocities", draw(origins=p[k, :, cut], vectors=v[k, :, cut] * ARROW_S))
            rec.log("world3d/inputs", draw(origins=p[k, :, cut], vectors=u[k, :, cut] * INPUT_ARROW_M))
        if scenario.formation is not None:
            arcs = active_arcs(scenario, switches, dead_at, float(t[k]))
            if arcs:
                rec.log("world/formation", rr.LineStrips2D([[p[k, a, :2], p[k, b, :2]] for a, b in arcs],
                                                           colors=[[90, 90, 90]]))
        for i in range(n):
            if np.isfinite(ages[f, i]):
                rec.log(f"network/age_s/robot_{i}", rr.Scalars(float(ages[f, i])))
                rec.log(f"network/missed/robot_{i}", rr.Scalars(float(known["missed"][f, i])))
        if n > 1:  # h_ij of the closest pairs now, each pair its own series
            h = pair_h(p[k], scenario.robots.d_safe)
            for q in np.argsort(h, kind="stable")[:CLOSEST_PAIRS]:
                a, b = int(i_of[q]), int(j_of[q])
                rec.log(f"safety/pairs/{a}-{b}", rr.Scalars(float(h[q])))
                age = np.nanmax([pair_ages.get((a, b), [np.nan] * len(frames))[f],
                                 pair_ages.get((b, a), [np.nan] * len(frames))[f], -np.inf])
                if np.isfinite(age):
                    rec.log(f"network/age_s/pair_{a}-{b}", rr.Scalars(float(age)))
                    lost = sum(pair_missed[key][f] for key in ((a, b), (b, a)) if key in pair_missed)
                    rec.log(f"network/missed/pair_{a}-{b}", rr.Scalars(float(lost)))
    view.close()
    return None if out in (None, "spawn") else Path(out)
