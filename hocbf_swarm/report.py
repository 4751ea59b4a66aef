"""Statistics over a sweep's seeds, per cell: `swarm report SWEEP_DIR`, and the end of every
`swarm sweep`.

One run is one sample of a chaotic system; a cell (every grid value but the seed) is the
unit of a robustness claim. Per cell: the runs, the runs with a collision, the collision
probability with its Wilson 95 % score interval (sound at 0 of n and n of n, where the
normal approximation is not), min h_ij over the runs (5 % and 50 % quantiles and the least),
and the share of robot-goals reached. A cell with runs whose health verdict is `degraded`
(world/health.py: a loaded host, refused messages, lost statistics) is flagged in the table
(`degraded_runs`, and `DEGRADED k/n` on its line): its numbers are not the scenario's alone.
`cells.csv` holds the table; the figures redraw from `results.parquet` without re-running anything.
"""

from __future__ import annotations

import csv
import json
import math
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np

from hocbf_swarm.provenance import describe

Z_95 = 1.959963984540054  # the standard normal's 97.5 % quantile


def wilson(k: int, n: int, z: float = Z_95) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion k/n."""
    if n == 0:
        return 0.0, 1.0
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def cell_stats(rows: list[dict[str, Any]], keys: list[str]) -> list[dict[str, Any]]:
    """Rows grouped by `keys` (the grid without the seed), in first-seen order."""
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault(tuple(r.get(k) for k in keys), []).append(r)
    out = []
    for values, rs in groups.items():
        n = len(rs)
        colliding = sum(1 for r in rs if (r.get("collisions") or 0) > 0)
        lo, hi = wilson(colliding, n)
        h = np.array([r["min_h_robot"] for r in rs if r.get("min_h_robot") is not None], dtype=float)
        goals = sum(r.get("goals_reached") or 0 for r in rs)
        robots = sum(r.get("robots") or 0 for r in rs)
        out.append({**dict(zip(keys, values)), "runs": n, "colliding_runs": colliding,
                    "p_collision": colliding / n, "p_collision_ci_low": lo, "p_collision_ci_high": hi,
                    "min_h_robot_p05": float(np.quantile(h, 0.05)) if len(h) else None,
                    "min_h_robot_p50": float(np.quantile(h, 0.5)) if len(h) else None,
                    "min_h_robot_min": float(h.min()) if len(h) else None,
                    "goals_rate": goals / robots if robots else None,
                    "incomplete_runs": sum(1 for r in rs if r.get("status") != "completed"),
                    "degraded_runs": sum(1 for r in rs if r.get("health") == "degraded")})
    return out


def write_cells(stats: list[dict[str, Any]], out: Path) -> Path:
    from hocbf_swarm.world.recorder import temporary_name

    path = out / "cells.csv"
    if stats:
        tmp = temporary_name(path)
        with open(tmp, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(stats[0]))
            writer.writeheader()
            writer.writerows(stats)
        os.replace(tmp, path)
    return path


def print_cells(stats: list[dict[str, Any]], keys: list[str], stream=sys.stdout) -> None:
    header = [*keys, "runs", "P(collision) [95% CI]", "min h p05", "min h p50", "goals", "health"]
    print(" | ".join(f"{h:>14s}" for h in header), file=stream)
    for c in stats:
        ci = f"{c['p_collision']:.2f} [{c['p_collision_ci_low']:.2f}, {c['p_collision_ci_high']:.2f}]"
        fmt = lambda v: "" if v is None else f"{v:.4g}"  # noqa: E731
        cells_ = [*(str(c[k]) for k in keys), str(c["runs"]), ci, fmt(c["min_h_robot_p05"]),
                  fmt(c["min_h_robot_p50"]), fmt(c["goals_rate"]),
                  f"DEGRADED {c['degraded_runs']}/{c['runs']}" if c.get("degraded_runs") else "ok"]
        print(" | ".join(f"{v:>14s}" for v in cells_), file=stream)
    flagged = sum(1 for c in stats if c.get("degraded_runs"))
    if flagged:
        print(f"{flagged} of {len(stats)} cells hold degraded runs (their summary.json 'health' says why): "
              "their statistics are not the scenario's alone", file=stream)


def grid_keys(sweep_dir: Path) -> list[str]:
    meta = json.loads((sweep_dir / "sweep.json").read_text())
    return [k for k, _ in meta["grid"] if k != "seed"]


def figure_keys(sweep_dir: Path, keys: list[str] | None) -> list[str]:
    """The keys a sweep's figures are drawn over: `keys` if given, else its grid's (sweep.json),
    else the default sweep's (hocbf_swarm/sweep_figures.py)."""
    from hocbf_swarm.sweep_figures import DEFAULT_KEYS

    if keys is not None:
        return keys
    return grid_keys(sweep_dir) if (Path(sweep_dir) / "sweep.json").exists() else DEFAULT_KEYS


def load_rows(sweep_dir: Path) -> list[dict[str, Any]]:
    import pyarrow.parquet as pq

    return pq.read_table(sweep_dir / "results.parquet").to_pylist()


def plot_probability(stats: list[dict[str, Any]], out: Path, keys: list[str] | None = None) -> Path | None:
    """P(collision) over the grid's axes (hocbf_swarm/sweep_figures.py), each cell labelled with
    its 95 % Wilson interval; `keys`: the grid's keys (default: from sweep.json)."""
    from hocbf_swarm.sweep_figures import Layout, axis_label, choose_layout, heatmaps, tick, values_of

    if not stats:
        return None
    layout = choose_layout(stats, figure_keys(out, keys))
    caption = sweep_caption(out)
    if layout.averaged:  # a probability per cell is not averaged: the figure shows one slice
        first = {k: values_of(stats, k)[0] for k in layout.averaged}
        stats = [c for c in stats if all(c.get(k) == v for k, v in first.items())]
        caption += " | at " + ", ".join(f"{axis_label(k)} = {tick(k, v)}" for k, v in first.items())
        layout = Layout(layout.x, layout.y, layout.facet, ())
    cells = {tuple(c.get(k) if k is not None else None for k in (layout.facet, layout.x, layout.y)):
             {"value": c["p_collision"], "low": c["p_collision_ci_low"], "high": c["p_collision_ci_high"]}
             for c in stats}
    return heatmaps(cells, stats, layout, out, "fig_collision_probability.png",
                    "P(collision), 95 % Wilson interval", "Reds", caption, 0.0, 1.0,
                    text=lambda _, c: f"{c['value']:.2f}\n[{c['low']:.2f},{c['high']:.2f}]")


def sweep_caption(sweep_dir: Path) -> str:
    """What a sweep's figures show: its scenario, how its cells ran, its seeds and fixed sets
    (from sweep.json; the directory's name when there is none)."""
    meta = Path(sweep_dir) / "sweep.json"
    if not meta.exists():
        return f"sweep {Path(sweep_dir).name}"
    info = json.loads(meta.read_text())
    modes = " and ".join((info.get("effective") or {}).get("modes", []))
    sets = ", ".join(info.get("sets") or []) or "no fixed sets"
    return (f"sweep {Path(sweep_dir).name}: {info.get('scenario')}, {info.get('cells')} runs"
            f"{', ' + modes if modes else ''}, {info.get('seeds')} seeds | {sets}")


def report(sweep_dir: Path, stream=sys.stdout) -> int:
    """`swarm report SWEEP_DIR`: the per-cell table and the figures, from the results alone."""
    from hocbf_swarm.sweep import plot_sweep

    sweep_dir = Path(sweep_dir)
    if not (sweep_dir / "results.parquet").exists():
        print(f"error: {sweep_dir} has no results.parquet (is it a sweep directory?)", file=sys.stderr)
        return 2
    rows = load_rows(sweep_dir)
    keys = grid_keys(sweep_dir)
    meta = sweep_dir / "sweep.json"
    block = json.loads(meta.read_text()).get("provenance") if meta.exists() else None
    for line in describe(block) if block else ["provenance: not recorded (a sweep from before it was)"]:
        print(line, file=stream)
    stats = cell_stats(rows, keys)
    write_cells(stats, sweep_dir)
    print_cells(stats, keys, stream)
    figures = plot_sweep(rows, sweep_dir)
    prob = plot_probability(stats, sweep_dir)
    names = [p.name for p in figures] + ([prob.name] if prob else [])
    print(f"{len(rows)} runs in {len(stats)} cells; cells.csv and {', '.join(names)} in {sweep_dir}", file=sys.stderr)
    return 0
