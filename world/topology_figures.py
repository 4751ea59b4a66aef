"""fig4_topology.png: the active topology (agents/topology.py) at a few instants, drawn over the
trajectories; arrows point from a reference (leader or supervisor) to the robot that holds
its offset to it. The active graph at time t comes from the switches the world logged
(summary.json `topology_switches`) and the robots it counted dead (`dead_at_s`)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from hocbf_swarm.spec import Scenario


def beliefs_at(scenario: Scenario, switches: list[dict], t: float) -> dict[int, str]:
    """Each robot's active structure at time t, as labels (`leader_follower:1`, ...)."""
    f = scenario.formation
    kind = "hierarchical" if f.topology == "hierarchical" else "leader_follower"
    initial = f.initial_leader
    out = {i: f"{kind}:{initial}" for i in range(scenario.n_robots)}
    for s in sorted(switches, key=lambda s: s["t_s"]):
        if s["t_s"] <= t + 1e-9:
            out[s["robot"]] = s["to"]
    return out


def active_arcs(scenario: Scenario, switches: list[dict], dead_at: dict[str, float], t: float) -> list[tuple[int, int]]:
    """The arcs (reference, robot) active at time t among the robots alive then; the formation
    graph's edges (both ways) for robots under the distributed topology."""
    f = scenario.formation
    dead = {int(i) for i, td in dead_at.items() if td <= t + 1e-9}
    arcs = []
    for i, label in beliefs_at(scenario, switches, t).items():
        if i in dead:
            continue
        if label == "distributed":
            arcs += [(j, i) for a, b in f.edge_list() for j in ((b,) if a == i else (a,) if b == i else ())
                     if j not in dead]
            continue
        kind, code = label.split(":")
        ref = int(f.parents[i]) if kind == "hierarchical" else int(code)
        if ref >= 0 and ref != i and ref not in dead:
            arcs.append((ref, i))
    return arcs


def plot_topology(run_dir: Path, scenario: Scenario, t: np.ndarray, p: np.ndarray, save) -> None:
    import matplotlib.pyplot as plt

    summary = json.loads((Path(run_dir) / "summary.json").read_text())
    switches, dead_at = summary.get("topology_switches", []), summary.get("dead_at_s", {})
    moments = sorted({float(t[0]), *(float(s["t_s"]) for s in switches), *map(float, dead_at.values()),
                      float(t[-1])})
    if len(moments) < 4:
        moments = sorted({*moments, *np.linspace(float(t[0]), float(t[-1]), 4).tolist()})
    moments = moments[:: max(1, len(moments) // 4)][:4] + ([float(t[-1])] if moments[-1] != float(t[-1]) else [])
    n = p.shape[1]
    colours = plt.cm.tab10(np.arange(n) % 10)
    fig, axes = plt.subplots(1, len(moments), figsize=(4 * len(moments), 4.2), squeeze=False)
    for ax, tm in zip(axes[0], moments):
        k = int(np.clip(np.searchsorted(t, tm), 0, len(t) - 1))
        for i in range(n):
            ax.plot(p[:, i, 0], p[:, i, 1], color=colours[i], lw=0.8, alpha=0.35)
        dead = {int(i) for i, td in dead_at.items() if td <= tm + 1e-9}
        for j, i in active_arcs(scenario, switches, dead_at, tm):
            ax.annotate("", xy=p[k, i, :2], xytext=p[k, j, :2],
                        arrowprops={"arrowstyle": "->", "color": "0.25", "lw": 1.2})
        for i in range(n):
            ax.scatter(*p[k, i, :2], color=colours[i], s=55, zorder=3, marker="x" if i in dead else "o")
            ax.annotate(str(i), p[k, i, :2], textcoords="offset points", xytext=(4, 4), fontsize=8)
        lo, hi = np.asarray(scenario.workspace.lower), np.asarray(scenario.workspace.upper)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
        labels = sorted(set(beliefs_at(scenario, switches, tm)[i] for i in range(n) if i not in dead))
        ax.set_title(f"t = {tm:.2f} s\n{', '.join(labels)}", fontsize=9)
    fig.suptitle(f"Active topology ({scenario.formation.topology}); arrows: reference -> follower, x: dead")
    save(fig, "fig4_topology.png")


def mark_switches(ax, run_dir: Path) -> None:
    """Vertical lines on a time axis at each switch time and each death."""
    summary = json.loads((Path(run_dir) / "summary.json").read_text())
    times = sorted({float(s["t_s"]) for s in summary.get("topology_switches", [])})
    for k, ts in enumerate(times):
        ax.axvline(ts, color="tab:purple", ls=":", lw=1.2, label="topology switch" if k == 0 else None)
    for k, (i, td) in enumerate(sorted(summary.get("dead_at_s", {}).items())):
        ax.axvline(float(td), color="tab:red", ls="--", lw=1.0, label=f"robot {i} dead" if k < 3 else None)
