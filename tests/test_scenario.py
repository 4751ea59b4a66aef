"""Scenario loading: defaults, overrides, and errors that name the key and the value."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from hocbf_swarm import scenario as scen


def write(tmp_path, text):
    path = tmp_path / "s.toml"
    path.write_text(text)
    return path


MINIMAL = """
[workspace]
lower = [0.0, 0.0]
upper = [10.0, 10.0]
[robots]
start = [[1.0, 1.0], [3.0, 1.0]]
goal = [[9.0, 9.0], [8.0, 2.0]]
"""


def test_the_default_scenario_is_the_case_study():
    s = scen.load()
    assert s.name == "case_study" and s.n_robots == 5 and s.dim == 2
    assert sum(o.kind == "box" for o in s.obstacles) == 2
    assert s.workspace.walls and s.workspace.lower == (0.0, 0.0) and s.workspace.upper == (10.0, 10.0)
    assert all(x < 5 and y < 5 for x, y in s.robots.start)  # lower left


def test_builtin_scenarios_load_by_name():
    assert scen.load("crossing").name == "crossing"


def test_minimal_file_gets_documented_defaults(tmp_path):
    s = scen.load(write(tmp_path, MINIMAL))
    assert s.robots.d_safe == 0.4 and s.control.rate_hz == 50.0 and s.estimator == "last"


def test_set_overrides_by_dotted_path():
    s = scen.load(None, ["robots.d_safe=0.3", "control.inter_robot=false", "obstacles.0.upper=[5.0, 7.6]",
                         "name=renamed"])
    assert s.robots.d_safe == 0.3 and s.control.inter_robot is False
    assert s.obstacles[0].upper == (5.0, 7.6) and s.name == "renamed"


@pytest.mark.parametrize("override,needle", [
    (["robots.d_safe=-1"], "robots.d_safe: must be > 0 (got -1"),
    (["robots.dsafe=0.3"], "robots.dsafe: unknown key"),
    (["control.rate_hz=fast"], "control.rate_hz: must be a number (got 'fast')"),
    (["control.inter_robot=1"], "control.inter_robot: must be true or false (got 1)"),
    (["estimator=magic"], "estimator: must be one of"),
    (["obstacles.0.kind=blob"], "obstacles.0.kind: must be one of ['box', 'circle', 'segment'] (got 'blob')"),
    (["obstacles.7.kind=box"], "index '7' out of range"),
    (["robots.start.0=[1.0]"], "robots.start.0: must have 2 components"),
    (["robots.start.1=[1.1, 1.1]"], "robots 0 and 1 start"),
    (["robots.start.0=[4.0, 6.0]"], "robots.start.0: is within r_safe=0.2 of obstacles.0"),
    (["robots.start.0=[0.1, 5.0]"], "of a workspace wall"),
    (["workspace.upper=[0.0, 10.0]"], "workspace.upper: must exceed"),
    (["dim=4"], "dim: must be 2 or 3 (got 4)"),
    (["duration_s=nan"], "duration_s: must be finite"),
    (["robots.goal=[[1.0, 1.0]]"], "robots.goal: needs one goal per robot"),
    (["noequals"], "expected KEY=VALUE"),
    (["time.wait=busy"], "time.wait: must be 'auto', 'spin' or 'sleep' (got 'busy')"),
    (["time.deadline_s=0"], "time.deadline_s: must be > 0"),
    (["robots.goal.1=[4.0, 6.0]"], "robots.goal.1: is within r_safe=0.2 of obstacles.0 (got [4.0, 6.0])"),
    (["robots.goal.0=[9.9, 5.0]"], "robots.goal.0: is within r_safe=0.2 of a workspace wall"),
    (["robots.goal.2=[11.0, 5.0]"], "robots.goal.2: is outside the workspace"),
    (["robots.goal.1=[9.1, 9.1]"], "robots 0 and 1 have goals 0.141 m apart"),
    (["control.margin=lots"], 'control.margin: must be a distance >= 0 in metres, or "auto" (got \'lots\')'),
    (["control.margin=-0.1"], "control.margin: must be a distance >= 0"),
    (["control.barrier=magic"], "control.barrier: must be one of ['backup', 'braking', 'hocbf'] (got 'magic')"),
    (["control.backup_gamma=80"], "control.backup_gamma: must be at most rate_hz=50.0"),
    (["robots.start_jitter=-0.1"], "robots.start_jitter: must be >= 0"),
    (["robots.start_jitter=5.0"], "(after robots.start_jitter)"),
    (["estimator=split_predikt"], "estimator: must be one of"),
])
def test_errors_name_the_key_and_the_value(override, needle):
    with pytest.raises(scen.ScenarioError) as err:
        scen.load(None, override)
    assert needle in str(err.value)


def test_unknown_top_level_key_in_a_file_is_an_error(tmp_path):
    with pytest.raises(scen.ScenarioError, match=r"durration_s: unknown key.*\(got 5\)"):
        scen.load(write(tmp_path, "durration_s = 5\n" + MINIMAL))


def test_invalid_toml_names_the_file(tmp_path):
    with pytest.raises(scen.ScenarioError, match="not valid TOML"):
        scen.load(write(tmp_path, "[robots\n"))


def test_a_missing_required_key_is_named(tmp_path):
    with pytest.raises(scen.ScenarioError, match="robots.goal: needs one goal per robot"):
        scen.load(write(tmp_path, MINIMAL.replace("goal = [[9.0, 9.0], [8.0, 2.0]]", "")))


def test_the_resolved_scenario_round_trips_through_json(tmp_path):
    s = scen.load(None, ["robots.u_max=3.0"])
    path = tmp_path / "scenario.json"
    path.write_text(json.dumps(s.to_dict()))
    assert scen.load(path) == s


def test_lockstep_spins_only_while_the_swarm_fits_the_cpus(monkeypatch):
    from hocbf_swarm.spec import schema

    monkeypatch.setattr(schema.os, "cpu_count", lambda: 2)
    auto = scen.TimeConfig(mode="lockstep")
    assert auto.spins(6) and not auto.spins(7)  # 5 robots and the world on 2 CPUs spin; 6 do not
    assert scen.TimeConfig(wait="sleep").spins(2) is False
    assert scen.TimeConfig(wait="spin").spins(100) is True


def test_margin_auto_and_the_new_barriers_load():
    s = scen.load(None, ["control.margin=auto", "control.barrier=backup", "estimator=split_predict"])
    assert s.control.margin == "auto" and s.control.barrier == "backup"
    assert scen.load(None, ["control.margin=0.05"]).control.margin == 0.05


def test_start_jitter_is_a_function_of_the_seed_alone():
    a = scen.load("swap_circle", ["robots.start_jitter=0.05", "seed=3"]).starts
    b = scen.load("swap_circle", ["robots.start_jitter=0.05", "seed=3", "network.loss=20%"]).starts
    c = scen.load("swap_circle", ["robots.start_jitter=0.05", "seed=4"]).starts
    nominal = np.asarray(scen.load("swap_circle").robots.start)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert 0 < np.abs(a - nominal).max() <= 0.05
    assert np.array_equal(scen.load("swap_circle").starts, nominal)


def test_a_sensing_radius_too_short_to_brake_in_warns_with_the_numbers():
    with pytest.warns(scen.ScenarioWarning, match=r"robots.sensing_radius=2.0 m is below the 3.6\d m"):
        scen.load("swap_circle", ["robots.sensing_radius=2.0"])
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        scen.load("swap_circle")  # R = 5 m covers it


def test_the_rule_counts_the_configured_delay():
    fresh, closing = scen.sensing_radius_needed(scen.load("swap_circle"))
    late, _ = scen.sensing_radius_needed(scen.load("swap_circle", ["network.delay=100ms"]))
    assert late == pytest.approx(fresh + closing * 0.1)


def test_every_stress_scenario_loads_and_needs_no_more_sensing_radius_than_it_has():
    import warnings
    from pathlib import Path
    names = sorted(p.stem for p in (Path(scen.builtin_path("stress/swap8")).parent).glob("*.toml")
                   if p.stem != "suite")
    assert len(names) >= 9
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for name in names:
            # crowd20's R is below the rule on purpose: it holds there only with the speed bounded
            bounded = ["control.speed_limit=auto"] if name == "crowd20" else []
            for sets in ([], ["network.delay=100ms"]):
                s = scen.load(f"stress/{name}", [*bounded, *sets])
                assert s.time.mode == "lockstep" and s.robots.start_jitter > 0, name
    with pytest.warns(scen.ScenarioWarning, match="robots.sensing_radius=4.0 m is below"):
        scen.load("stress/crowd20")


@pytest.mark.parametrize("item, key, fragment", [
    ('faults.process=[{robot=9, at_s=5, action="kill"}]', "faults.process.0.robot", "below the 5 robots"),
    ('faults.process=[{robot=1, at_s=5, action="nuke"}]', "faults.process.0.action", "'kill', 'stop', 'cont'"),
    ('faults.process=[{robot=1, at_s=50, action="kill"}]', "faults.process.0.at_s", "duration_s=20"),
    ('faults.process=[{robot=1, action="kill"}]', "faults.process.0.at_s", "missing"),
    ('faults.process=[{robot=true, at_s=1, action="kill"}]', "faults.process.0.robot", "an integer"),
])
def test_a_bad_process_fault_names_the_key_and_the_value(item, key, fragment):
    with pytest.raises(scen.ScenarioError, match=re.escape(key)) as err:
        scen.load(None, [item])
    assert fragment in str(err.value)


def test_process_faults_load_with_units_and_sweep_by_index():
    s = scen.load(None, ['faults.process=[{robot=2, at_s="1500ms", action="stop"}, {robot=2, at_s=4, action="cont"}]',
                    "faults.process.0.at_s=2s"])
    assert [(f.robot, f.at_s, f.action) for f in s.faults.process] == [(2, 2.0, "stop"), (2, 4.0, "cont")]
