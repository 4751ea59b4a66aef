"""Robot models in whole runs: `swarm run` with unicycles, differential-drive, omnidirectional
and dynamic-unicycle robots, a mixed swarm, GRITSbot-sized robots in the Robotarium's arena and
a formation of unicycles, in lockstep; the world certifies the centres.

They use the in-process transport (`time.transport=inproc`): what they test is the models'
control, and the in-process run is the multi-process run bit for bit (tests/test_inproc.py runs
the mixed swarm over real processes against its pinned in-process hash), at less CPU."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from conftest import runs_two_at_a_time

SWARM = [sys.executable, "-m", "hocbf_swarm"]


def run(out: Path, scenario: str, *sets: str, timeout: float = 300) -> dict:
    """A lockstep run in process, without figures."""
    args = [*SWARM, "run", scenario, "--out", str(out), "--quiet", "--set", "time.mode=lockstep",
            "--set", "world.figures=false", "--set", "time.transport=inproc"]
    for s in sets:
        args += ["--set", s]
    done = subprocess.run(args, capture_output=True, text=True, timeout=timeout, start_new_session=True)
    assert done.returncode == 0, done.stderr[-3000:]
    return {**json.loads((out / "summary.json").read_text()), "run_dir": str(out)}


def assert_safe_and_arrived(s: dict) -> None:
    assert s["status"] == "completed"
    assert s["collisions"] == 0 and s["violation_steps"] == 0, s["collision_events"]
    for key in ("min_h_robot", "min_h_obstacle", "min_h_wall"):  # None: no such barrier in the scenario
        assert s[key] is None or s[key] >= 0, (key, s[key])
    assert s["goals_reached"] == s["robots"], s["final_goal_distance_m"]
    assert s["rejected_messages"] == {} and s["input_bound_breaches"] == 0
    assert all(p["exit_code"] == 0 for p in s["processes"]), s["processes"]
    assert len(s["processes"]) == s["robots"] + 1


# The dynamic unicycle cannot turn away from an obstacle face it has stopped at (its inputs
# act on the centre only through the speed at rest): it needs the deadlock breaker, and its
# detours need longer than the double integrator's 20 s. Durations: the last goal is reached
# (deterministically, in lockstep) about 3 s before each run ends.
EXTRA = {"omni": ("duration_s=15",), "unicycle_dynamic": ("control.deadlock_after_s=1.0", "duration_s=25")}
MODELS = ["unicycle", "diff_drive", "omni", "unicycle_dynamic"]
RUNS = {
    **{model: ("case_study", f"robots.model={model}", *EXTRA.get(model, ())) for model in MODELS},
    "mixed": ("heterogeneous", "duration_s=17"),
    "robotarium": ("robotarium_like", "duration_s=34"),
    "formation": ("formation_rigid", "robots.model=unicycle", "duration_s=18"),
}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Every run of this module, two at a time (tests/conftest.py)."""
    yield from runs_two_at_a_time(run, tmp_path_factory.mktemp("models"), RUNS)


@pytest.mark.parametrize("model", MODELS)
def test_the_case_study_with_each_robot_model_is_safe_and_reaches_every_goal(runs, model):
    s = runs[model].result()
    assert_safe_and_arrived(s)
    assert s["models"] == [model] * 5 and model in s["model_params"]
    table = pq.read_table(Path(s["run_dir"]) / "timeseries")
    assert "theta" in table.column_names and "input_0" in table.column_names
    theta = table.column("theta").to_numpy()
    assert np.isfinite(theta).all() and np.ptp(theta) > 0.1  # the robots turned


def test_a_mixed_swarm_of_every_model_crosses_the_case_study_safely(runs):
    s = runs["mixed"].result()
    out = Path(s["run_dir"])
    assert_safe_and_arrived(s)
    assert s["models"] == ["double_integrator", "unicycle", "diff_drive", "omni", "unicycle_dynamic"]
    table = pq.read_table(out / "timeseries")
    robot, theta = table.column("robot").to_numpy(), table.column("theta").to_numpy()
    # The double integrator has no heading (NaN); every other robot's is recorded.
    assert [bool(np.isfinite(theta[robot == i]).all()) for i in range(5)] == [False, True, True, True, True]
    assert np.isnan(theta[robot == 0]).all()
    s_col = table.column("s").to_numpy()  # the dynamic unicycle's speed, and only its
    assert np.isfinite(s_col[robot == 4]).all() and np.isnan(s_col[robot != 4]).all()
    # The unicycles' look-ahead points kept the extra distance: the centres never came
    # closer than d_safe (the world's check above), and the mixed pairs did meet.
    assert s["min_distance_robot_m"] < 1.5


def test_gritsbots_in_the_robotarium_arena_swap_places_safely(runs):
    s = runs["robotarium"].result()
    assert_safe_and_arrived(s)
    assert s["models"] == ["diff_drive"] * 8
    assert s["model_params"]["diff_drive"] == {"wheel_radius_m": 0.016, "track_m": 0.11, "wheel_max": 12.5,
                                               "lookahead_m": 0.025}


def test_a_formation_of_unicycles_holds_example_4_1(runs):
    s = runs["formation"].result()
    assert_safe_and_arrived(s)
    assert s["formation_error_final"] < 0.05
