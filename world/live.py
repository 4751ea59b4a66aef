"""A rerun view of a run, on request (`swarm run --rerun`; rerun-sdk is installed with the package).

`swarm run --rerun runs/x.rrd` records to a file (open it with `rerun runs/x.rrd`);
`--rerun spawn` opens a viewer. Off by default and whenever RERUN=off. Logged on the
`sim_time` timeline at `RATE_HZ`: robot positions and goals, obstacles and the workspace
(static), and min h_ij, min h_obs, min h_wall as scalar series; robots with a heading
(robot models with theta) get an arrow along it. A 3-D swarm is also drawn in 3-D
(`world3d/`: robots, goals, the workspace box; obstacles stay in the 2-D view, as their
projection). A declared blueprint (`blueprint`) lays out the views: the workspace beside the
safety series, the network series and the event log.
"""

from __future__ import annotations

import os

import numpy as np

from hocbf_swarm.spec import Scenario

RATE_HZ = 25.0


APP_ID = "hocbf-swarm"


def blueprint(scenario: Scenario):
    """The views of a run's recording: the workspace (2-D, and 3-D for a 3-D swarm) on the
    left; on the right the safety series (min h, the closest pairs' h_ij), the network series
    (what each robot's knowledge of its neighbours is aged by delay and loss) and the events
    (contacts, topology switches, deaths)."""
    import rerun.blueprint as rrb

    space = [rrb.Spatial2DView(origin="world", name="workspace")]
    if scenario.dim == 3:
        space.append(rrb.Spatial3DView(origin="world3d", name="workspace 3-D"))
    series = rrb.Vertical(rrb.TimeSeriesView(origin="safety", name="safety: h"),
                          rrb.TimeSeriesView(origin="network", name="network: knowledge age (s)"),
                          rrb.TextLogView(origin="events", name="events"))
    return rrb.Blueprint(rrb.Horizontal(rrb.Vertical(*space), series, column_shares=[3, 2]), collapse_panels=True)


class RerunView:
    """A recording of a run: to `target` (a .rrd path or "spawn"), or into `rec`, a stream the
    caller set up (`rr.script_setup` in `swarm rerun`: --connect, --serve, --save, --stdout)."""

    def __init__(self, target: str | None, run_id: str, scenario: Scenario, rec=None) -> None:
        import rerun as rr  # imported only when asked for: it costs start-up time

        self.rr = rr
        if rec is not None:
            self.rec = rec
            rec.send_blueprint(blueprint(scenario))
        else:
            self.rec = rr.RecordingStream(APP_ID, recording_id=run_id)
            if target == "spawn":
                self.rec.spawn(default_blueprint=blueprint(scenario))
            else:
                self.rec.save(target, default_blueprint=blueprint(scenario))
        self.radius = scenario.robots.d_safe / 2
        self.next_t = 0.0
        self.three_d = scenario.dim == 3
        lo, hi = np.asarray(scenario.workspace.lower), np.asarray(scenario.workspace.upper)
        self.rec.log("world/workspace", rr.Boxes2D(mins=[lo[:2]], sizes=[(hi - lo)[:2]]), static=True)
        if self.three_d:
            self.rec.log("world3d/workspace", rr.Boxes3D(mins=[lo], sizes=[hi - lo]), static=True)
        from hocbf_swarm.geometry.obstacle_kinds import OBSTACLE_KINDS

        for name, kind in OBSTACLE_KINDS.items():  # each kind draws itself (geometry/obstacle_kinds.py)
            group = [o for o in scenario.obstacles if o.kind == name]
            if group:
                self.rec.log(f"world/obstacles/{name}", kind.rerun(rr, group), static=True)
        goals = np.asarray(scenario.robots.goal)[:, :2]
        self.rec.log("world/goals", rr.Points2D(goals, radii=0.08,
                                                labels=[f"goal {i}" for i in range(len(goals))]), static=True)
        if self.three_d:
            self.rec.log("world3d/goals", rr.Points3D(np.asarray(scenario.robots.goal), radii=0.08), static=True)

    def log(self, t: float, p: np.ndarray, min_h: tuple[float, float, float],
            extras: np.ndarray | None = None, colors: np.ndarray | None = None) -> None:
        """`extras`: (N, k) of the models' extra state, theta first (NaN for no heading);
        `colors`: (N, 3) the robots' colours (world/replay.py: their QP status)."""
        if t + 1e-12 < self.next_t:
            return
        self.next_t = t + 1.0 / RATE_HZ
        rr = self.rr
        self.rec.set_time("sim_time", duration=t)
        labels = [str(i) for i in range(len(p))]
        self.rec.log("world/robots", rr.Points2D(p[:, :2], radii=self.radius, colors=colors, labels=labels))
        if self.three_d:
            self.rec.log("world3d/robots", rr.Points3D(p, radii=self.radius, colors=colors, labels=labels))
        if extras is not None and extras.shape[1] and np.isfinite(extras[:, 0]).any():
            has = np.isfinite(extras[:, 0])
            theta = extras[has, 0]
            arrows = 2 * self.radius * np.stack([np.cos(theta), np.sin(theta)], axis=1)
            self.rec.log("world/headings", rr.Arrows2D(origins=p[has, :2], vectors=arrows))
        for name, value in zip(("min_h_robot", "min_h_obstacle", "min_h_wall"), min_h):
            if np.isfinite(value):
                self.rec.log(f"safety/{name}", rr.Scalars(value))

    def close(self) -> None:
        self.rec.flush()


def make_view(target: str | None, run_id: str, scenario: Scenario) -> RerunView | None:
    if not target or os.environ.get("RERUN", "").lower() == "off":
        return None
    return RerunView(target, run_id, scenario)
