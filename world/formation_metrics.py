"""What the world measures of a formation (thesis ch. 4), from the recorded true states.

Per edge (i, j) of the formation graph and per recorded step, the error
||p_i - p_j - delta_ij(t)|| against the desired offsets at that time (deformed and
morphed as the scenario says); its maximum and RMS over the run and over edges, the final
value, the centre's distance to its goal, how many physics steps had any edge beyond the
tolerance epsilon (4.20) (the soft constraint relaxed), and the deformation actually
achieved: the scale and rotation that best map the initial shape onto the final one
(least squares, Procrustes), next to the desired ones.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hocbf_swarm.geometry.formation import desired_offsets, formation_slots, formation_transform, obstacle_scale
from hocbf_swarm.geometry.obstacles import ObstacleArrays
from hocbf_swarm.spec import Scenario


def formation_metrics(scenario: Scenario, t: np.ndarray, p: np.ndarray, v: np.ndarray | None = None,
                      dead: set[int] | frozenset[int] = frozenset()) -> dict[str, Any]:
    """t (T,), p and v (T, N, d): the recorded trajectory. With an obstacle-driven
    deformation, the desired scale at each time is the one the obstacles allow at the true
    centre (the same function the robots evaluate on what they know). Robots in `dead` are
    left out: the formation is the survivors' (their edges, and their slots' centre)."""
    f = scenario.formation
    keep = np.array([i not in dead and j not in dead for i, j in f.edge_list()], dtype=bool)
    edges = np.array(f.edge_list(), dtype=int).reshape(-1, 2)[keep]
    scales: list[float | None] = [None] * len(t)
    if f.deformation.kind == "obstacles":
        obstacles = ObstacleArrays.from_obstacles(scenario.obstacles, scenario.dim)
        vel = v if v is not None else np.zeros_like(p)
        scales = [obstacle_scale(p[k].mean(axis=0), vel[k].mean(axis=0), obstacles, f) for k in range(len(t))]
    delta = np.stack([desired_offsets(f, float(tk), scenario.dim, sk)[keep] for tk, sk in zip(t, scales)])  # (T, E, d)
    errors = np.linalg.norm(p[:, edges[:, 0]] - p[:, edges[:, 1]] - delta, axis=2)  # (T, E)
    centre = p[-1].mean(axis=0)
    centre_goal = np.asarray(f.centre_goal, dtype=float)
    if dead:  # the survivors' centre against where their slots' centre should be
        live = [i for i in range(p.shape[1]) if i not in dead]
        centre = p[-1, live].mean(axis=0)
        centre_goal = centre_goal + formation_slots(f, float(t[-1]), scenario.dim, scales[-1])[live].mean(axis=0)
    reference = formation_slots(f, 0.0, scenario.dim)
    scale, angle = achieved_deformation(reference, p[-1] - centre)
    want_scale, want_angle, beta = formation_transform(f, float(t[-1]))
    if scales[-1] is not None:
        want_scale = scales[-1]
    achieved = np.array([achieved_deformation(reference, p[k] - p[k].mean(axis=0))[0] for k in range(len(t))])
    every = max(1, len(t) // 60)
    return {
        "formation_error_final": float(errors[-1].max()),
        "formation_error_max": float(errors.max()),
        "formation_error_rms": float(np.sqrt(np.mean(errors**2))),
        "formation_error_final_per_edge": [round(float(e), 5) for e in errors[-1]],
        "centre_goal_error": float(np.linalg.norm(centre - centre_goal)),
        "formation_robots": [i for i in range(p.shape[1]) if i not in dead],
        "tolerance_relaxed_steps": int(np.count_nonzero(errors.max(axis=1) > f.tolerance)),
        "formation_tolerance_m": f.tolerance,
        "deformation_final": {"scale": round(scale, 4), "angle_rad": round(angle, 4),
                              "desired_scale": round(want_scale, 4), "desired_angle_rad": round(want_angle, 4),
                              "morph_beta": round(beta, 4)},
        "scale_achieved_min": round(float(achieved.min()), 4),
        "scale_over_time": {"t_s": [round(float(x), 3) for x in t[::every]],
                            "achieved": [round(float(x), 4) for x in achieved[::every]],
                            "desired": [None if x is None else round(float(x), 4) for x in scales[::every]]},
        "_errors": errors,  # for the figure; dropped from summary.json
        "_scales": (achieved, scales),
    }


def achieved_deformation(reference: np.ndarray, current: np.ndarray) -> tuple[float, float]:
    """Scale s and angle theta minimising ||current - s R(theta) reference|| (both centred),
    in the horizontal plane."""
    a, b = reference[:, :2] - reference[:, :2].mean(axis=0), current[:, :2] - current[:, :2].mean(axis=0)
    dot = float(np.sum(a * b))
    cross = float(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]))
    norm = float(np.sum(a * a))
    if norm == 0.0:
        return 1.0, 0.0
    return float(np.hypot(dot, cross) / norm), float(np.arctan2(cross, dot))
