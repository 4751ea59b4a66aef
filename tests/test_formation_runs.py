"""Integration: the chapter 4 formation examples. In realtime (the default time mode) as
separate robot processes over Zenoh; in lockstep in process (`time.transport=inproc`), which is
the multi-process lockstep bit for bit (tests/test_inproc.py checks it by hash on formation_gap
under loss), at less CPU."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import runs_two_at_a_time

from hocbf_swarm.scenario import ScenarioError, load

SWARM = [sys.executable, "-m", "hocbf_swarm"]
FIGURES = ("fig4_formation_initial.png", "fig4_formation_final.png", "fig4_trajectories.png",
           "fig4_formation_error.png")


def run(out: Path, scenario: str, *sets: str) -> dict:
    """A run of `scenario`; a lockstep one in process."""
    args = [*SWARM, "run", scenario, "--out", str(out), "--quiet"]
    if "time.mode=lockstep" in sets:
        args += ["--set", "time.transport=inproc"]
    for item in sets:
        args += ["--set", item]
    proc = subprocess.run(args, capture_output=True, text=True, timeout=300, start_new_session=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return {**json.loads((out / "summary.json").read_text()), "run_dir": str(out)}


# Durations: each run ends ~4 s after its last robot is at its slot (the scenario files give
# 25-30 s, for watching); the deformation is complete by 12 s, the morph by 10 s.
LOCKSTEP_RUNS = {"formation_scale_rotate": ("formation_scale_rotate", "time.mode=lockstep", "duration_s=14"),
                 "formation_morph": ("formation_morph", "time.mode=lockstep", "duration_s=14"),
                 "formation_gap": ("formation_gap", "time.mode=lockstep", "duration_s=19")}


@pytest.fixture(scope="module")
def lockstep_runs(tmp_path_factory):
    """The in-process lockstep runs of this module, two at a time (tests/conftest.py)."""
    yield from runs_two_at_a_time(run, tmp_path_factory.mktemp("formations"), LOCKSTEP_RUNS)


def check_arrived_in_shape(s: dict, out: Path) -> None:
    assert s["collisions"] == 0 and s["min_h_robot"] > 0
    assert s["centre_goal_error"] < 0.1
    assert s["formation_error_final"] < 0.05  # against the final desired (deformed, morphed) shape
    assert s["formation_error_max"] >= s["formation_error_rms"] >= 0
    for name in FIGURES:
        assert (out / name).stat().st_size > 10_000, name


@pytest.mark.integration
def test_the_rigid_formation_arrives_safe_and_in_shape_over_processes_in_realtime(tmp_path):
    # the default time mode: asynchronous robots, one process each
    check_arrived_in_shape(run(tmp_path / "r", "formation_rigid", "time.mode=realtime", "duration_s=13"),
                           tmp_path / "r")  # at their slots by ~8.5 s


@pytest.mark.parametrize("scenario", ["formation_scale_rotate", "formation_morph"])
def test_deforming_and_morphing_formations_arrive_safe_and_in_shape(lockstep_runs, scenario):
    s = lockstep_runs[scenario].result()
    check_arrived_in_shape(s, Path(s["run_dir"]))
    if scenario == "formation_scale_rotate":
        d = s["deformation_final"]
        assert d["scale"] == pytest.approx(0.6, abs=0.01) and d["angle_rad"] == pytest.approx(1.0, abs=0.01)


def test_the_formation_shrinks_through_the_gap_and_recovers(lockstep_runs):
    s = lockstep_runs["formation_gap"].result()
    assert s["collisions"] == 0 and s["min_h_robot"] > 0 and s["min_h_obstacle"] > 0
    assert s["scale_achieved_min"] < 0.5  # the 4 m pentagon had to shrink for a 2.4 m gap ...
    assert s["deformation_final"]["scale"] == pytest.approx(1.0, abs=0.01)  # ... and recovered
    assert s["formation_error_final"] < 0.05 and s["centre_goal_error"] < 0.1
    series = s["scale_over_time"]
    assert len(series["t_s"]) == len(series["achieved"]) == len(series["desired"]) > 10
    assert min(x for x in series["desired"] if x is not None) < 0.5
    assert (Path(s["run_dir"]) / "fig4_scale.png").stat().st_size > 10_000


def test_formation_scenarios_fill_starts_and_goals_from_the_shape():
    s = load("formation_rigid")
    assert s.n_robots == 5
    assert s.robots.start[0] == pytest.approx((3.0, 1.0))  # circle r = 2 around (1, 1)
    assert s.robots.goal[0] == pytest.approx((12.0, 10.0))
    morph = load("formation_morph")
    assert morph.robots.goal[0] != pytest.approx(s.robots.goal[0])  # the goal is the triangle


def test_a_disconnected_formation_graph_is_rejected():
    with pytest.raises(ScenarioError, match=r"formation.edges: the formation graph must be connected"):
        load("formation_rigid", ["formation.graph=edges", "formation.edges=[[0, 1], [2, 3]]"])
    with pytest.raises(ScenarioError, match=r"formation.edges: edge \(0, 9\)"):
        load("formation_rigid", ["formation.graph=edges", "formation.edges=[[0, 9]]"])
