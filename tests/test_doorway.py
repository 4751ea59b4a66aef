"""Twelve robots through one doorway (stress/doorway12), the recommended configuration, in
process: each robot pressed against the wall goes round it by the nearer open end of the
wall's face, which is the doorway (agents/nominal.shorter_way_round), and stops detouring once
the wall is no longer in its way. Before, a robot took the far end in half its stops and lost
a detour's cycle to it; in the seed below two of the twelve were still behind the wall at 40 s.

Under 100 ms of delay and 30 % loss the derived margins leave the doorway one lane wide for
robots that meet in it face to face: the two streams keep to the lane on their right
(agents/nominal.door_aim). Without the lanes, the second seed below got 9 of 12 robots through.
"""

from __future__ import annotations

import hocbf_swarm

RECOMMENDED = {"control.barrier": "backup", "control.margin": "auto", "estimator": "split_predict",
               "control.speed_limit": "auto", "control.speed_ramp_mps2": 2, "control.core": "compiled"}


def test_every_robot_is_through_the_doorway_within_the_scenarios_40_s(tmp_path):
    result = hocbf_swarm.run("stress/doorway12", {**RECOMMENDED, "seed": 3, "world.figures": False},
                             tmp_path / "run", transport="inproc")
    assert result.completed and result.collisions == 0
    assert result.goals_reached == result.robots == 12
    assert max(result.summary["time_to_goal_s"]) < 35.0  # s


def test_under_delay_and_loss_the_two_streams_pass_in_their_lanes(tmp_path):
    result = hocbf_swarm.run("stress/doorway12", {**RECOMMENDED, "seed": 1, "network.delay": "100ms",
                                                  "network.loss": "30%", "world.figures": False},
                             tmp_path / "run", transport="inproc")
    assert result.completed and result.collisions == 0
    assert result.goals_reached == result.robots == 12
    assert max(result.summary["time_to_goal_s"]) < 35.0  # s
