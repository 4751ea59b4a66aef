"""The model seam wired through (issue 11): scenario keys, messages, the world's fleet and
command checks, and each model's controller against its own input polytope."""

from __future__ import annotations

import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest

from hocbf_swarm import scenario as scen
from hocbf_swarm.agents.controller import Controller
from hocbf_swarm.agents.estimators import PeerState
from hocbf_swarm.models.config import robot_models
from hocbf_swarm.models.fleet import Fleet
from hocbf_swarm.protocol.messages import Actuation, Dims, Rejected, Sense, decode, encode

MODELS = ["unicycle", "diff_drive", "omni", "unicycle_dynamic"]


def load(*overrides: str):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", scen.ScenarioWarning)
        return scen.load("case_study", list(overrides))


@pytest.mark.parametrize("overrides,key,value", [
    (["robots.model=hovercraft"], "robots.model", "hovercraft"),
    (['robots.models=["omni"]'], "robots.models", "['omni']"),
    (['robots.models=["omni", "omni", "tank", "omni", "omni"]'], "robots.models.2", "tank"),
    (["robots.model_params.unicycle.vmax=1"], "robots.model_params.unicycle.vmax", "1"),
    (["robots.model_params.unicycle.v_max=-1"], "robots.model_params.unicycle.v_max", "-1"),
    (["robots.model_params.diff_drive.v_max=1"], "robots.model_params.diff_drive.v_max", "1"),
    (["robots.model_params.tank.v_max=1"], "robots.model_params.tank", "v_max"),
    (["robots.model_params.double_integrator.u_max=1"], "robots.model_params.double_integrator", "u_max"),
    (["robots.model=omni", "control.barrier=braking"], "control.barrier", "braking"),
])
def test_bad_model_keys_name_the_key_and_the_value(overrides, key, value):
    with pytest.raises(scen.ScenarioError) as err:
        load(*overrides)
    message = str(err.value)
    assert message.startswith(key + ":") and value in message, message


def test_planar_models_refuse_three_dimensions():
    data = scen.read_file(scen.builtin_path("case_study"))
    data["dim"] = 3
    data["robots"]["start"] = [[*p, 1.0] for p in data["robots"]["start"]]
    data["robots"]["goal"] = [[*p, 1.0] for p in data["robots"]["goal"]]
    data["workspace"] = {"lower": [0.0, 0.0, 0.0], "upper": [10.0, 10.0, 2.0]}
    data["obstacles"] = []
    data["robots"]["model"] = "unicycle"
    with pytest.raises(scen.ScenarioError, match="robots.model: .*planar"):
        scen.from_dict(data)


def test_model_params_reach_the_model_and_the_double_integrator_keeps_its_keys():
    s = load("robots.models=['double_integrator', 'unicycle', 'diff_drive', 'omni', 'unicycle_dynamic']",
             "robots.model_params.unicycle.v_max=0.5", "robots.u_max=1.5")
    models = robot_models(s)
    assert [m.name for m in models] == ["double_integrator", "unicycle", "diff_drive", "omni", "unicycle_dynamic"]
    assert models[1].v_max == 0.5 and models[0].u_max == 1.5 and models[0].dim == 2
    assert s.model_names[1:] == ["unicycle", "diff_drive", "omni", "unicycle_dynamic"]
    assert load().model_names == ["double_integrator"] * 5


def test_sensing_carries_the_model_state_and_actuation_the_model_inputs():
    sense = Sense(2, 10, 0.02, np.array([1.0, 2.0]), np.array([0.1, 0.0]), x=np.array([0.7, 0.3]))
    back = decode(encode(sense), "sense", Dims(2, 2, 2), 2)
    assert np.array_equal(back.x, [0.7, 0.3])
    with pytest.raises(Rejected, match="bad_length"):
        decode(encode(sense), "sense", Dims(2, 2, 1), 2)  # a unicycle expects theta alone
    act = Actuation(1, 3, 0.06, np.array([0.5, -0.5, 0.25]), "solved", 12.0, ())
    assert np.array_equal(decode(encode(act), "act", Dims(2, 3, 0), 1).u, act.u)
    with pytest.raises(Rejected, match="bad_length"):
        decode(encode(act), "act", 2, 1)  # a double integrator's 2 inputs


def test_the_world_rejects_commands_beyond_a_model_s_wheel_limits():
    from hocbf_swarm.world.world import World

    s = load("robots.models=['double_integrator', 'unicycle', 'diff_drive', 'omni', 'unicycle_dynamic']")
    world = World(s, Path(tempfile.mkdtemp()))
    world.check_command(3, np.array([0.9, -0.9, 0.5]))  # omni, rim speeds <= 1 m/s
    with pytest.raises(Rejected, match="input_bound"):
        world.check_command(3, np.array([1.2, 0.0, 0.0]))
    with pytest.raises(Rejected, match="input_bound"):
        world.check_command(2, np.array([25.0, 0.0]))  # diff drive, 20 rad/s wheels
    with pytest.raises(Rejected, match="input_bound"):
        world.check_command(0, np.array([3.0, 0.0]))  # the double integrator's ||u|| <= 2


def test_the_fleet_steps_each_robot_as_its_own_model():
    s = load("robots.models=['double_integrator', 'unicycle', 'diff_drive', 'omni', 'unicycle_dynamic']")
    models = robot_models(s)
    fleet = Fleet(models)
    rng = np.random.default_rng(0)
    x = fleet.initial_state(np.asarray(s.starts), np.asarray(s.robots.goal))
    x[:, :2] += rng.normal(size=(5, 2))
    x[4, 3] = 0.4  # the dynamic unicycle moving
    u = np.zeros((5, fleet.nu_max))
    for i, m in enumerate(models):
        A, b = m.input_polytope()
        u[i, :A.shape[1]] = 0.3 * rng.uniform(-1, 1, A.shape[1]) * np.min(b)
    after = fleet.step(x, u, 0.01)
    for i, m in enumerate(models):
        nx, nu = len(m.state_names), len(m.input_names)
        assert np.array_equal(after[i, :nx], m.step(x[i:i + 1, :nx], u[i:i + 1, :nu], 0.01)[0])
        assert np.all(after[i, nx:] == 0.0)


@pytest.mark.parametrize("name", MODELS)
def test_the_controller_keeps_every_input_inside_the_model_s_polytope(name):
    """Random states around crowded neighbours: each input the controller returns lies in the
    model's input set exactly (wheel-speed boxes, tolerance 1e-9), solved or braking."""
    s = load(f"robots.model={name}")
    ctrl = Controller(s, 0)
    m = ctrl.model
    rng = np.random.default_rng(1)
    statuses = set()
    for _ in range(200):
        x = np.zeros(len(m.state_names))
        x[:2] = rng.uniform(1.0, 9.0, 2)
        x[2] = rng.uniform(-np.pi, np.pi)
        if len(x) > 3:
            x[3] = rng.uniform(-1.0, 1.0)
        peers = [PeerState(j, 1, 0.0, x[:2] + rng.normal(0, 0.8, 2), rng.normal(0, 0.5, 2), rng.normal(0, 0.5, 2))
                 for j in range(1, 5)]
        out = ctrl.step(x, peers, 0.0)
        statuses.add(out.status.value)
        assert m.admissible(out.u[None, :], 1e-9)[0], (out.u, out.status)
    assert "solved" in statuses


@pytest.mark.parametrize("name", MODELS)
def test_a_solved_input_meets_every_barrier_row(name):
    """The rows the QP was given hold at the input it returned (to the solver's tolerance):
    the transformation to the output space and back loses nothing."""
    s = load(f"robots.model={name}")
    ctrl = Controller(s, 0)
    m = ctrl.model
    rng = np.random.default_rng(2)
    checked = 0
    for _ in range(100):
        x = np.zeros(len(m.state_names))
        x[:2] = rng.uniform(1.0, 9.0, 2)
        x[2] = rng.uniform(-np.pi, np.pi)
        if len(x) > 3:
            x[3] = rng.uniform(0.2, 1.0)
        peers = [PeerState(j, 1, 0.0, x[:2] + rng.normal(0, 1.0, 2), rng.normal(0, 0.3, 2), np.zeros(2))
                 for j in range(1, 5)]
        out = ctrl.step(x, peers, 0.0)
        if out.status.value != "solved":
            continue
        A, b = ctrl.last_rows
        scale = np.linalg.norm(A, axis=1)
        assert np.all((A @ out.u - b) / np.maximum(scale, 1e-12) >= -1e-3)
        checked += 1
    assert checked > 50
