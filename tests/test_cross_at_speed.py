"""Two robots crossing at speed under delay (docs/crowds.md, "Crossing at speed").

Both robots start from rest the same distance short of a crossing and accelerate at full. With
the backup barrier's recovery row along the gradient over the braking paths, each robot found
"ahead of a braking partner" uphill, both sped on side by side, and they met: 0.001 m apart under
100 ms of delay in the first case below, with the recommended configuration. The recovery row
now pushes straight apart. Every case here collided before; each runs the real node loop in
process (lockstep), through the Python API a user's own pytest would call.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import hocbf_swarm

RECOMMENDED = {"control.barrier": "backup", "control.margin": "auto", "estimator": "split_predict",
               "control.speed_limit": "auto", "control.speed_ramp_mps2": 2, "control.core": "compiled"}
D_SAFE = 0.5  # the scenario's


def _crossing(angle_deg: float, short_m: float, delay: str, loss: str = "0%") -> dict:
    """Robot 0 along +x and robot 1 at `angle_deg` to it, both from rest `short_m` before the
    crossing at (12, 12), goals 9 m past it, no start jitter."""
    centre = np.array([12.0, 12.0])
    h0 = np.array([1.0, 0.0])
    h1 = np.array([math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))])
    start = [centre - short_m * h0, centre - short_m * h1]
    goal = [centre + 9.0 * h0, centre + 9.0 * h1]
    return {"robots.start": [s.round(4).tolist() for s in start], "robots.goal": [g.round(4).tolist() for g in goal],
            "robots.start_jitter": 0.0, "workspace.upper": [24.0, 24.0], "duration_s": 6.0,
            "network.delay": delay, "network.loss": loss}


CASES = {
    "right_angle_2p5m_100ms": _crossing(90, 2.5, "100ms"),
    "right_angle_1p5m_60ms": _crossing(90, 1.5, "60ms"),
    "right_angle_2m_100ms_loss": _crossing(90, 2.0, "100ms", "30%"),
    "thirty_degrees_2m_100ms": _crossing(30, 2.0, "100ms"),
    "forty_five_degrees_2m_100ms": _crossing(45, 2.0, "100ms"),
}


@pytest.mark.parametrize("case", list(CASES))
def test_the_recommended_configuration_keeps_two_robots_crossing_at_speed_apart(case, tmp_path):
    result = hocbf_swarm.run("stress/cross_at_speed", {**RECOMMENDED, **CASES[case]}, out=tmp_path / case,
                             mode="lockstep", transport="inproc")
    assert result.completed
    assert result.collisions == 0, result.summary["collision_events"]
    assert result.summary["min_distance_robot_m"] > D_SAFE


@pytest.mark.parametrize("seed", [0, 1])
def test_the_stress_scenario_under_100_ms_has_no_collision(seed, tmp_path):
    """The suite's own cell, the seeds that collided before (min h -0.216 and -0.205)."""
    result = hocbf_swarm.run("stress/cross_at_speed", {**RECOMMENDED, "network.delay": "100ms", "seed": seed},
                             out=tmp_path / str(seed), mode="lockstep", transport="inproc")
    assert result.collisions == 0, result.summary["collision_events"]
    assert result.goals_reached == 2
