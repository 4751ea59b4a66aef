"""Integration: the chapter 2 topologies over real processes and real Zenoh sessions
(lockstep), and the leader as a single point of failure (a real SIGKILL)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hocbf_swarm.scenario import load

pytestmark = pytest.mark.integration
SWARM = [sys.executable, "-m", "hocbf_swarm"]


def run(scenario: str, out: Path, *sets: str) -> dict:
    args = [*SWARM, "run", scenario, "--out", str(out), "--quiet", "--set", "time.mode=lockstep",
            "--set", "world.figures=false"]
    for item in sets:
        args += ["--set", item]
    proc = subprocess.run(args, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads((out / "summary.json").read_text())


@pytest.mark.lockstep
@pytest.mark.parametrize("scenario, leader", [("convoy", 0), ("hierarchy", 0)])
def test_followers_hold_their_offsets_to_what_the_network_tells_them_of_their_reference(tmp_path, scenario, leader):
    s = run(scenario, tmp_path / scenario, "duration_s=16")  # every robot at its slot by 13 s (of the file's 25)
    assert s["status"] == "completed" and s["collisions"] == 0
    assert s["formation_error_final"] < 0.05
    assert s["time_to_goal_s"][leader] is not None  # the leader (root) reached its goal
    assert s["goals_reached"] == s["robots"]
    assert s["topology"] == load(scenario).formation.topology and s["topology_switches"] == []
    assert all(p["transport"] != "inproc" for p in s["processes"] if "transport" in p)


@pytest.mark.lockstep
def test_a_killed_leader_is_replaced_by_its_successor_and_the_survivors_finish_in_formation(tmp_path):
    scenario = load("leader_failure")
    kill_at = scenario.faults.process[0].at_s
    bound = scenario.network.neighbour_timeout + 2.0 / scenario.control.rate_hz
    a = run("leader_failure", tmp_path / "a", "duration_s=17")  # the survivors at their slots by 13 s (of 30)
    assert a["dead_robots"] == [0] and a["dead_at_s"]["0"] == pytest.approx(kill_at)
    switches = a["topology_switches"]
    assert sorted(s["robot"] for s in switches) == [1, 2, 3]  # every survivor, once
    for s in switches:
        assert (s["from"], s["to"], s["reason"]) == ("leader_follower:0", "leader_follower:1", "leader 0 dead")
        assert kill_at <= s["t_s"] <= kill_at + bound
    assert a["topology_final"] == {"1": "leader_follower:1", "2": "leader_follower:1", "3": "leader_follower:1"}
    assert a["topology_disagreement_s"] == 0.0
    assert a["collisions"] == 0  # with each other and with the dead leader, on the true states
    assert a["formation_robots"] == [1, 2, 3] and a["formation_error_final"] < 0.1
    # The survivors got past the braked leader (on their line) to their own slots.
    assert np.max(a["final_goal_distance_m"][1:]) < scenario.robots.goal_tolerance
    # The same run in process (a robot that stops rather than a SIGKILL): the same trajectory.
    b = run("leader_failure", tmp_path / "b", "duration_s=17", "time.transport=inproc")
    assert b["trajectory_sha256"] == a["trajectory_sha256"]


def test_in_realtime_the_leader_s_liveliness_token_tells_everyone_at_once(tmp_path):
    """Realtime has no alive list: the killed leader's Zenoh liveliness token goes when its
    session closes, and the world and every survivor count it dead from that moment."""
    scenario = load("leader_failure")
    kill_at = scenario.faults.process[0].at_s
    period = 1.0 / scenario.control.rate_hz
    out = tmp_path / "rt"
    proc = subprocess.run([*SWARM, "run", "leader_failure", "--out", str(out), "--quiet", "--set", "duration_s=8",
                           "--set", "world.figures=false"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    s = json.loads((out / "summary.json").read_text())
    assert s["dead_robots"] == [0]
    assert kill_at <= s["dead_at_s"]["0"] < kill_at + 0.5  # not after time.deadline_s (2 s) of silence
    assert sorted(w["robot"] for w in s["topology_switches"]) == [1, 2, 3]
    assert all(kill_at <= w["t_s"] <= kill_at + scenario.network.neighbour_timeout + 2 * period
               for w in s["topology_switches"])
    assert s["topology_disagreement_s"] <= 0.5  # switches ms apart (measured 0.02 s), not a deadline apart
    assert s["collisions"] == 0
    logs = {i: (out / "logs" / f"robot-{i}.log").read_text() for i in (1, 2, 3)}
    assert all("leader 0 liveliness token gone" in text for text in logs.values())
