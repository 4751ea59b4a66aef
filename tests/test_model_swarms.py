"""Swarms of each robot model, in-process (hocbf_swarm/simulate_models.py): the model seam end to end.

A Robotarium-sized arena (3.2 m x 2 m, walls), GRITSbot-sized robots (d_safe = 0.135 m, the
Robotarium simulator's collision_diameter), four robots crossing each other's paths past a
box and a circle; the world's monitor checks the centres."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from hocbf_swarm import scenario as scen
from hocbf_swarm.models import model_named
from hocbf_swarm.simulate_models import simulate_models


def arena():
    return scen.from_dict({
        "name": "arena", "duration_s": 30.0,
        "workspace": {"lower": [-1.6, -1.0], "upper": [1.6, 1.0], "walls": True},
        "robots": {"start": [[-1.3, -0.7], [1.3, -0.5], [1.2, 0.7], [-1.2, 0.4]],
                   "goal": [[1.2, 0.5], [-1.3, 0.7], [-1.2, -0.4], [1.3, -0.7]],
                   "d_safe": 0.135, "r_safe": 0.07, "u_max": 0.5, "sensing_radius": 1.0,
                   "goal_tolerance": 0.08},
        "obstacles": [{"kind": "box", "lower": [-0.5, 0.3], "upper": [-0.2, 0.6]},
                      {"kind": "circle", "centre": [0.5, -0.3], "radius": 0.12}],
        "control": {"rate_hz": 30.0, "gamma": 2.0},
        "world": {"physics_dt_s": 1.0 / 150.0},
    })


# Robotarium-sized robots: the GRITSbot's limits (rps/robotarium_abc.py) and the same scale
# for the others.
ARENA_PARAMS = {
    "unicycle": {"v_max": 0.2, "omega_max": 3.6, "lookahead_m": 0.05},
    "diff_drive": {"wheel_radius_m": 0.016, "track_m": 0.11, "wheel_max": 12.5, "lookahead_m": 0.025},
    "omni": {"wheel_radius_m": 0.15, "wheel_speed_max": 1.0},
    "unicycle_dynamic": {"a_max": 1.0, "omega_max": 3.6, "s_max": 0.5},
}


@pytest.mark.parametrize("name", ["unicycle", "diff_drive", "omni", "unicycle_dynamic"])
def test_each_model_crosses_the_arena_safely_and_reaches_every_goal(name):
    with warnings.catch_warnings():  # R = 1 m is short of the double integrator's braking rule
        warnings.simplefilter("ignore", scen.ScenarioWarning)
        s = arena()
    result = simulate_models(s, model_named(name, **ARENA_PARAMS[name]))
    m = result.monitor
    assert m.collisions == 0 and m.min_h_robot >= 0 and m.min_h_obstacle >= 0 and m.min_h_wall >= 0
    final = np.linalg.norm(result.p[-1] - np.asarray(s.robots.goal), axis=1)
    assert np.all(final <= s.robots.goal_tolerance), final
    assert result.inadmissible == 0  # every input inside the wheel / speed limits
