"""PNG figures of a run, after the thesis's Figs. 3.1-3.6, drawn from the run directory.

fig3_1_positions.png        initial (hollow) and final (filled) positions, obstacles, walls
fig3_2_trajectories.png     every robot's path, start to goal
fig3_3_min_h_robot.png      min_ij h_ij(t) on a symmetric-log scale, its minimum marked, h = 0 dashed
fig3_4_min_h_obstacle.png   min h_obs(t) over obstacles (and walls), the same way
fig3_5_goal_distance.png    ||p_i(t) - p_i^des|| per robot
fig3_6_control_effort.png   ||u_i(t)|| per robot, with u_max
With a [formation] (thesis Figs. 4.1-4.9):
fig4_formation_initial.png  initial formation with the formation graph's edges
fig4_formation_final.png    final formation with its edges, and the desired final slots
fig4_trajectories.png       trajectories with the formation drawn every few seconds
fig4_formation_error.png    max and RMS edge error ||p_i - p_j - delta_ij(t)|| vs time, with epsilon
                            (and the topology's switches and deaths, for a non-distributed topology)
fig4_topology.png           the active topology at a few instants (world/topology_figures.py)
Each figure is captioned with the scenario, the run directory, the network faults, the
estimator and the barrier. Plots are of the first two coordinates in 3-D. Robots with a
heading (robot models with theta, models/) get arrows along it: at the start and end in
fig3_1, along the path in fig3_2; for them fig3_6 shows ||y_i''||, the safety output's
acceleration (their inputs are wheel speeds or [v, omega], recorded as input_k).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; never a window
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from hocbf_swarm.geometry.obstacle_kinds import kind_of  # noqa: E402
from hocbf_swarm.spec import Scenario
from hocbf_swarm.world.recorder import load_safety, load_trajectories  # noqa: E402


def _workspace(ax, scenario: Scenario) -> None:
    lo, hi = scenario.workspace.lower, scenario.workspace.upper
    ax.add_patch(Rectangle(lo[:2], hi[0] - lo[0], hi[1] - lo[1], fill=False, lw=2.5, ec="0.3"))
    for o in scenario.obstacles:
        kind_of(o.kind).draw(ax, o)  # each kind draws itself (geometry/obstacle_kinds.py)
    pad = 0.3
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def faults_label(scenario: Scenario) -> str:
    """The network faults of a scenario in a few words ("no network faults" when clean)."""
    n = scenario.network
    parts = []
    if n.delay:
        parts.append(f"delay {n.delay * 1e3:g} ms" + (f" ± {n.jitter * 1e3:g} ms {n.jitter_distribution}"
                                                       if n.jitter else ""))
    if n.loss_model == "gilbert_elliott":
        parts.append(f"burst loss (GE p {n.ge_p:g}, r {n.ge_r:g})")
    elif n.loss:
        parts.append(f"loss {n.loss * 100:g} %")
    parts += [f"{name} {getattr(n, name) * 100:g} %" for name in ("duplicate", "reorder", "corrupt")
              if getattr(n, name)]
    if n.partitions:
        parts.append(f"{len(n.partitions)} partition{'s' if len(n.partitions) > 1 else ''}")
    if not parts:
        return "no network faults"
    return ", ".join(parts) + f" on {'+'.join(n.channels)}"


def caption(scenario: Scenario, run_dir: Path) -> str:
    """What every figure of a run says it shows: the scenario, the run and its faults."""
    return (f"{scenario.name} ({scenario.n_robots} robots, {scenario.time.mode}) | run {Path(run_dir).name} | "
            f"{faults_label(scenario)} | estimator {scenario.estimator}, barrier {scenario.control.barrier}")


def mark_minimum(ax, t, values, d_safe: float) -> None:
    """The minimum of a barrier series, annotated, on a symmetric-log scale that keeps the
    near-zero minimum visible beside values of several m²: linear within ±(d_safe/2)², the
    h of a pair at 1.12 d_safe, logarithmic beyond. h = 0 is contact at d_safe, dashed."""
    finite = np.isfinite(values)
    if not finite.any():
        return
    k = int(np.nanargmin(np.where(finite, values, np.inf)))
    low = float(values[k])
    ax.set_yscale("symlog", linthresh=max((d_safe / 2) ** 2, 1e-3))
    ax.plot(t[k], low, "v", color="crimson" if low < 0 else "black", ms=8, zorder=5)
    late = t[k] > t[0] + 0.6 * (t[-1] - t[0])  # the note goes left of a minimum near the end
    ax.annotate(f"min {low:.3g} m² at t = {t[k]:.2f} s" + (" (contact)" if low < 0 else ""),
                (t[k], low), textcoords="offset points", xytext=(-8 if late else 8, -14 if low < 0 else 8),
                ha="right" if late else "left", fontsize=8, color="crimson" if low < 0 else "black")


def text_colour_on(rgba) -> str:
    """Black or white, whichever reads on a cell of colour `rgba` (its relative luminance)."""
    r, g, b = (float(c) for c in rgba[:3])
    return "black" if 0.2126 * r + 0.7152 * g + 0.0722 * b > 0.45 else "white"


def _finish_time_axes(ax, ylabel: str) -> None:
    """The common dressing of every figure against time."""
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)


def _headings(ax, p: np.ndarray, theta: np.ndarray | None, colours, at: np.ndarray, length: float) -> None:
    """Arrows along each robot's heading theta at the time indices `at` (robots without a
    heading, theta NaN, get none)."""
    if theta is None:
        return
    for i in range(p.shape[1]):
        th = theta[at, i]
        if not np.isfinite(th).all():
            continue
        ax.quiver(p[at, i, 0], p[at, i, 1], np.cos(th), np.sin(th), color=colours[i], angles="xy",
                  scale_units="xy", scale=1.0 / length, width=0.006, zorder=4)


def plot_run(run_dir: Path, scenario: Scenario) -> list[Path]:
    """Write the six figures into run_dir and return their paths."""
    run_dir = Path(run_dir)
    traj = load_trajectories(run_dir)
    safety = load_safety(run_dir)
    t, p, u = traj["t"], traj["p"], traj["u"]
    theta = traj.get("theta")
    arrow = scenario.robots.d_safe
    n = p.shape[1]
    goals = np.asarray(scenario.robots.goal)
    colours = plt.cm.tab10(np.arange(n) % 10)
    paths = []
    label = caption(scenario, run_dir)

    def save(fig, name: str) -> None:
        path = run_dir / name
        fig.suptitle(label, fontsize=7, color="0.3")
        fig.tight_layout()
        fig.savefig(path, dpi=120)
        plt.close(fig)
        paths.append(path)

    fig, ax = plt.subplots(figsize=(6, 6))
    _workspace(ax, scenario)
    for i in range(n):
        ax.plot(*p[0, i, :2], "o", mfc="none", mec=colours[i], ms=10, mew=2)
        ax.plot(*p[-1, i, :2], "o", color=colours[i], ms=10, label=f"robot {i}")
        ax.plot(*goals[i, :2], "x", color=colours[i], ms=9, mew=2)
    _headings(ax, p, theta, colours, np.array([0, len(t) - 1]), arrow)
    ax.set_title("Initial (hollow) and final (filled) positions; goals x")
    ax.legend(loc="upper left", fontsize=8)
    save(fig, "fig3_1_positions.png")

    fig, ax = plt.subplots(figsize=(6, 6))
    _workspace(ax, scenario)
    for i in range(n):
        ax.plot(p[:, i, 0], p[:, i, 1], color=colours[i], lw=1.5, label=f"robot {i}")
        ax.plot(*p[0, i, :2], "o", mfc="none", mec=colours[i])
        ax.plot(*goals[i, :2], "x", color=colours[i], ms=9, mew=2)
    _headings(ax, p, theta, colours, np.linspace(0, len(t) - 1, 12).astype(int), arrow)
    ax.set_title("Trajectories" + (" (arrows: headings)" if theta is not None else ""))
    ax.legend(loc="upper left", fontsize=8)
    save(fig, "fig3_2_trajectories.png")

    for key, title, name in (
        ("min_h_robot", r"min$_{i<j}$ $h_{ij}(t)$ [m$^2$]", "fig3_3_min_h_robot.png"),
        ("min_h_obstacle", r"min $h_{obs}(t)$ [m$^2$]", "fig3_4_min_h_obstacle.png"),
    ):
        fig, ax = plt.subplots(figsize=(7, 3.5))
        values = safety[key]
        walls = key == "min_h_obstacle" and not np.all(np.isinf(safety["min_h_wall"]))
        if np.all(np.isinf(values)):
            ax.text(0.5, 0.5, "no obstacles: the walls only" if walls else "no such barrier in this scenario",
                    transform=ax.transAxes, ha="center", color="0.4")
        else:
            ax.plot(safety["t_s"], values, lw=1.5, label=key.replace("_", " "))
        if walls:
            ax.plot(safety["t_s"], safety["min_h_wall"], lw=1.2, alpha=0.7, label="min h wall")
            values = np.fmin(values, safety["min_h_wall"])
        mark_minimum(ax, np.asarray(safety["t_s"]), np.asarray(values, dtype=float),
                     scenario.robots.d_safe if key == "min_h_robot" else scenario.robots.r_safe)
        at = scenario.robots.d_safe if key == "min_h_robot" else scenario.robots.r_safe
        ax.axhline(0.0, ls="--", color="k", lw=1, label=f"h = 0: contact ({'d' if key == 'min_h_robot' else 'r'}"
                                                        f"_safe = {at:g} m)")
        _finish_time_axes(ax, title)
        save(fig, name)

    fig, ax = plt.subplots(figsize=(7, 3.5))
    for i in range(n):
        ax.plot(t, np.linalg.norm(p[:, i] - goals[i], axis=1), color=colours[i], label=f"robot {i}")
    ax.axhline(scenario.robots.goal_tolerance, ls=":", color="k", lw=1, label="goal tolerance")
    _finish_time_axes(ax, r"$\|p_i - p_i^{des}\|$ [m]")
    save(fig, "fig3_5_goal_distance.png")

    fig, ax = plt.subplots(figsize=(7, 3.5))
    for i in range(n):
        ax.plot(t, np.linalg.norm(u[:, i], axis=1), color=colours[i], lw=1, label=f"robot {i}")
    ax.axhline(scenario.robots.u_max, ls="--", color="k", lw=1, label=r"$u_{max}$")
    _finish_time_axes(ax, r"$\|u_i\|$ [m/s$^2$]" if theta is None else
                      r"$\|u_i\|$ (double integrators), $\|\ddot y_i\|$ (other models) [m/s$^2$]")
    save(fig, "fig3_6_control_effort.png")
    return paths


def plot_formation(run_dir: Path, scenario: Scenario, t_err: np.ndarray, errors: np.ndarray, scales=None) -> list[Path]:
    """The chapter-4 figures: formation with its graph, trajectories, edge errors."""
    from hocbf_swarm.geometry.formation import formation_slots

    run_dir = Path(run_dir)
    traj = load_trajectories(run_dir)
    t, p = traj["t"], traj["p"]
    n = p.shape[1]
    edges = scenario.formation.edge_list()
    colours = plt.cm.tab10(np.arange(n) % 10)
    paths = []

    def draw(ax, q, style="-", alpha=1.0):
        for i, j in edges:
            ax.plot([q[i, 0], q[j, 0]], [q[i, 1], q[j, 1]], style, color="0.4", lw=1, alpha=alpha)
        ax.scatter(q[:, 0], q[:, 1], c=colours, s=60, zorder=3, alpha=alpha)

    def save(fig, name):
        path = run_dir / name
        fig.tight_layout()
        fig.savefig(path, dpi=120)
        plt.close(fig)
        paths.append(path)

    for name, k, title in (("fig4_formation_initial.png", 0, "Initial formation"),
                           ("fig4_formation_final.png", -1, "Final formation")):
        fig, ax = plt.subplots(figsize=(6, 6))
        _workspace(ax, scenario)
        draw(ax, p[k])
        if k == -1:
            want = np.asarray(scenario.formation.centre_goal) + formation_slots(scenario.formation, float(t[-1]),
                                                                                scenario.dim)
            ax.scatter(want[:, 0], want[:, 1], marker="x", c="k", s=50, zorder=4, label="desired")
            ax.legend(fontsize=8)
        ax.set_title(title + " (formation graph edges)")
        save(fig, name)

    fig, ax = plt.subplots(figsize=(6, 6))
    _workspace(ax, scenario)
    for i in range(n):
        ax.plot(p[:, i, 0], p[:, i, 1], color=colours[i], lw=1.2)
    for k in np.linspace(0, len(t) - 1, 6).astype(int):
        draw(ax, p[k], "--", alpha=0.6)
    ax.set_title("Trajectories, formation every 1/5 of the run")
    save(fig, "fig4_trajectories.png")

    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(t_err, errors.max(axis=1), label="max over edges")
    ax.plot(t_err, np.sqrt(np.mean(errors**2, axis=1)), label="RMS over edges")
    ax.axhline(scenario.formation.tolerance, ls="--", color="k", lw=1, label=r"tolerance $\varepsilon$")
    if scenario.formation.topology != "distributed":
        from hocbf_swarm.world.topology_figures import mark_switches, plot_topology

        mark_switches(ax, run_dir)
    _finish_time_axes(ax, r"$\|p_i - p_j - \delta_{ij}(t)\|$ [m]")
    save(fig, "fig4_formation_error.png")
    if scenario.formation.topology != "distributed":
        plot_topology(run_dir, scenario, t, p, save)

    if scales is not None:
        achieved, desired = scales
        fig, ax = plt.subplots(figsize=(7, 3.5))
        ax.plot(t_err, achieved, label="achieved (best fit to the initial shape)")
        if any(x is not None for x in desired):
            ax.plot(t_err, [np.nan if x is None else x for x in desired], "--", label="desired (from the obstacles)")
        _finish_time_axes(ax, "formation scale s(t)")
        save(fig, "fig4_scale.png")
    return paths
