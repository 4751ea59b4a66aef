"""Integration: four cells of the stress suite, run by the suite runner as a user runs it (the
whole suite is a command: `swarm sweep --suite stress`, hours on two cores; docs/crowds.md), in
process, one of them re-run over processes (real Zenoh sessions) and compared by its hash."""

from __future__ import annotations

import json
import subprocess
import sys

import pyarrow.parquet as pq
import pytest

pytestmark = [pytest.mark.integration, pytest.mark.lockstep]
SWARM = [sys.executable, "-m", "hocbf_swarm"]


def test_the_recommended_configuration_holds_in_stress_cells_and_the_suite_writes_its_tables(tmp_path):
    out = tmp_path / "suite"
    # in process (the suite's default), one cell of four re-run over processes by --verify; with
    # the compiled core, as a suite is run for its numbers (tests/test_compiled_core.py: its step
    # is the Python one's to rounding)
    args = [*SWARM, "sweep", "--suite", "stress", "--scenarios", "swap8,corridor_blocked",
            "--networks", "delay_100ms,bursts", "--configs", "recommended", "--seeds", "1", "--jobs", "2",
            "--grid", "duration_s=18",  # every swap8 robot is at its goal by 15 s (of the file's 30)
            "--set", "control.core=compiled", "--verify", "0.25", "--out", str(out)]
    proc = subprocess.run(args, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "verify: 1 of 1 cells gave the same trajectory over processes" in proc.stderr
    assert "suite stress: cells run lockstep in process" in proc.stderr
    runs = [json.loads(p.read_text()) for p in out.glob("*/runs/*/summary.json")]
    assert len(runs) == 4 and all(r["processes"][0].get("transport") == "inproc" for r in runs)
    cores = {json.loads(p.read_text())["control"]["core"] for p in out.glob("*/runs/*/scenario.json")}
    assert cores == {"compiled"}
    again = [json.loads(p.read_text()) for p in (out / "verify").glob("*/summary.json")]
    pids = [p["pid"] for p in again[0]["processes"]] if len(again) == 1 else []
    assert again[0]["processes"][0].get("transport") != "inproc" and len(set(pids)) == len(pids) > 2
    rows = pq.read_table(out / "results.parquet").to_pylist()
    assert len(rows) == 4 and {r["scenario"] for r in rows} == {"swap8", "corridor_blocked"}
    for r in rows:
        assert r["status"] == "completed" and r["dead_robots"] == 0, r
        assert r["collisions"] == 0 and r["min_h_robot"] > 0, (r["scenario"], r["network"], r["min_h_robot"])
    # With every message arriving (late), braking keeps the rows feasible; bursts of loss grow
    # the neighbours' uncertainty faster than that (a few % of steps brake instead).
    for r in rows:
        if r["network"] == "delay_100ms":
            assert r["qp_infeasible_steps"] <= 0.02 * r["control_steps"], r
    swap8 = [r for r in rows if r["scenario"] == "swap8"]
    assert all(r["goals_reached"] == 8 for r in swap8), [(r["network"], r["goals_reached"]) for r in swap8]
    recorded = json.loads((out / "suite.json").read_text())  # as sweep.json: how, where, what code
    assert recorded["effective"]["modes"] == ["lockstep in process"] and recorded["executor"]["name"] == "local"
    assert recorded["provenance"]["packages"] == runs[0]["provenance"]["packages"]
    table = (out / "stress_table.md").read_text()
    assert "### recommended" in table and "| swap8 |" in table and "| corridor_blocked |" in table
    for scenario in ("swap8", "corridor_blocked"):
        assert (out / f"fig_{scenario}.png").stat().st_size > 5000
        assert (out / scenario / "results.csv").read_text().count("\n") == 3
