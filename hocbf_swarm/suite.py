"""`swarm sweep --suite NAME`: a named suite of scenarios x network conditions x configurations x seeds.

A suite lives in `scenarios/<NAME>/suite.toml` (see `scenarios/stress/suite.toml`): the
scenario names (files beside it), `seeds`, `[networks]` and `[configs]`, each a table of
named lists of `--set` items. Every combination is one complete `swarm run` in
`DIR/<scenario>/runs/<cell>/`, lockstep in process unless --set names a transport or realtime
(the processes' trajectories bit for bit; `--verify F` re-runs a fraction F of the cells over
processes and fails the suite if a trajectory differs); runs go `--jobs` at a time, resume like
`swarm sweep` (done cells are kept), and after every run `DIR/results.csv` / `.parquet` are rewritten with one
row per run (scenario, network, config, seed, any --grid keys, and the sweep's metrics).

At the end, per scenario, `DIR/<scenario>/results.csv` and `DIR/fig_<scenario>.png` (three
heatmaps over configuration x network: runs with a collision out of the seeds, goals
reached, min h_ij), and `DIR/stress_table.md`: per configuration, the table of scenario x
network with collisions and goals, plus the infeasible-QP rates.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hocbf_swarm.provenance import provenance
from hocbf_swarm.scenario import ScenarioError, builtin_path, load, read_file
from hocbf_swarm.sweep import (
    METRICS,
    _done,
    effective_modes,
    execute,
    parse_grid,
    report_reused,
    row_for,
    verify_cells,
    write_results,
)


@dataclass(frozen=True)
class Suite:
    name: str
    scenarios: tuple[str, ...]
    seeds: int
    networks: dict[str, tuple[str, ...]]
    configs: dict[str, tuple[str, ...]]


def _sets_table(data: Any, key: str, where: str) -> dict[str, tuple[str, ...]]:
    if not isinstance(data, dict) or not data:
        raise ScenarioError(f"{where}: [{key}] must be a table of named --set lists")
    out = {}
    for name, items in data.items():
        if not isinstance(items, list) or not all(isinstance(x, str) and "=" in x for x in items):
            raise ScenarioError(f"{where}: {key}.{name} must be a list of KEY=VALUE strings (got {items!r})")
        out[name] = tuple(items)
    return out


def load_suite(name: str) -> Suite:
    path = builtin_path(f"{name}/suite")
    if not path.exists():
        raise ScenarioError(f"--suite {name!r}: no scenarios/{name}/suite.toml")
    data = read_file(path)
    where = str(path)
    unknown = set(data) - {"scenarios", "seeds", "networks", "configs"}
    if unknown:
        raise ScenarioError(f"{where}: unknown keys {sorted(unknown)}")
    scenarios = data.get("scenarios")
    if not isinstance(scenarios, list) or not scenarios or not all(isinstance(x, str) for x in scenarios):
        raise ScenarioError(f"{where}: scenarios must be a list of scenario names (got {scenarios!r})")
    seeds = data.get("seeds", 1)
    if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
        raise ScenarioError(f"{where}: seeds must be an integer >= 1 (got {seeds!r})")
    return Suite(name, tuple(scenarios), seeds, _sets_table(data.get("networks"), "networks", where),
                 _sets_table(data.get("configs"), "configs", where))


def _choose(kind: str, wanted: list[str] | None, available: list[str]) -> list[str]:
    if not wanted:
        return available
    unknown = [w for w in wanted if w not in available]
    if unknown:
        raise ScenarioError(f"--{kind}: unknown {unknown}; this suite has {available}")
    return wanted


@dataclass(frozen=True)
class Cell:
    scenario: str  # the scenario's name inside the suite
    labels: dict[str, str]  # network, config, seed and --grid keys, as given
    sets: tuple[str, ...]

    @property
    def name(self) -> str:
        label = "_".join(f"{k.split('.')[-1]}-{v}" for k, v in self.labels.items())
        safe = "".join(c if c.isalnum() or c in "-_." else "-" for c in label)
        digest = hashlib.sha1(json.dumps([self.scenario, self.labels], sort_keys=True).encode()).hexdigest()[:6]
        return f"{safe[:80]}_{digest}"


def suite_cells(suite: Suite, scenarios: list[str] | None = None, networks: list[str] | None = None,
                configs: list[str] | None = None, seeds: int | None = None,
                grid_items: list[str] | None = None, sets: list[str] | None = None) -> list[Cell]:
    """Every combination, seeds innermost; `sets` are fixed overrides added to every cell."""
    grid = parse_grid(grid_items or [])
    cells = []
    for scenario in _choose("scenarios", scenarios, list(suite.scenarios)):
        for network, config, *values in itertools.product(
                _choose("networks", networks, list(suite.networks)), _choose("configs", configs, list(suite.configs)),
                *[v for _, v in grid]):
            for seed in range(seeds or suite.seeds):
                extra = [f"{k}={v}" for (k, _), v in zip(grid, values)]
                labels = {"network": network, "config": config, **{k: v for (k, _), v in zip(grid, values)},
                          "seed": str(seed)}
                cells.append(Cell(scenario, labels, (*suite.networks[network], *suite.configs[config], *extra,
                                                     *(sets or []), f"seed={seed}")))
    return cells


def run_suite(name: str, out: Path, jobs: int, scenarios: list[str] | None = None,
              networks: list[str] | None = None, configs: list[str] | None = None, seeds: int | None = None,
              grid_items: list[str] | None = None, sets: list[str] | None = None, verify: float = 0.0,
              executor: str = "local", scheduler: str | None = None) -> int:
    """Run a suite's cells, `jobs` at a time, in process unless `sets` name a transport or
    realtime (`suite_sets`); `verify` re-runs that fraction of them over processes and compares
    their trajectories (hocbf_swarm/sweep.verify_cells; a difference fails the suite)."""
    suite = load_suite(name)
    cells = suite_cells(suite, scenarios, networks, configs, seeds, grid_items, suite_sets(sets or []))
    # Every cell is valid before anything starts: a typo fails fast.
    resolved = [load(f"{name}/{cell.scenario}", list(cell.sets)) for cell in cells]
    # Swarms side by side share the CPUs: time.wait = "auto" must count all their processes.
    biggest = max(s.n_robots for s in resolved)
    if all(s.time.wait == "auto" for s in resolved) and not resolved[0].time.spins(jobs * (biggest + 1)):
        cells = [Cell(c.scenario, c.labels, (*c.sets, "time.wait=sleep")) for c in cells]
    out.mkdir(parents=True, exist_ok=True)
    # as sweep.json: how the cells really run, where, and from what code
    effective = effective_modes(resolved, seeds or suite.seeds)
    dirs = [out / c.scenario / "runs" / c.name for c in cells]
    pending = [(f"{name}/{c.scenario}", list(c.sets), d) for c, d in zip(cells, dirs) if not _done(d)]
    print(f"suite {name}: {len(cells)} runs ({len(cells) - len(pending)} already done), {jobs} at a time -> {out}",
          file=sys.stderr)
    waiting = {d for *_, d in pending}
    reused = report_reused(f"suite {name}", [d for d in dirs if d not in waiting])
    (out / "suite.json").write_text(json.dumps({"suite": name, "cells": len(cells),
                                                "scenarios": sorted({c.scenario for c in cells}),
                                                "effective": effective,
                                                "executor": {"name": executor, "scheduler": scheduler},
                                                "provenance": provenance(), "reused_runs": reused}, indent=2))
    print(f"suite {name}: cells run {' and '.join(effective['modes'])}", file=sys.stderr)

    def rows() -> list[dict[str, Any]]:
        named = ("network", "config")
        return [{"scenario": c.scenario,
                 **row_for({k: v for k, v in c.labels.items() if k not in named}, d,
                           {k: c.labels[k] for k in named})}
                for c, d in zip(cells, dirs) if (d / "summary.json").exists()]

    failed, interrupted = execute(pending, jobs, len(cells), lambda: write_results(rows(), out), executor, scheduler)
    if interrupted:
        return 130
    table = rows()
    write_results(table, out)
    figures = []
    for scenario in sorted({r["scenario"] for r in table}):
        mine = [r for r in table if r["scenario"] == scenario]
        (out / scenario).mkdir(exist_ok=True)
        write_results(mine, out / scenario)
        figures.append(plot_scenario(mine, scenario, out))
    markdown = stress_table(table)
    (out / "stress_table.md").write_text(markdown)
    print(markdown)
    print(f"results: {out / 'results.csv'}; tables: {out / 'stress_table.md'}; figures: "
          f"{', '.join(p.name for p in figures)}", file=sys.stderr)
    if verify > 0 and verify_cells([(f"{name}/{c.scenario}", list(c.sets), d) for c, d in zip(cells, dirs)],
                                   verify, jobs, out / "verify", executor, scheduler):
        return 1
    return 1 if failed else 0


def suite_sets(sets: list[str]) -> list[str]:
    """A suite's cells run lockstep in process (hocbf_swarm/inproc.py: the trajectories of the
    processes, bit for bit, without n + 1 processes per cell; `--verify F` re-checks a fraction
    over processes) unless the user's --set names a transport or realtime."""
    if any(item.startswith("time.transport=") or item.replace(" ", "") == "time.mode=realtime" for item in sets):
        return list(sets)
    return ["time.transport=inproc", *sets]


def _key(row: dict[str, Any]) -> str:
    """The row label of a table: the config, and any --grid values."""
    extra = [f"{k}={row[k]}" for k in row if k not in ("scenario", "network", "config", "seed", "cell")
             and k not in METRICS]
    return " ".join([str(row["config"]), *extra])


def aggregate(rows: list[dict[str, Any]]) -> dict[tuple[str, str, str], dict[str, float]]:
    """Per (scenario, config [grid], network): runs, runs with a collision, collision
    episodes, min h_ij, goals reached (fraction of robots), infeasible and backup QP steps
    (fraction of control steps)."""
    groups: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["scenario"], _key(r), r["network"]), []).append(r)
    out = {}
    for key, rs in groups.items():
        steps = sum(r.get("control_steps") or 0 for r in rs)
        goals = sum(r.get("goals_reached") or 0 for r in rs)
        robots = sum(r.get("robots") or 0 for r in rs)
        min_h = [r["min_h_robot"] for r in rs if r.get("min_h_robot") is not None]
        out[key] = {
            "runs": len(rs),
            "runs_colliding": sum(1 for r in rs if (r.get("collisions") or 0) > 0),
            "collisions": sum(r.get("collisions") or 0 for r in rs),
            "min_h_robot": min(min_h) if min_h else math.nan,
            "goals": goals / robots if robots else math.nan,
            "infeasible": sum(r.get("qp_infeasible_steps") or 0 for r in rs) / steps if steps else math.nan,
            "backup": sum(r.get("qp_backup_steps") or 0 for r in rs) / steps if steps else math.nan,
            "incomplete": sum(1 for r in rs if r.get("status") != "completed"),
        }
    return out


def stress_table(rows: list[dict[str, Any]]) -> str:
    """Markdown: per configuration, scenario x network cells "collisions / goals"."""
    agg = aggregate(rows)
    scenarios = sorted({k[0] for k in agg})
    configs = sorted({k[1] for k in agg})
    networks = list(dict.fromkeys(r["network"] for r in rows))
    lines = []
    for config in configs:
        lines += [f"### {config}", "",
                  "Each cell: runs with a collision / runs (collision episodes in all), goals reached; "
                  "min h_ij over the runs [m^2].", "",
                  "| scenario | " + " | ".join(networks) + " |", "|---" * (len(networks) + 1) + "|"]
        for scenario in scenarios:
            cells = []
            for network in networks:
                a = agg.get((scenario, config, network))
                if a is None:
                    cells.append("")
                    continue
                flag = "**" if a["runs_colliding"] else ""
                incomplete = f", {a['incomplete']} incomplete" if a["incomplete"] else ""
                cells.append(f"{flag}{a['runs_colliding']}/{a['runs']} ({a['collisions']}){flag}, "
                             f"{a['goals']:.0%}; {a['min_h_robot']:.3g}{incomplete}")
            lines.append(f"| {scenario} | " + " | ".join(cells) + " |")
        total = [a for k, a in agg.items() if k[1] == config]
        steps_note = (f"Infeasible QP steps: {np.nanmean([a['infeasible'] for a in total]):.2%} of control steps "
                      f"on average over the cells (max {np.nanmax([a['infeasible'] for a in total]):.2%}); "
                      f"backup steps (solver found nothing, braking met every row): "
                      f"{np.nanmean([a['backup'] for a in total]):.2%}.")
        lines += ["", steps_note, ""]
    return "\n".join(lines)


def plot_scenario(rows: list[dict[str, Any]], scenario: str, out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    agg = aggregate(rows)
    configs = sorted({k[1] for k in agg})
    networks = list(dict.fromkeys(r["network"] for r in rows))
    panels = [("runs with a collision", lambda a: a["runs_colliding"] / a["runs"], "Reds", (0, 1),
               lambda a: f"{a['runs_colliding']}/{a['runs']}"),
              ("goals reached", lambda a: a["goals"], "Greens", (0, 1), lambda a: f"{a['goals']:.0%}"),
              (r"min $h_{ij}$ [m$^2$]", lambda a: a["min_h_robot"], "RdYlGn", None,
               lambda a: f"{a['min_h_robot']:.2g}")]
    fig, axes = plt.subplots(1, 3, figsize=(4.2 * 3, 0.7 * len(configs) + 2.2), squeeze=False)
    for ax, (title, value, cmap, limits, text) in zip(axes[0], panels):
        grid = np.array([[value(agg[(scenario, c, n)]) if (scenario, c, n) in agg else np.nan for n in networks]
                         for c in configs], dtype=float)
        if limits is None:
            bound = max(float(np.nanmax(np.abs(grid))) if np.isfinite(grid).any() else 1.0, 1e-9)
            limits = (-bound, bound)  # zero, the safety boundary, in the middle of the colours
        ax.imshow(grid, cmap=cmap, vmin=limits[0], vmax=limits[1], aspect="auto")
        ax.set_xticks(range(len(networks)), networks, rotation=30, ha="right", fontsize=8)
        ax.set_yticks(range(len(configs)), configs if ax is axes[0][0] else [], fontsize=8)
        ax.set_title(title, fontsize=9)
        for yi, c in enumerate(configs):
            for xi, n in enumerate(networks):
                if (scenario, c, n) in agg:
                    ax.text(xi, yi, text(agg[(scenario, c, n)]), ha="center", va="center", fontsize=7)
    fig.suptitle(f"{scenario}: {len({r['seed'] for r in rows})} seeds per cell", fontsize=10)
    path = out / f"fig_{scenario}.png"
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path

