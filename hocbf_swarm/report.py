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
    path = out / "cells.csv"
    if stats:
        tmp = out / "cells.csv.tmp"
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


def load_rows(sweep_dir: Path) -> list[dict[str, Any]]:
    import pyarrow.parquet as pq

    return pq.read_table(sweep_dir / "results.parquet").to_pylist()


def plot_probability(stats: list[dict[str, Any]], out: Path) -> Path | None:
    """P(collision) per estimator over delay x loss, each cell labelled with its interval."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hocbf_swarm.world.figures import text_colour_on

    if not stats or "estimator" not in stats[0]:
        return None
    estimators = sorted({c["estimator"] for c in stats}, key=str)
    delays = sorted({c.get("network.delay") or 0.0 for c in stats})
    losses = sorted({c.get("network.loss") or 0.0 for c in stats})
    by = {(c["estimator"], c.get("network.delay") or 0.0, c.get("network.loss") or 0.0): c for c in stats}
    fig, axes = plt.subplots(1, len(estimators), figsize=(3.4 * len(estimators), 3.4), squeeze=False)
    for ax, est in zip(axes[0], estimators):
        grid = np.array([[by[(est, d, loss)]["p_collision"] if (est, d, loss) in by else np.nan for d in delays]
                         for loss in losses])
        im = ax.imshow(grid, origin="lower", cmap="Reds", vmin=0.0, vmax=1.0, aspect="auto")
        ax.set_xticks(range(len(delays)), [f"{d * 1e3:g}" for d in delays])
        ax.set_yticks(range(len(losses)), [f"{loss * 100:g}" for loss in losses])
        ax.set_xlabel("delay [ms]")
        ax.set_title(str(est))
        for (yi, xi), _ in np.ndenumerate(grid):
            c = by.get((est, delays[xi], losses[yi]))
            if c is not None:
                label = f"{c['p_collision']:.2f}\n[{c['p_collision_ci_low']:.2f},{c['p_collision_ci_high']:.2f}]"
                ax.text(xi, yi, label, ha="center", va="center", fontsize=6,
                        color=text_colour_on(im.cmap(im.norm(c["p_collision"]))))
    axes[0][0].set_ylabel("loss [%]")
    fig.colorbar(im, ax=axes[0].tolist(), shrink=0.8, label="P(collision), 95 % Wilson interval")
    fig.suptitle(sweep_caption(out), fontsize=8, color="0.3")
    path = out / "fig_collision_probability.png"
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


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
