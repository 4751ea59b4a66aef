"""The Python API (hocbf_swarm/api.py) and the pytest plugin's fixture, in process."""

from __future__ import annotations

import signal

import pytest
from test_pinned_trajectories import PINNED

import hocbf_swarm
from hocbf_swarm.api import RunResult, scenario_tree, set_keys
from hocbf_swarm.scenario import ScenarioError, load

SHORT = {"duration_s": 6, "time.mode": "lockstep", "world.figures": False}


def test_a_run_in_process_returns_the_summary_typed_and_leaves_ctrl_c_as_it_was(tmp_path):
    before = signal.getsignal(signal.SIGINT)
    result = hocbf_swarm.run("case_study", SHORT, tmp_path / "run", transport="inproc")
    assert signal.getsignal(signal.SIGINT) is before
    assert isinstance(result, RunResult) and result.completed and result.status == "completed"
    assert result.trajectory_sha256 == PINNED["case_study_6s"]  # the same run as the CLI's
    assert result.robots == 5 and result.collisions == 0 and result.min_h_robot > 0
    assert not result.degraded and result.health["verdict"] == "ok" and result.health["stats_missing"] == []
    table = result.timeseries()
    assert table.num_rows == 5 * (3000 + 1) and {"p_x", "u_y", "qp_status"} <= set(table.column_names)
    assert result.safety().num_rows == 3000 + 1
    assert RunResult.from_dir(tmp_path / "run").summary == result.summary


def test_overrides_are_strings_as_set_takes_them_or_a_mapping_of_values():
    as_strings = load("case_study", ["network.delay=100ms", "obstacles.0.upper=[5.0, 7.6]"])
    as_mapping = hocbf_swarm.load_scenario("case_study", {"network.delay": "100ms", "obstacles.0.upper": [5.0, 7.6]})
    assert as_mapping == as_strings
    again = hocbf_swarm.load_scenario(as_strings, {"robots.d_safe": 0.5})  # a Scenario object, changed
    assert again.robots.d_safe == 0.5 and again.network.delay == 0.1


def test_bad_overrides_name_the_key():
    with pytest.raises(ScenarioError, match=r"obstacles.9: index '9' out of range"):
        set_keys(scenario_tree("case_study"), {"obstacles.9.upper": [1, 2]})
    with pytest.raises(ScenarioError, match=r"robots.d_safe: must be > 0 \(got -1.0\)"):
        hocbf_swarm.load_scenario("case_study", {"robots.d_safe": -1})
    with pytest.raises(TypeError, match="not one string"):
        scenario_tree("case_study", "robots.d_safe=0.5")


def test_the_swarm_fixture_gives_each_run_its_own_directory(swarm):
    first = swarm.run("case_study", {**SHORT, "duration_s": 2}, transport="inproc")
    second = swarm.run("case_study", {**SHORT, "duration_s": 2}, transport="inproc")
    assert first.run_dir != second.run_dir and swarm.runs == [first.run_dir, second.run_dir]
    assert first.trajectory_sha256 == second.trajectory_sha256
    assert swarm.leftovers() == []  # in process: no processes at all


def test_the_swarm_fixture_leaves_the_figures_and_the_recording_to_be_asked_for(swarm, monkeypatch):
    monkeypatch.delenv("RERUN")  # the suite's runs record no rerun view (conftest.py); these must be free to
    quiet = swarm.run("case_study", {"duration_s": 1, "time.mode": "lockstep"}, transport="inproc")
    asked = swarm.run("case_study", {"duration_s": 1, "time.mode": "lockstep", "world.figures": True,
                                     "world.recording": True}, transport="inproc")
    assert not list(quiet.run_dir.glob("*.png")) and not (quiet.run_dir / "recording.rrd").exists()
    assert list(asked.run_dir.glob("*.png")) and (asked.run_dir / "recording.rrd").exists()
    assert quiet.trajectory_sha256 == asked.trajectory_sha256 and quiet.completed
