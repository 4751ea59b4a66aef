"""The in-process transport (swarm/inproc.py, protocol/inproc.py): the same node code as the
multi-process lockstep, over an in-process bus, must give the same trajectory bit for bit.

The equivalence cells here run both ways and compare `trajectory_sha256`; `swarm bench
equivalence` runs the whole matrix (scenarios x networks x estimators)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from protocol.inproc import Bus, InprocSession, key_matches

SWARM = [sys.executable, "-m", "swarm"]


@pytest.mark.parametrize("pattern,key,expected", [
    ("swarm/r1/share/*", "swarm/r1/share/3", True),
    ("swarm/r1/share/*", "swarm/r1/share/3/x", False),
    ("swarm/r1/**", "swarm/r1/share/3", True),
    ("swarm/r1/sense/2", "swarm/r1/sense/2", True),
    ("swarm/r1/sense/2", "swarm/r1/sense/12", False),
    ("swarm/r1/*/2", "swarm/r2/sense/2", False),
])
def test_key_expressions_match_as_zenoh_s_do_for_the_project_s_keys(pattern, key, expected):
    assert key_matches(pattern, key) is expected


def test_the_bus_leaves_out_a_session_s_own_samples_when_asked_and_drops_the_oldest_when_full():
    bus = Bus()
    a, b = InprocSession(bus), InprocSession(bus)
    own = a.subscribe_inproc("k/*", capacity=2, remote_only=True)
    every = a.subscribe_inproc("k/*", capacity=2, remote_only=False)
    a.declare_publisher("k/1").put(b"from a")
    pub = b.declare_publisher("k/2")
    for data in (b"1", b"2", b"3"):
        pub.put(data)
    assert [s.data for s in own] == [b"2", b"3"]  # a's own put left out; the oldest dropped
    assert [s.data for s in every] == [b"2", b"3"] and every[0].key == "k/2"


def run(out: Path, scenario: str, transport: str, *sets: str) -> dict:
    args = [*SWARM, "run", scenario, "--out", str(out), "--quiet", "--set", "time.mode=lockstep",
            "--set", f"time.transport={transport}"]
    for s in sets:
        args += ["--set", s]
    done = subprocess.run(args, capture_output=True, text=True, timeout=300, start_new_session=True)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads((out / "summary.json").read_text())


CELLS = {
    "case_study": ("case_study", "duration_s=8"),
    "swap_circle, 100 ms, predict": ("swap_circle", "duration_s=8", "network.delay=100ms", "estimator=predict"),
    "formation_gap, 30 % loss": ("formation_gap", "duration_s=8", "network.loss=30%"),
    "swap_circle, bursts, split": ("swap_circle", "duration_s=8", "network.loss_model=gilbert_elliott",
                                   "network.ge_p=5%", "network.ge_r=20%", "network.ge_1_h=100%",
                                   "network.ge_1_k=0%", "estimator=split"),
    "crossing, partition, robust": ("crossing", "duration_s=6", "estimator=robust",
                                    "network.partitions=[{start_s=1.0, end_s=2.0, groups=[[0], [1, 2]]}]"),
    "case_study, robot 2 killed at 3 s, zero": ("case_study", "duration_s=6", "estimator=zero",
                                                'faults.process=[{robot=2, at_s=3, action="kill"}]'),
    "heterogeneous models": ("heterogeneous", "duration_s=8"),
}


@pytest.mark.integration
@pytest.mark.parametrize("cell", list(CELLS))
def test_in_process_and_multi_process_lockstep_give_the_same_trajectory(tmp_path, cell):
    scenario, *sets = CELLS[cell]
    procs = run(tmp_path / "zenoh", scenario, "zenoh", *sets)
    inproc = run(tmp_path / "inproc", scenario, "inproc", *sets)
    assert inproc["status"] == procs["status"] == "completed"
    assert inproc["trajectory_sha256"] == procs["trajectory_sha256"]
    for key in ("collisions", "goals_reached", "dead_robots", "dead_at_s", "qp_infeasible_steps"):
        assert inproc[key] == procs[key], key
    assert inproc["network"]["share"]["dropped_loss"] == procs["network"]["share"]["dropped_loss"]
    assert {p["pid"] for p in inproc["processes"]} != {p["pid"] for p in procs["processes"]}
    assert len({p["pid"] for p in inproc["processes"]}) == 1  # one process: really in process


@pytest.mark.integration
def test_sweep_verify_reruns_cells_over_processes_and_catches_a_different_trajectory(tmp_path):
    out = tmp_path / "sweep"
    args = [*SWARM, "sweep", "crossing", "--grid", "estimator=last", "--set", "time.mode=lockstep",
            "--set", "time.transport=inproc", "--set", "duration_s=4", "--jobs", "1", "--out", str(out),
            "--verify", "1"]
    done = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "verify: 1 of 1 cells gave the same trajectory over processes" in done.stderr
    (cell,) = [d for d in (out / "runs").iterdir() if d.is_dir()]
    rerun = json.loads((out / "verify" / cell.name / "summary.json").read_text())
    assert {p["pid"] for p in rerun["processes"]} != {rerun["processes"][0]["pid"]}  # really over processes
    summary = json.loads((cell / "summary.json").read_text())
    summary["trajectory_sha256"] = "0" * 64  # as if the in-process run had gone another way
    (cell / "summary.json").write_text(json.dumps(summary))
    again = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert again.returncode == 1 and "DIFFERENT" in again.stderr
