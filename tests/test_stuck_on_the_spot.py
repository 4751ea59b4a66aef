"""A robot that jiggles on the spot is stuck (agents/nominal.DeadlockBreaker): stress/swap16
under bursts of loss, seed 4, the recommended configuration, in process. There robot 8 rocked
at 0.01-0.25 m/s for 8 s behind robot 7, which was parked 0.15 m from its goal (inside
2 x goal_tolerance, where no robot detours); robot 8 was never slower than 0.05 m/s for a
second on end, so it never detoured either, and 14 of the 16 robots were home at 30 s.
"""

from __future__ import annotations

import hocbf_swarm

RECOMMENDED = {"control.barrier": "backup", "control.margin": "auto", "estimator": "split_predict",
               "control.speed_limit": "auto", "control.speed_ramp_mps2": 2, "control.core": "compiled"}
BURSTS = {"network.loss_model": "gilbert_elliott", "network.ge_p": "5%", "network.ge_r": "20%",
          "network.ge_1_h": "100%", "network.ge_1_k": "0%"}


def test_a_robot_rocking_behind_a_parked_neighbour_detours_and_every_robot_gets_home(tmp_path):
    result = hocbf_swarm.run("stress/swap16", {**RECOMMENDED, **BURSTS, "seed": 4, "world.figures": False},
                             tmp_path / "run", transport="inproc")
    assert result.completed and result.collisions == 0
    assert result.goals_reached == result.robots == 16
    assert max(result.summary["time_to_goal_s"]) < 25.0  # s
