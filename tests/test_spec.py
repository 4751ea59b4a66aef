"""The typed spec (hocbf_swarm/spec/), module by module: units, files and overrides, the tree
builder, the formation and network tables, the registry, the JSON Schema."""

from __future__ import annotations

import pytest

from hocbf_swarm.spec import registry
from hocbf_swarm.spec.build import parse
from hocbf_swarm.spec.files import apply_overrides, builtin_path, load_tree, read_file
from hocbf_swarm.spec.formation import FAILURE_RULES, TOPOLOGIES, Formation
from hocbf_swarm.spec.jsonschema import field_comments, table_schema
from hocbf_swarm.spec.network import Network
from hocbf_swarm.spec.schema import Control, Scenario
from hocbf_swarm.spec.units import ScenarioError, parse_fraction, parse_margin, parse_seconds

MINIMAL = {"robots": {"start": [[1.0, 1.0], [2.0, 1.0]], "goal": [[8.0, 8.0], [8.0, 1.0]]},
           "workspace": {"lower": [0.0, 0.0], "upper": [10.0, 10.0]}}


@pytest.mark.parametrize("text, seconds", [("50ms", 0.05), ("0.2s", 0.2), ("1500us", 0.0015), ("2min", 120.0),
                                           (0.03, 0.03), (" 7 MS ", 0.007)])
def test_durations_take_units(text, seconds):
    assert parse_seconds(text, "x") == pytest.approx(seconds)


@pytest.mark.parametrize("bad", ["fast", "-5ms", True, "nanms", float("inf")])
def test_a_bad_duration_names_the_key_and_the_value(bad):
    with pytest.raises(ScenarioError, match=r"^network.delay: .*\(got "):
        parse_seconds(bad, "network.delay")


def test_probabilities_and_margins():
    assert parse_fraction("20%", "p") == 0.2 and parse_fraction(0.5, "p") == 0.5
    with pytest.raises(ScenarioError, match="must be a probability"):
        parse_fraction("120%", "network.loss")
    assert parse_margin("auto", "m") == "auto" and parse_margin(0.05, "m") == 0.05
    with pytest.raises(ScenarioError, match='or "auto"'):
        parse_margin(-1, "control.margin")


def test_overrides_set_keys_by_dotted_path_and_refuse_what_is_not_there():
    tree = apply_overrides(MINIMAL, ["robots.d_safe=0.5", "robots.start.1=[3.0, 1.0]", "time.mode=lockstep"])
    assert tree["robots"]["d_safe"] == 0.5 and tree["robots"]["start"][1] == [3.0, 1.0]
    assert tree["time"] == {"mode": "lockstep"} and MINIMAL["robots"].get("d_safe") is None  # a copy
    with pytest.raises(ScenarioError, match="index '7' out of range"):
        apply_overrides(MINIMAL, ["robots.start.7=[1, 1]"])
    with pytest.raises(ScenarioError, match="expected KEY=VALUE"):
        apply_overrides(MINIMAL, ["robots.d_safe"])


def test_files_are_read_by_name_path_or_json(tmp_path):
    assert load_tree("crossing")["name"] == "crossing"
    assert read_file(builtin_path("stress/swap8"))["name"]
    (tmp_path / "s.json").write_text('{"name": "x"}')
    assert read_file(tmp_path / "s.json") == {"name": "x"}
    with pytest.raises(ScenarioError, match="not valid TOML"):
        (tmp_path / "bad.toml").write_text("[robots\n")
        read_file(tmp_path / "bad.toml")


def test_parse_builds_frozen_typed_tables_and_refuses_unknown_keys():
    s = parse(MINIMAL)
    assert isinstance(s, Scenario) and isinstance(s.control, Control) and s.n_robots == 2
    assert s.steps_per_control == 10 and s.control_period_s == 0.02 and s.n_steps == 15000
    with pytest.raises(ScenarioError, match=r"robots.dsafe: unknown key; known keys here: .*d_safe"):
        parse(apply_overrides(MINIMAL, ["robots.dsafe=0.4"]))
    with pytest.raises(ScenarioError, match=r"robots.start.0: is within r_safe=0.2 of a workspace wall"):
        parse(apply_overrides(MINIMAL, ["robots.start.0=[0.1, 5.0]"]))
    assert parse(s.to_dict()) == s  # the resolved tree reads back as the same scenario


def test_the_formation_table_checks_its_graph_and_topology():
    assert {"distributed", "switched"} <= set(TOPOLOGIES) and "succession" in FAILURE_RULES
    tree = {**MINIMAL, "formation": {"count": 2, "centre_start": [2.0, 2.0], "centre_goal": [7.0, 7.0],
                                     "shape": {"kind": "line", "length": 1.0}}}
    del tree["robots"]
    tree["robots"] = {}
    s = parse(tree)
    assert isinstance(s.formation, Formation) and s.formation.edge_list() == [(0, 1)]
    with pytest.raises(ScenarioError, match="formation.edges"):
        parse(apply_overrides(tree, ['formation.graph="edges"', "formation.edges=[[0, 5]]"]))


def test_the_network_table_bounds_its_delays():
    n = parse(apply_overrides(MINIMAL, ["network.delay=40ms", "network.jitter=10ms"])).network
    assert isinstance(n, Network) and n.delay_bound_s("share") == pytest.approx(0.05)
    assert n.delay_bound_s("act") == 0.0 and n.act_faultless()
    normal = parse(apply_overrides(MINIMAL, ["network.jitter=10ms", 'network.jitter_distribution="normal"'])).network
    assert normal.delay_bound_s("share") is None  # unbounded


def test_the_registry_finds_entry_points_and_in_process_registrations():
    assert {"hocbf", "braking", "backup"} <= set(registry.names("barrier"))
    assert registry.load("estimator", "last").name == "last"
    with pytest.raises(registry.RegistryError, match=r"unknown model 'tank'; known: \[.*'unicycle'"):
        registry.load("model", "tank")

    class Mine:
        name = "mine"

    registry.register("estimator", "mine", Mine)
    try:
        assert "mine" in registry.names("estimator") and registry.load("estimator", "mine") is Mine
        assert parse(apply_overrides(MINIMAL, ["estimator=mine"])).estimator == "mine"
    finally:
        registry.unregister("estimator", "mine")
    with pytest.raises(ScenarioError, match="estimator: must be one of"):
        parse(apply_overrides(MINIMAL, ["estimator=mine"]))
    with pytest.raises(ValueError, match="kind must be one of"):
        registry.names("planner")


def test_the_schema_of_a_table_carries_its_comments_and_defaults():
    schema = table_schema(Control, {})
    assert schema["properties"]["gamma"]["default"] == 1.5 and schema["additionalProperties"] is False
    assert "alpha_1" in field_comments(Control)["gamma"]
    assert schema["properties"]["margin"]["anyOf"][1] == {"const": "auto"}
