"""Obstacle kinds (geometry/obstacle_kinds.py): one class per kind, used by the monitor, the
robots' rows, the scenario's validation, the figures and the viewer. The segment kind is the
proof that a new kind is one class: it reaches every part through the registry."""

from __future__ import annotations

import json
import subprocess
import sys
import warnings
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from barrier_helpers import static_rows
from conftest import runs_two_at_a_time

from hocbf_swarm import scenario as scen
from hocbf_swarm.geometry.obstacle_kinds import distances
from hocbf_swarm.geometry.obstacles import ObstacleArrays, obstacle_h
from hocbf_swarm.models import model_named

SEGMENT = SimpleNamespace(kind="segment", ends=((2.0, 1.0), (5.0, 3.0)), radius=0.15, lower=None, upper=None,
                          centre=None)
BOX = SimpleNamespace(kind="box", lower=(1.0, 4.0), upper=(2.0, 5.0), centre=None, radius=None, ends=None)
CIRCLE = SimpleNamespace(kind="circle", centre=(6.0, 6.0), radius=0.5, lower=None, upper=None, ends=None)


def brute_distance(p, o, samples=20001):
    """Distance to the obstacle's set by dense sampling (of the segment's axis, the box's
    boundary, the circle's rim)."""
    if o.kind == "segment":
        t = np.linspace(0, 1, samples)[:, None]
        pts = np.asarray(o.ends[0]) + t * (np.subtract(o.ends[1], o.ends[0]))
        return max(np.min(np.linalg.norm(pts - p, axis=1)) - o.radius, 0.0)
    if o.kind == "circle":
        return max(np.linalg.norm(p - np.asarray(o.centre)) - o.radius, 0.0)
    return float(np.linalg.norm(p - np.clip(p, o.lower, o.upper)))


def test_every_kind_s_distance_matches_brute_force():
    rng = np.random.default_rng(0)
    p = rng.uniform(0, 7, (200, 2))
    obstacles = [BOX, SEGMENT, CIRCLE]
    d = distances(p, obstacles)
    for k, o in enumerate(obstacles):
        truth = np.array([brute_distance(q, o) for q in p])
        assert np.allclose(d[:, k], truth, atol=1e-3), o.kind
    h = obstacle_h(p, ObstacleArrays.from_obstacles(obstacles, 2), 0.2)
    assert np.allclose(h, d**2 - 0.04)  # columns in scenario order, whatever the kind


def true_h(y: np.ndarray, o, D: float) -> float:
    """The barrier each kind's row enforces, from its geometry alone: ||y - c||^2 - (rho + D)^2
    for a circle, dist(y, O)^2 - (thickness + D)^2 for the others."""
    if o.kind == "circle":
        return float(np.sum((y - np.asarray(o.centre)) ** 2) - (o.radius + D) ** 2)
    half = (o.radius or 0.0) if o.kind == "segment" else 0.0
    return float(distances(y[None, :], [o])[0, 0] + half) ** 2 - (half + D) ** 2


@pytest.mark.parametrize("kind", ["box", "circle", "segment"])
@pytest.mark.parametrize("name", ["double_integrator", "unicycle", "diff_drive", "omni", "unicycle_dynamic"])
def test_every_kind_s_row_holds_psi_along_every_model_s_true_flow(name, kind):
    """Each kind's row (agents/barriers/hocbf.py: boxes and circles in closed form, the other
    kinds through their closest point): A u - b = psi
    (h' + gamma h at relative degree 1, h'' + 2 gamma h' + gamma^2 h at 2) against finite
    differences of the kind's true h along the model's true dynamics, in and beyond the
    obstacle's span."""
    m = model_named(name)
    obstacle = {"box": BOX, "circle": CIRCLE, "segment": SEGMENT}[kind]
    rng = np.random.default_rng(3)
    gamma, D = 1.4, 0.35
    checked = 0
    for _ in range(60):
        x = np.zeros((1, len(m.state_names)))
        x[0, :2] = rng.uniform(0.0, 7.0, 2)
        if name == "double_integrator":
            x[0, 2:] = rng.normal(0, 0.5, 2)
        else:
            x[0, 2] = rng.uniform(-np.pi, np.pi)
            if len(m.state_names) > 3:
                x[0, 3] = rng.uniform(-0.8, 0.8)
        A_poly, b_poly = m.input_polytope()
        u = rng.uniform(-1, 1, (1, A_poly.shape[1])) * np.min(b_poly) / np.sqrt(A_poly.shape[1])
        y = m.output(x)[0][0]
        if distances(y[None, :], [obstacle])[0, 0] < 0.05:  # on or inside: h is not smooth there
            continue
        rows = static_rows(m, x[0], obstacle, D, gamma)
        psi = float((rows.A @ u[0])[0] - rows.b[0])

        def h(t):
            return true_h(m.output(m.step(x, u, t))[0][0], obstacle, D)

        e = 1e-4
        h0, hp, hm = h(0.0), h(e), h(-e)
        h_dot, h_ddot = (hp - hm) / (2 * e), (hp - 2 * h0 + hm) / e**2
        truth = h_dot + gamma * h0 if m.relative_degree == 1 else h_ddot + 2 * gamma * h_dot + gamma**2 * h0
        assert psi == pytest.approx(truth, rel=1e-3, abs=1e-3)
        checked += 1
    assert checked >= 30


@pytest.mark.parametrize("table,key,value", [
    ({"kind": "segment"}, "obstacles.0.ends", None),
    ({"kind": "segment", "ends": [[1.0, 1.0], [1.0, 1.0]]}, "obstacles.0.ends", "[[1.0, 1.0], [1.0, 1.0]]"),
    ({"kind": "segment", "ends": [[1.0, 1.0]]}, "obstacles.0.ends", "[[1.0, 1.0]]"),
    ({"kind": "segment", "ends": [[1.0, 1.0], [2.0, 2.0]], "lower": [0.0, 0.0]}, "obstacles.0.lower", "[0.0, 0.0]"),
    ({"kind": "segment", "ends": [[1.0, 1.0], [2.0, 2.0]], "radius": -0.1}, "obstacles.0.radius", "-0.1"),
    ({"kind": "box", "lower": [1.0, 1.0], "upper": [2.0, 2.0], "ends": [[1.0, 1.0], [2.0, 2.0]]}, "obstacles.0.ends",
     "does not apply to a box"),
])
def test_a_bad_obstacle_table_names_its_key(table, key, value):
    data = scen.read_file(scen.builtin_path("case_study"))
    data["obstacles"] = [table]
    with pytest.raises(scen.ScenarioError) as err:
        scen.from_dict(data)
    assert str(err.value).startswith(key + ":"), err.value
    if value is not None:
        assert value in str(err.value)


def test_the_double_integrator_s_closed_form_barriers_refuse_a_segment():
    data = scen.read_file(scen.builtin_path("case_study"))
    data["obstacles"] = [{"kind": "segment", "ends": [[4.0, 2.0], [6.0, 4.0]]}]
    data["control"]["barrier"] = "backup"
    with pytest.raises(scen.ScenarioError, match="obstacles.0.kind: the backup barrier knows the kinds box, circle"):
        scen.from_dict(data)


SLANTED_WALLS = """
name = "slanted_walls"
duration_s = 19.0
[workspace]
lower = [0.0, 0.0]
upper = [10.0, 10.0]
[robots]
start = [[1.0, 1.0], [2.5, 1.0], [1.0, 2.5], [2.5, 2.5], [1.75, 1.75]]
goal  = [[9.0, 9.0], [1.5, 9.0], [9.0, 1.5], [6.0, 9.0], [9.0, 5.5]]
d_safe = 0.4
r_safe = 0.2
[control]
gamma = 2.0
max_neighbours = 4
deadlock_after_s = 1.0
[[obstacles]]
kind = "segment"
ends = [[3.5, 5.0], [5.0, 7.0]]
radius = 0.1
[[obstacles]]
kind = "segment"
ends = [[5.5, 3.5], [7.5, 2.5]]
"""


def run_slanted(out: Path, model: str) -> dict:
    """The slanted-walls scenario with `model`, in process (the multi-process run bit for bit:
    tests/test_inproc.py), in lockstep."""
    out.mkdir(parents=True)
    path = out.parent / f"{out.name}.toml"
    path.write_text(SLANTED_WALLS)
    done = subprocess.run([sys.executable, "-m", "hocbf_swarm", "run", str(path), "--out", str(out), "--quiet",
                           "--set", "time.mode=lockstep", "--set", "time.transport=inproc",
                           "--set", f"robots.model={model}"],
                          capture_output=True, text=True, timeout=300, start_new_session=True)
    assert done.returncode == 0, done.stderr[-2000:]
    return {**json.loads((out / "summary.json").read_text()), "run_dir": str(out)}


@pytest.fixture(scope="module")
def slanted_runs(tmp_path_factory):
    """Both models' runs, two at a time (tests/conftest.py)."""
    yield from runs_two_at_a_time(run_slanted, tmp_path_factory.mktemp("slanted"),
                                  {model: (model,) for model in ("double_integrator", "unicycle")})


@pytest.mark.parametrize("model", ["double_integrator", "unicycle"])
def test_a_swarm_crosses_slanted_walls(slanted_runs, model, tmp_path):
    """The segment kind end to end: validated, kept by the robots' rows (the double
    integrator's HOCBF and a unicycle's), certified by the world, drawn in the figures."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", scen.ScenarioWarning)
        (tmp_path / "slanted.toml").write_text(SLANTED_WALLS)
        assert scen.load(tmp_path / "slanted.toml").obstacles[0].kind == "segment"
    s = slanted_runs[model].result()
    out = Path(s["run_dir"])
    assert s["collisions"] == 0 and s["min_h_obstacle"] >= 0, s["collision_events"]
    assert s["goals_reached"] == 5, s["final_goal_distance_m"]
    assert s["min_h_obstacle"] < 1.0  # the walls were in the way: the barrier acted
    assert (out / "fig3_2_trajectories.png").stat().st_size > 10_000
