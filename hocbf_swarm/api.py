"""The Python API: a run or a sweep from a user's own code and own tests.

    import hocbf_swarm

    result = hocbf_swarm.run("swap_circle", {"network.delay": "100ms", "network.loss": "30%"})
    assert result.completed and result.collisions == 0
    table = result.timeseries()            # the time series as a pyarrow Table

`run` takes a built-in scenario's name, a scenario file (TOML, or a run's scenario.json) or a
`Scenario` object, with overrides as `--set` takes them ("key=value" strings) or as a mapping
{dotted key: value}. Over processes (time.transport = "zenoh", the default) it starts the world
and one process per robot, as `swarm run` does, and waits for them; in process (`transport=
"inproc"`, lockstep only) it runs the same node code here. Either way it leaves no signal
handler and no child process behind: Ctrl-C stops the run (its directory says "interrupted")
and is raised again as KeyboardInterrupt, so a pytest still stops on it.

`sweep` runs a grid of such runs (hocbf_swarm/sweep.py) and returns its table.
"""

from __future__ import annotations

import copy
import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hocbf_swarm.spec import Scenario
from hocbf_swarm.spec.files import apply_overrides, load_tree

Overrides = Sequence[str] | Mapping[str, Any]


@dataclass(frozen=True)
class RunResult:
    """What a run left: its directory, the launcher's exit code, and summary.json's verdict
    (the full dict in `summary`; docs/outputs.md lists its keys)."""

    run_dir: Path
    exit_code: int
    summary: dict[str, Any] = field(repr=False)

    @property
    def status(self) -> str:
        """completed, interrupted, failed, robots_missing or crashed."""
        return str(self.summary.get("status"))

    @property
    def completed(self) -> bool:
        return self.status == "completed" and self.exit_code == 0

    @property
    def collisions(self) -> int:
        return int(self.summary.get("collisions", 0))

    @property
    def min_h_robot(self) -> float | None:
        """min over the run of h_ij = ||p_i - p_j||^2 - d_safe^2 on the true states (m^2)."""
        return self.summary.get("min_h_robot")

    @property
    def min_h_obstacle(self) -> float | None:
        return self.summary.get("min_h_obstacle")

    @property
    def min_distance_robot_m(self) -> float | None:
        return self.summary.get("min_distance_robot_m")

    @property
    def goals_reached(self) -> int:
        return int(self.summary.get("goals_reached", 0))

    @property
    def robots(self) -> int:
        return int(self.summary.get("robots", 0))

    @property
    def qp_infeasible_steps(self) -> int:
        return int(self.summary.get("qp_infeasible_steps", 0))

    @property
    def trajectory_sha256(self) -> str | None:
        return self.summary.get("trajectory_sha256")

    @property
    def u_hat_error(self) -> dict[str, Any]:
        """samples, p50, p95, max of ||u_j - u_hat_j|| (m/s^2): how wrong (3.41)'s estimates were."""
        return dict(self.summary.get("u_hat_error", {}))

    @property
    def health(self) -> dict[str, Any]:
        """The run's health block (world/health.py): `verdict` ("ok", "degraded", or "pending"
        while it runs), `reasons`, and what was measured (clock slip, braking for silence,
        refused messages, ...)."""
        return dict(self.summary.get("health", {}))

    @property
    def degraded(self) -> bool:
        """Whether the run's numbers are not the scenario's alone (a loaded host, refused
        messages, lost statistics: `health["reasons"]`)."""
        return self.health.get("verdict") == "degraded"

    @property
    def network(self) -> dict[str, Any]:
        """Per channel: sent, received, dropped, measured loss and delay."""
        return dict(self.summary.get("network", {}))

    @property
    def pids(self) -> list[int]:
        """Every process of the run (the world's first)."""
        return [int(p["pid"]) for p in self.summary.get("processes", []) if p.get("pid") is not None]

    def timeseries(self):
        """One row per (physics step, robot): step, t_s, robot, p_*, v_*, u_*, qp_status, braked."""
        return _table(self.run_dir / "timeseries")

    def safety(self):
        """One row per physics step: min_h_robot, min_h_obstacle, min_h_wall."""
        return _table(self.run_dir / "safety")

    def assumptions(self):
        """One row per (actuation, neighbour): t_s, robot, neighbour, u_hat_error, age_s."""
        return _table(self.run_dir / "assumptions")

    @classmethod
    def from_dir(cls, run_dir: Path | str, exit_code: int = 0) -> RunResult:
        run_dir = Path(run_dir)
        return cls(run_dir, exit_code, json.loads((run_dir / "summary.json").read_text()))


def _table(path: Path):
    import pyarrow.parquet as pq

    return pq.read_table(path)


def scenario_tree(scenario: Scenario | Mapping[str, Any] | str | Path | None,
                  overrides: Overrides = ()) -> dict[str, Any]:
    """The tree of a scenario (a name, a file, a Scenario, a tree, or None for the default) with
    `overrides` applied: "key=value" strings as `--set` reads them, or a mapping whose values
    are Python values (lists for arrays, "50ms" for a duration)."""
    if isinstance(scenario, Scenario):
        tree = scenario.to_dict()
    elif isinstance(scenario, Mapping):  # a tree already (as read from TOML or JSON)
        tree = copy.deepcopy(dict(scenario))
    else:
        tree = load_tree(scenario)
    if isinstance(overrides, Mapping):
        return set_keys(tree, overrides)
    if isinstance(overrides, str):
        raise TypeError("overrides: give a list of 'key=value' strings or a mapping, not one string")
    return apply_overrides(tree, list(overrides))


def set_keys(tree: dict[str, Any], values: Mapping[str, Any]) -> dict[str, Any]:
    """`tree` with each dotted key set to its value (numeric parts index arrays)."""
    from hocbf_swarm.spec.units import ScenarioError

    out = copy.deepcopy(tree)
    for key, value in values.items():
        parts = str(key).split(".")
        node: Any = out
        for depth, part in enumerate(parts[:-1]):
            if isinstance(node, list):
                if not part.isdigit() or int(part) >= len(node):
                    raise ScenarioError(f"{'.'.join(parts[:depth + 1])}: index {part!r} out of range")
                node = node[int(part)]
            elif isinstance(node, dict):
                node = node.setdefault(part, {})
            else:
                raise ScenarioError(f"{'.'.join(parts[:depth])}: is not a table")
        last = parts[-1]
        if isinstance(node, list):
            if not last.isdigit() or int(last) >= len(node):
                raise ScenarioError(f"{key}: index {last!r} out of range")
            node[int(last)] = value
        elif isinstance(node, dict):
            node[last] = value
        else:
            raise ScenarioError(f"{key}: {'.'.join(parts[:-1])} is not a table")
    return out


def load_scenario(scenario: Scenario | str | Path | None = None, overrides: Overrides = ()) -> Scenario:
    """A validated scenario (hocbf_swarm.scenario.load, with overrides of either form)."""
    from hocbf_swarm.scenario import from_dict

    return from_dict(scenario_tree(scenario, overrides))


def run(scenario: Scenario | str | Path | None = None, overrides: Overrides = (), out: Path | str | None = None,
        *, transport: str | None = None, mode: str | None = None, quiet: bool = True) -> RunResult:
    """Run one swarm and return what it left (module docstring).

    `transport` ("zenoh" or "inproc") and `mode` ("lockstep" or "realtime") override
    time.transport and time.mode; `out` is the run directory (default runs/<time>-<name>/
    under the current directory); `quiet=False` shows the progress bar and the summary."""
    from hocbf_swarm.launcher import launch

    extra: dict[str, Any] = {}
    if transport is not None:
        extra["time.transport"] = transport
    if mode is not None:
        extra["time.mode"] = mode
    tree = scenario_tree(scenario, overrides)
    s = load_scenario(set_keys(tree, extra) if extra else tree)
    outcome = launch(s, Path(out) if out is not None else None, quiet=quiet)
    result = RunResult.from_dir(outcome.run_dir, outcome.exit_code)
    if outcome.interrupted:
        raise KeyboardInterrupt(f"the run in {outcome.run_dir} was interrupted")
    return result


@dataclass(frozen=True)
class SweepResult:
    """A sweep's directory, its exit code, and its table (one row per run)."""

    out: Path
    exit_code: int

    def rows(self) -> list[dict[str, Any]]:
        import csv

        with open(self.out / "results.csv", newline="") as f:
            return list(csv.DictReader(f))

    def table(self):
        return _table(self.out / "results.parquet")


def sweep(scenario: str | Path | None = None, grid: Mapping[str, Sequence[Any]] | Sequence[str] = (),
          seeds: int = 1, jobs: int | None = None, out: Path | str | None = None,
          overrides: Sequence[str] = (), verify: float = 0.0) -> SweepResult:
    """Run a grid of scenario variants (hocbf_swarm/sweep.py, `swarm sweep`): `grid` as
    {dotted key: values} or as "KEY=V1,V2" strings; every cell for seeds 0..seeds-1."""
    from hocbf_swarm.rundirs import new_sweep_dir
    from hocbf_swarm.sweep import run_sweep

    items = ([f"{k}={','.join(map(str, v))}" for k, v in grid.items()] if isinstance(grid, Mapping)
             else list(grid))
    out = Path(out) if out is not None else new_sweep_dir()
    jobs = jobs or max(1, (os.cpu_count() or 2) // 2)
    code = run_sweep(None if scenario is None else str(scenario), items, seeds, jobs, out, list(overrides), verify)
    if code == 130:
        raise KeyboardInterrupt(f"the sweep in {out} was interrupted")
    return SweepResult(out, code)
