"""`swarm sweep`: a grid of runs, several swarms side by side, one table row per run.

    swarm sweep [SCENARIO] --grid KEY=V1,V2,... [--grid ...] [--seeds N] [--jobs J] [--out DIR]

KEY is any dotted scenario key (`network.delay`, `network.loss`, `estimator`, `time.mode`,
`seed`, `control.gamma`, ...); values are what `--set KEY=VALUE` takes (`50ms`, `20%`).
Without --grid the default is the question this project exists for: network.delay =
0, 50, 100, 200 ms x network.loss = 0, 20, 50 % x the five estimators, on the
`swap_circle` scenario in lockstep time (deterministic and faster than real time), in process
(`time.transport = "inproc"`: bit-identical to the processes, `--verify F` re-checks).
With --seeds N every cell runs N seeds (every random draw of the faults, and the start
perturbation `robots.start_jitter`, 5 cm in the default sweep); `cells.csv` then gives per
cell the collision probability with a Wilson 95 % interval (hocbf_swarm/report.py).

Each cell is a complete `swarm run` in `DIR/runs/<cell>/` (its own processes, run id and
port, so cells run side by side). In-process cells (`time.transport = "inproc"`) run in a
pool of `--jobs` worker processes that each run many cells one after another, so a cell does
not pay an interpreter start and the imports (~0.5 s of a ~3.5 s cell); a worker is replaced
after WORKER_CELLS cells (hocbf_swarm/executors.py), so a leak in one run cannot grow without
bound. `--executor dask [--scheduler tcp://H:8786]` runs the cells on a Dask cluster instead,
their run directories gathered here. Every cell is claimed before it runs (`runs/<cell>.claim`),
so two sweeps on one directory never run the same cell. A cell whose run directory already
holds a completed summary is not run again: an interrupted sweep resumes where it stopped. After every cell
`DIR/results.csv` and `DIR/results.parquet` are rewritten (one row per run: the grid
values as resolved in the scenario, the seed, and the metrics), and at the end the figures:
per estimator, heatmaps of min_h_robot and of collisions over delay x loss, and min_h_robot
against delay at the smallest loss, one line per estimator.
"""

from __future__ import annotations

import csv
import hashlib
import itertools
import json
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from hocbf_swarm.executors import DaskExecutor, Job, LocalExecutor, run_claimed, run_logged
from hocbf_swarm.provenance import git_state, provenance
from hocbf_swarm.scenario import ScenarioError, load, load_tree

DEFAULT_SCENARIO = "swap_circle"
DEFAULT_GRID = [
    "network.delay=0ms,50ms,100ms,200ms",
    "network.loss=0%,20%,50%",
    "estimator=last,zero,split,robust,predict",
]
# In process (hocbf_swarm/inproc.py): the same trajectories as over processes (`--verify F` checks a
# fraction of the cells), without starting n + 1 processes per cell.
# The starts move by up to 5 cm per axis with the seed (robots.start_jitter): without it the
# seeds of a cell with no random network draws (no loss) would all be the same run.
DEFAULT_SETS = ["time.mode=lockstep", "time.transport=inproc", "robots.start_jitter=0.05"]
METRICS = ("status", "collisions", "robot_collisions", "min_h_robot", "min_h_obstacle", "min_h_wall",
           "violation_time_s", "control_steps", "qp_infeasible_steps", "qp_backup_steps", "goals_reached",
           "robots", "time_to_goal_max_s",
           "time_to_goal_mean_s", "u_hat_error_p50", "u_hat_error_p95", "share_loss_measured",
           "share_delay_ms_mean", "command_timeouts", "dead_robots", "formation_error_final",
           "formation_error_max", "formation_error_rms", "centre_goal_error", "trajectory_sha256", "wall_s",
           "speed_x", "health", "health_reasons")


def parse_grid(items: list[str]) -> list[tuple[str, list[str]]]:
    grid = []
    for item in items:
        key, sep, values = item.partition("=")
        if not sep or not key.strip() or not values.strip():
            raise ScenarioError(f"--grid {item!r}: expected KEY=V1,V2,...")
        grid.append((key.strip(), [v.strip() for v in values.split(",") if v.strip()]))
    keys = [k for k, _ in grid]
    if len(set(keys)) != len(keys):
        raise ScenarioError(f"--grid: a key appears twice in {keys}")
    return grid


def cells(grid: list[tuple[str, list[str]]], seeds: int) -> list[dict[str, str]]:
    if "seed" not in [k for k, _ in grid]:
        grid = grid + [("seed", [str(s) for s in range(seeds)])]
    keys = [k for k, _ in grid]
    return [dict(zip(keys, combo)) for combo in itertools.product(*[v for _, v in grid])]


def cell_name(cell: dict[str, str]) -> str:
    label = "_".join(f"{k.split('.')[-1]}-{v}" for k, v in cell.items())
    safe = "".join(c if c.isalnum() or c in "-_." else "-" for c in label)
    digest = hashlib.sha1(json.dumps(cell, sort_keys=True).encode()).hexdigest()[:6]
    return f"{safe[:80]}_{digest}"


def _dotted(data: Any, key: str) -> Any:
    for part in key.split("."):
        data = data[int(part)] if isinstance(data, list) else data.get(part)
    return data


def row_for(cell: dict[str, str], run_dir: Path, named: dict[str, str] | None = None) -> dict[str, Any]:
    """One table row: the cell's dotted keys as the run resolved them, `named` labels as
    given (a suite's network and config), then the metrics of the run's summary."""
    summary = json.loads((run_dir / "summary.json").read_text())
    scenario = json.loads((run_dir / "scenario.json").read_text())
    row: dict[str, Any] = {"cell": run_dir.name, **(named or {})}
    for key in cell:
        row[key] = _dotted(scenario, key)
    times = [t for t in summary.get("time_to_goal_s", []) if t is not None]
    share = summary.get("network", {}).get("share", {})
    derived = {
        "time_to_goal_max_s": max(times) if times and len(times) == summary.get("robots") else None,
        "time_to_goal_mean_s": float(np.mean(times)) if times else None,
        "u_hat_error_p50": summary.get("u_hat_error", {}).get("p50"),
        "u_hat_error_p95": summary.get("u_hat_error", {}).get("p95"),
        "share_loss_measured": share.get("loss_measured"),
        "share_delay_ms_mean": share.get("delay_ms_mean"),
        "command_timeouts": sum(summary.get("command_timeouts", [])),
        "control_steps": sum(summary.get("commands_received", [])),
        "dead_robots": len(summary.get("dead_robots", [])),
        # world/health.py: a degraded run's numbers are not the scenario's alone (a summary
        # from before the health block has none: None)
        "health": (summary.get("health") or {}).get("verdict"),
        "health_reasons": "; ".join((summary.get("health") or {}).get("reasons", [])) or None,
    }
    for metric in METRICS:
        row[metric] = derived[metric] if metric in derived else summary.get(metric)
    return row


def write_results(rows: list[dict[str, Any]], out: Path) -> None:
    import pyarrow as pa

    from hocbf_swarm.world.recorder import temporary_name, write_table_atomic

    if not rows:
        return
    columns = list(rows[0])
    tmp = temporary_name(out / "results.csv")  # two sweeps on one directory each write their own
    with open(tmp, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns)
        writer.writeheader()
        writer.writerows(rows)
    os.replace(tmp, out / "results.csv")
    write_table_atomic(pa.Table.from_pylist(_one_type_per_column(rows)), out / "results.parquet")


def _one_type_per_column(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Rows whose columns each hold one type: a grid key that mixes numbers and words
    (`--grid control.margin=0.02,auto`, `world.command_lease_s=0.25,auto`) becomes a column of
    strings ("0.02", "auto"), as the CSV has it; Parquet cannot hold both in one column."""
    mixed = {key for key in rows[0]
             if any(isinstance(r.get(key), str) for r in rows)
             and any(isinstance(r.get(key), (int, float)) and not isinstance(r.get(key), bool) for r in rows)}
    if not mixed:
        return rows
    return [{k: (str(v) if k in mixed and v is not None else v) for k, v in r.items()} for r in rows]


def cell_sets(sets: list[str]) -> list[str]:
    """A cell's sets: no figures and no rerun recording of its own (`swarm plot RUN_DIR` and
    `swarm rerun RUN_DIR` make them later) unless the sets ask for them."""
    for key in ("world.figures", "world.recording"):
        if not any(item.startswith(key + "=") for item in sets):
            sets = [f"{key}=false", *sets]
    return sets


def run_one(scenario: str, sets: list[str], run_dir: Path) -> int:
    """One complete `swarm run` of a cell, its output in <run_dir>.log beside it (`cell_sets`)."""
    args = [sys.executable, "-m", "hocbf_swarm", "run", scenario, "--out", str(run_dir), "--quiet"]
    sets = cell_sets(sets)
    for item in sets:
        args += ["--set", item]
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    with open(run_dir.parent / f"{run_dir.name}.log", "w") as log:
        return subprocess.run(args, stdout=log, stderr=subprocess.STDOUT).returncode


def run_one_here(scenario: str, sets: list[str], run_dir: Path) -> int:
    """run_one in this process (a pool worker): for an in-process cell, the same run as
    `swarm run` would make, its output in <run_dir>.log (hocbf_swarm/executors.run_logged)."""
    return run_logged(lambda: load(scenario, cell_sets(sets)), run_dir)


def make_executor(pending: list[Job], jobs: int, executor: str = "local", scheduler: str | None = None):
    """`--executor local` (default): in-process cells in `jobs` worker processes, threads that
    each start a `swarm run` otherwise; `--executor dask`: the cluster at `scheduler`, or a
    local one of `jobs` workers (hocbf_swarm/executors.py)."""
    if executor == "dask":
        return DaskExecutor(scheduler, jobs)
    try:
        in_process = bool(pending) and all(load(scenario, sets).time.transport == "inproc"
                                           for scenario, sets, _ in pending)
    except ScenarioError:  # the cell's own run reports it
        in_process = False
    return LocalExecutor(jobs, in_process, run_one_here if in_process else run_one)


def execute(pending: list[Job], jobs: int, total: int, on_done: Callable[[], None], executor: str = "local",
            scheduler: str | None = None) -> tuple[int, bool]:
    """Run (scenario, sets, run_dir) jobs, `jobs` side by side (or on a Dask cluster), each
    claimed first, with a progress line per run (of `total`, the runs already done included).
    Returns (failed runs, interrupted)."""
    if not pending:
        return 0, False
    return run_claimed(pending, make_executor(pending, jobs, executor, scheduler), total, on_done, _done)


def reused_from_other_code(done: list[Path]) -> dict[str, int]:
    """Of the runs already done in `done`, those made by other code than this checkout's: a
    label of that code -> how many. A resumed sweep reuses them as they are, so it must say
    so (its sweep.json's provenance is this invocation's). Uncommitted changes on either
    side count as other code: what they were is not known."""
    here = git_state()
    other: dict[str, int] = {}
    for run_dir in done:
        try:
            git = (json.loads((run_dir / "summary.json").read_text()).get("provenance") or {}).get("git")
        except (OSError, json.JSONDecodeError):
            git = None
        if git and here and git.get("commit") == here.get("commit") and not git.get("dirty") and not here.get("dirty"):
            continue
        label = ("unknown code" if not git or not git.get("commit")
                 else f"commit {git['commit'][:12]}{' with uncommitted changes' if git.get('dirty') else ''}")
        other[label] = other.get(label, 0) + 1
    return other


def report_reused(kind: str, done: list[Path]) -> dict[str, Any]:
    """Print what `reused_from_other_code` finds (stderr) and return it for sweep.json."""
    other = reused_from_other_code(done)
    if other:
        print(f"{kind}: {sum(other.values())} of the {len(done)} runs already done were made by other code than "
              f"this checkout ({'; '.join(f'{n} at {label}' for label, n in sorted(other.items()))}): their results "
              "are reused as they are; a new --out runs them again", file=sys.stderr)
    return {"done": len(done), "other_code": other}


def _done(run_dir: Path) -> bool:
    try:
        return json.loads((run_dir / "summary.json").read_text()).get("status") == "completed"
    except (OSError, json.JSONDecodeError):
        return False


def effective_modes(resolved: list, seeds: int) -> dict[str, Any]:
    """How the cells really run, from their resolved scenarios (printed at the start and kept
    in sweep.json): time mode and transport ("lockstep in process", "realtime over
    processes"), the seeds, the start jitter."""
    def mode(s) -> str:
        where = "in process" if s.time.transport == "inproc" else "over processes"
        return f"{s.time.mode} {where}"

    return {"modes": sorted({mode(s) for s in resolved}), "seeds": seeds,
            "start_jitter_m": sorted({float(s.robots.start_jitter) for s in resolved})}


def sweep_sets(scenario: str, sets: list[str]) -> list[str]:
    """The sweep's defaults under the user's --set (and --grid, applied later): lockstep in process,
    and the 5 cm start jitter unless the scenario file or --set gives one of its own."""
    own = load_tree(scenario, []).get("robots", {}).get("start_jitter", 0)
    if any(item.startswith("robots.start_jitter=") for item in sets) or (
            isinstance(own, (int, float)) and not isinstance(own, bool) and own > 0):
        return [*(item for item in DEFAULT_SETS if not item.startswith("robots.start_jitter=")), *sets]
    return [*DEFAULT_SETS, *sets]


def run_sweep(scenario: str | None, grid_items: list[str], seeds: int, jobs: int, out: Path,
              sets: list[str], verify: float = 0.0, executor: str = "local", scheduler: str | None = None) -> int:
    scenario = scenario or DEFAULT_SCENARIO
    grid = parse_grid(grid_items or DEFAULT_GRID)
    sets = sweep_sets(scenario, sets)
    todo = cells(grid, seeds)
    # Validate every cell's scenario before starting anything: a typo fails fast.
    resolved = [load(scenario, [*sets, *(f"{k}={v}" for k, v in cell.items())]) for cell in todo]
    if seeds > 1 and any(s.robots.start_jitter == 0 for s in resolved):
        print("note: robots.start_jitter = 0, so the seeds of a cell move only the network's random draws; "
              "a cell without random faults repeats one run (set robots.start_jitter to vary the starts)",
              file=sys.stderr)
    # Swarms side by side share the CPUs: time.wait = "auto" must count all their processes.
    biggest = max(s.n_robots for s in resolved)
    if all(s.time.wait == "auto" for s in resolved) and not resolved[0].time.spins(jobs * (biggest + 1)):
        sets = [*sets, "time.wait=sleep"]
    out.mkdir(parents=True, exist_ok=True)
    (out / "runs").mkdir(exist_ok=True)
    effective = effective_modes(resolved, seeds)
    dirs = [out / "runs" / cell_name(c) for c in todo]
    pending = [(scenario, [*sets, *(f"{k}={v}" for k, v in c.items())], d)
               for c, d in zip(todo, dirs) if not _done(d)]
    print(f"sweep: {len(todo)} runs of {scenario} ({len(todo) - len(pending)} already done), "
          f"{jobs} at a time -> {out}", file=sys.stderr)
    waiting = {d for *_, d in pending}
    reused = report_reused("sweep", [d for d in dirs if d not in waiting])
    (out / "sweep.json").write_text(json.dumps({"scenario": scenario, "grid": grid, "seeds": seeds,
                                                "sets": sets, "cells": len(todo), "effective": effective,
                                                "executor": {"name": executor, "scheduler": scheduler},
                                                "provenance": provenance(), "reused_runs": reused}, indent=2))
    print(f"sweep: cells run {' and '.join(effective['modes'])}; seeds 0..{seeds - 1}; start jitter "
          f"{', '.join(f'{j:g}' for j in effective['start_jitter_m'])} m", file=sys.stderr)

    def save() -> None:
        write_results([row_for(c, d) for c, d in zip(todo, dirs) if (d / "summary.json").exists()], out)

    failed, interrupted = execute(pending, jobs, len(todo), save, executor, scheduler)
    if interrupted:
        return 130
    rows = [row_for(c, d) for c, d in zip(todo, dirs) if (d / "summary.json").exists()]
    write_results(rows, out)
    figures = plot_sweep(rows, out, [k for k, _ in grid])
    print_table(rows)
    from hocbf_swarm.report import cell_stats, plot_probability, print_cells, write_cells

    keys = [k for k, _ in grid if k != "seed"]
    stats = cell_stats(rows, keys)
    write_cells(stats, out)
    prob = plot_probability(stats, out, keys)
    figures = figures + ([prob] if prob else [])
    print(f"per cell, over {seeds} seed(s) (cells.csv; `swarm report {out}` redraws):")
    print_cells(stats, keys)
    print(f"results: {out / 'results.csv'}, {out / 'results.parquet'}; figures: "
          f"{', '.join(p.name for p in figures)}", file=sys.stderr)
    if verify > 0:
        jobs_ = [(scenario, [*sets, *(f"{k}={v}" for k, v in c.items())], d) for c, d in zip(todo, dirs)]
        differing = verify_cells(jobs_, verify, jobs, out / "verify", executor, scheduler)
        if differing:
            return 1
    return 1 if failed else 0


VERIFY_SEED = 0  # which cells --verify picks: fixed, so a verification can be repeated


def verify_cells(jobs_: list[tuple[str, list[str], Path]], fraction: float, jobs: int, out: Path,
                 executor: str = "local", scheduler: str | None = None) -> int:
    """Re-run a random fraction of the cells over processes (time.transport=zenoh, lockstep)
    into `out`, and compare each trajectory_sha256 with the cell's own. Returns the number of
    cells whose trajectories differ (a missing or failed re-run counts as differing)."""
    done = [j for j in jobs_ if _done(j[2])]
    if not done:
        return 0
    rng = np.random.default_rng(VERIFY_SEED)
    count = max(1, int(round(fraction * len(done))))
    picked = [done[k] for k in sorted(rng.choice(len(done), size=min(count, len(done)), replace=False))]
    again = [(scenario, [*sets, "time.transport=zenoh"], out / d.name) for scenario, sets, d in picked]
    print(f"verify: re-running {len(again)} of {len(done)} cells over processes -> {out}", file=sys.stderr)
    execute([j for j in again if not _done(j[2])], jobs, len(again), lambda: None, executor, scheduler)
    differing = 0
    for (_, _, original), (_, _, rerun) in zip(picked, again):
        a = json.loads((original / "summary.json").read_text()).get("trajectory_sha256")
        b = json.loads((rerun / "summary.json").read_text()).get("trajectory_sha256") if _done(rerun) else None
        same = a is not None and a == b
        differing += not same
        print(f"  {original.name[:60]:60s} {'same' if same else 'DIFFERENT'}  {str(a)[:12]} {str(b)[:12]}",
              file=sys.stderr)
    print(f"verify: {len(picked) - differing} of {len(picked)} cells gave the same trajectory over processes",
          file=sys.stderr)
    return differing


def plot_sweep(rows: list[dict[str, Any]], out: Path, keys: list[str] | None = None) -> list[Path]:
    """Heatmaps of min h and collisions over the grid's axes, and min h against the first axis
    (hocbf_swarm/sweep_figures.py); `keys`: the grid's keys (default: from sweep.json)."""
    from hocbf_swarm.report import figure_keys, sweep_caption
    from hocbf_swarm.sweep_figures import cell_means, choose_layout, heatmaps, min_h_lines

    if not rows:
        return []
    layout = choose_layout(rows, figure_keys(out, keys))
    caption = sweep_caption(out)
    paths = []
    for metric, cmap in (("min_h_robot", "RdYlGn"), ("collisions", "Reds")):
        means = cell_means(rows, layout, metric)
        bound = max((abs(v) for v in means.values()), default=1.0) or 1e-9
        # min h: zero (the safety boundary) in the middle of the colours
        lo, hi = (-bound, bound) if metric == "min_h_robot" else (None, None)
        paths.append(heatmaps(means, rows, layout, out, f"fig_heatmap_{metric}.png", metric, cmap, caption, lo, hi))
    return paths + [min_h_lines(rows, layout, out, caption)]


def print_table(rows: list[dict[str, Any]]) -> None:
    keys = [k for k in rows[0] if k not in METRICS and k != "cell"] if rows else []
    shown = ("collisions", "min_h_robot", "violation_time_s", "goals_reached", "u_hat_error_p95",
             "share_loss_measured", "health")
    header = keys + list(shown)
    print(" | ".join(f"{h:>14s}" for h in header))
    for r in rows:
        cells_ = []
        for h in header:
            v = r.get(h)
            cells_.append(f"{v:14.4g}" if isinstance(v, float) else f"{str(v):>14s}")
        print(" | ".join(cells_))
