"""Integration: the chapter 4 formation examples as separate robot processes over Zenoh."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from hocbf_swarm.scenario import ScenarioError, load

SWARM = [sys.executable, "-m", "hocbf_swarm"]
FIGURES = ("fig4_formation_initial.png", "fig4_formation_final.png", "fig4_trajectories.png",
           "fig4_formation_error.png")


def run(out: Path, scenario: str, *sets: str) -> dict:
    args = [*SWARM, "run", scenario, "--out", str(out), "--quiet"]
    for item in sets:
        args += ["--set", item]
    proc = subprocess.run(args, capture_output=True, text=True, timeout=300, start_new_session=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads((out / "summary.json").read_text())


@pytest.mark.integration
@pytest.mark.parametrize("scenario,time_mode", [
    ("formation_rigid", "realtime"),  # the default time mode, asynchronous robots
    ("formation_scale_rotate", "lockstep"),
    ("formation_morph", "lockstep"),
])
def test_formation_examples_arrive_safe_and_in_shape(tmp_path, scenario, time_mode):
    s = run(tmp_path / "r", scenario, f"time.mode={time_mode}")
    assert s["collisions"] == 0 and s["min_h_robot"] > 0
    assert s["centre_goal_error"] < 0.1
    assert s["formation_error_final"] < 0.05  # against the final desired (deformed, morphed) shape
    assert s["formation_error_max"] >= s["formation_error_rms"] >= 0
    for name in FIGURES:
        assert (tmp_path / "r" / name).stat().st_size > 10_000, name
    if scenario == "formation_scale_rotate":
        d = s["deformation_final"]
        assert d["scale"] == pytest.approx(0.6, abs=0.01) and d["angle_rad"] == pytest.approx(1.0, abs=0.01)


@pytest.mark.integration
def test_the_formation_shrinks_through_the_gap_and_recovers(tmp_path):
    s = run(tmp_path / "r", "formation_gap", "time.mode=lockstep")
    assert s["collisions"] == 0 and s["min_h_robot"] > 0 and s["min_h_obstacle"] > 0
    assert s["scale_achieved_min"] < 0.5  # the 4 m pentagon had to shrink for a 2.4 m gap ...
    assert s["deformation_final"]["scale"] == pytest.approx(1.0, abs=0.01)  # ... and recovered
    assert s["formation_error_final"] < 0.05 and s["centre_goal_error"] < 0.1
    series = s["scale_over_time"]
    assert len(series["t_s"]) == len(series["achieved"]) == len(series["desired"]) > 10
    assert min(x for x in series["desired"] if x is not None) < 0.5
    assert (tmp_path / "r" / "fig4_scale.png").stat().st_size > 10_000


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
