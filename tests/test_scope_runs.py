"""Scoped shares over real processes and real Zenoh sessions (network.share_scope = "cells").

Four pairs of robots swap places far apart (30 m, the grid's cells are a few metres), and a
ninth robot travels 21 m, across many cells, from beside the second pair into the first
pair's neighbourhood. In lockstep the
trajectory must be bit-identical to the unscoped run (every robot within R heard exactly as
before, the traveller included) while most shares never reach robots that do not need them;
in realtime the run must be safe and reach its goals.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.integration

PAIRS = [(5.0, 5.0), (35.0, 5.0), (5.0, 35.0), (35.0, 35.0)]


def scenario(scope: str, mode: str, per_process: int = 1, transport: str = "zenoh") -> dict:
    start, goal = [], []
    for x, y in PAIRS:
        start += [[x - 1.2, y], [x + 1.2, y]]
        goal += [[x + 1.2, y + 0.13], [x - 1.2, y - 0.13]]  # swap, slightly off the line
    start.append([30.0, 8.0])  # beside the second pair (beyond R, within its cells)
    goal.append([8.5, 8.0])  # the traveller ends within R of the first pair
    return {
        "name": f"scoped_{scope}", "duration_s": 10.0,
        "workspace": {"lower": [0.0, 0.0], "upper": [40.0, 40.0]},
        "robots": {"start": start, "goal": goal, "d_safe": 0.4, "sensing_radius": 4.0},
        "control": {"gamma": 2.0, "keep_right_gain": 0.5, "max_neighbours": 8, "rate_hz": 20.0},
        "network": {"share_scope": scope},
        "world": {"figures": False},
        "time": {"mode": mode, "transport": transport},
        "launch": {"robots_per_process": per_process},
    }


def run(tmp_path: Path, scope: str, mode: str, per_process: int = 1, transport: str = "zenoh") -> dict:
    path = tmp_path / f"{scope}_{mode}.json"
    path.write_text(json.dumps(scenario(scope, mode, per_process, transport)))
    out = tmp_path / f"run_{scope}_{mode}"
    proc = subprocess.run([sys.executable, "-m", "hocbf_swarm", "run", str(path), "--out", str(out), "--quiet"],
                          capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads((out / "summary.json").read_text())


def deliveries(summary: dict) -> float:
    share = summary["network"]["share"]
    wire = share["received"] + share.get("out_of_scope", 0) + share.get("handover_copies", 0)
    return wire / share["sent"]


@pytest.mark.lockstep
def test_scoped_lockstep_is_the_unscoped_trajectory_with_a_fraction_of_the_deliveries(tmp_path: Path) -> None:
    everyone = run(tmp_path, "all", "lockstep", transport="inproc")  # bit for bit the run over processes
    scoped = run(tmp_path, "cells", "lockstep", per_process=3)  # hosted robots, each on its own session
    assert scoped["trajectory_sha256"] == everyone["trajectory_sha256"]
    assert scoped["collisions"] == 0 and scoped["goals_reached"] == 9
    assert deliveries(everyone) == pytest.approx(8.0)  # every other robot, every step
    assert deliveries(scoped) < 3.0  # a partner, the traveller near its path, hand-over copies
    share = scoped["network"]["share"]
    assert share["departures"] > 0  # the traveller left pairs' ranges and was forgotten
    assert share["rejected"] == 0 and share["gap_messages"] == 0


def test_scoped_realtime_run_is_safe_and_reaches_its_goals(tmp_path: Path) -> None:
    s = run(tmp_path, "cells", "realtime")
    assert s["collisions"] == 0
    assert s["goals_reached"] == 9
    assert deliveries(s) < 3.0
    assert s["braked_fraction"] < 0.01
