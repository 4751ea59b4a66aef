"""Several robots per process (`swarm agent --ids`, `launch.robots_per_process`;
agents/host.py): the same lockstep trajectory as one robot per process, each robot still
on its own authenticated session; and the CLI's checks."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from test_pinned_trajectories import PINNED

from hocbf_swarm.agents.host import parse_ids
from hocbf_swarm.scenario import ScenarioError, load

SWARM = [sys.executable, "-m", "hocbf_swarm"]


@pytest.mark.parametrize("text, ids", [("0-4", [0, 1, 2, 3, 4]), ("0,2,5", [0, 2, 5]), ("3", [3]),
                                       ("0-1,4-5,1", [0, 1, 4, 5])])
def test_ids_are_ranges_and_lists(text, ids):
    assert parse_ids(text, 6) == ids


@pytest.mark.parametrize("text, message", [("0-9", r"\[0, 6\).*\[6, 7, 8, 9\]"), ("a-b", "ranges and lists"),
                                           ("4-2", "empty")])
def test_bad_ids_are_refused_with_the_reason(text, message):
    with pytest.raises(ValueError, match=message):
        parse_ids(text, 6)


def test_process_faults_and_several_robots_per_process_do_not_mix():
    with pytest.raises(ScenarioError, match="launch.robots_per_process.*one signal would hit all"):
        load("leader_failure", ["launch.robots_per_process=2"])
    with pytest.raises(ScenarioError, match="launch.robots_per_process.*must be >= 1"):
        load("case_study", ["launch.robots_per_process=0"])


def test_hosting_robots_needs_one_credentials_file_per_robot(tmp_path):
    subprocess.run([*SWARM, "credentials", str(tmp_path), "--robots", "5"], check=True, capture_output=True)
    done = subprocess.run([*SWARM, "agent", "--ids", "0-2", "--scenario", "case_study", "--run-id", "r1",
                           "--credentials", str(tmp_path / "robot-0.json")], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 2 and "1 --credentials for 3 robots" in done.stderr
    swapped = subprocess.run([*SWARM, "agent", "--ids", "0-1", "--scenario", "case_study", "--run-id", "r1",
                              "--credentials", str(tmp_path / "robot-1.json"), "--credentials",
                              str(tmp_path / "robot-0.json")], capture_output=True, text=True, timeout=60)
    assert swapped.returncode == 2 and "belong to 'robot-1', not to 'robot-0'" in swapped.stderr


def run(out: Path, *sets: str) -> dict:
    args = [*SWARM, "run", "case_study", "--out", str(out), "--quiet", "--set", "world.figures=false"]
    for item in sets:
        args += ["--set", item]
    done = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads((out / "summary.json").read_text())


@pytest.mark.lockstep
@pytest.mark.integration
def test_hosted_robots_give_the_trajectory_of_one_robot_per_process(tmp_path):
    # one robot per process (and in process) has this trajectory: tests/test_pinned_trajectories.py
    hosted = run(tmp_path / "hosted", "time.mode=lockstep", "duration_s=6", "launch.robots_per_process=2")
    assert hosted["trajectory_sha256"] == PINNED["case_study_6s"]
    robots = [p for p in hosted["processes"] if p["role"] == "robot"]
    assert len({p["pid"] for p in robots}) == 3 and all(p["exit_code"] == 0 for p in robots)  # {0,1} {2,3} {4}
    assert all(p["seen_by_world"] for p in robots)  # each robot said hello on its own session
    assert sorted(q.name for q in (tmp_path / "hosted" / "logs").iterdir()) == [
        "robot-4.log", "robots-0-1.log", "robots-2-3.log", "world.log"]


@pytest.mark.integration
def test_five_robots_in_one_process_keep_real_time(tmp_path):
    s = run(tmp_path / "rt", "duration_s=6", "launch.robots_per_process=5")
    assert s["status"] == "completed" and s["collisions"] == 0
    steps = 6.0 * load("case_study").control.rate_hz
    assert min(s["commands_received"]) >= 0.95 * steps and sum(s["command_timeouts"]) == 0
    # Sensing at its rate, no faster: it once re-armed from floating-point time and ran at 107 Hz.
    periods = 6.0 * load("case_study").world.sensing_rate_hz
    assert 0.97 * periods <= s["network"]["sense"]["sent"] / s["robots"] <= periods + 1
