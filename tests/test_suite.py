"""Suites (hocbf_swarm/suite.py): cells, filters and errors; tables from rows."""

from __future__ import annotations

import pytest

from hocbf_swarm.scenario import ScenarioError
from hocbf_swarm.suite import aggregate, load_suite, stress_table, suite_cells, suite_sets


def test_the_stress_suite_expands_to_scenarios_x_networks_x_configs_x_seeds():
    suite = load_suite("stress")
    cells = suite_cells(suite)
    assert len(cells) == len(suite.scenarios) * len(suite.networks) * len(suite.configs) * suite.seeds
    assert {"none", "delay_100ms", "loss_30", "delay_100ms_loss_30", "bursts"} <= set(suite.networks)
    assert {"thesis", "recommended"} == set(suite.configs)
    assert len({c.name for c in cells if c.scenario == "swap8"}) == len(cells) // len(suite.scenarios)


def test_filters_and_grid_axes_narrow_or_widen_the_suite():
    suite = load_suite("stress")
    cells = suite_cells(suite, ["swap8"], ["none", "bursts"], ["recommended"], 2, ["control.backup_gamma=5,10"])
    assert len(cells) == 1 * 2 * 1 * 2 * 2
    one = cells[0]
    assert one.labels == {"network": "none", "config": "recommended", "control.backup_gamma": "5", "seed": "0"}
    assert "control.barrier=backup" in one.sets and one.sets[-1] == "seed=0"


@pytest.mark.parametrize("kwargs,needle", [
    ({"scenarios": ["swap9"]}, "--scenarios: unknown ['swap9']"),
    ({"networks": ["wifi"]}, "--networks: unknown ['wifi']"),
    ({"configs": ["magic"]}, "--configs: unknown ['magic']"),
])
def test_unknown_names_are_errors_that_list_what_there_is(kwargs, needle):
    with pytest.raises(ScenarioError, match=needle.replace("[", r"\[").replace("]", r"\]")):
        suite_cells(load_suite("stress"), **kwargs)


def test_an_unknown_suite_is_an_error():
    with pytest.raises(ScenarioError, match="no scenarios/nosuch/suite.toml"):
        load_suite("nosuch")


def rows():
    base = {"scenario": "swap8", "status": "completed", "robots": 8, "control_steps": 1000,
            "qp_infeasible_steps": 0, "qp_backup_steps": 0}
    return [
        {**base, "network": "none", "config": "thesis", "seed": 0, "collisions": 0, "goals_reached": 8,
         "min_h_robot": 0.02, "qp_infeasible_steps": 30},
        {**base, "network": "none", "config": "thesis", "seed": 1, "collisions": 2, "goals_reached": 6,
         "min_h_robot": -0.01, "qp_infeasible_steps": 10},
        {**base, "network": "none", "config": "recommended", "seed": 0, "collisions": 0, "goals_reached": 8,
         "min_h_robot": 0.03},
    ]


def test_aggregates_count_runs_with_collisions_goals_and_infeasible_rates():
    agg = aggregate(rows())
    thesis = agg[("swap8", "thesis", "none")]
    assert thesis["runs"] == 2 and thesis["runs_colliding"] == 1 and thesis["collisions"] == 2
    assert thesis["goals"] == pytest.approx(14 / 16) and thesis["min_h_robot"] == -0.01
    assert thesis["infeasible"] == pytest.approx(40 / 2000)
    assert agg[("swap8", "recommended", "none")]["runs_colliding"] == 0


def test_the_markdown_table_marks_colliding_cells():
    table = stress_table(rows())
    assert "### thesis" in table and "### recommended" in table
    assert "**1/2 (2)**, 88%" in table and "0/1 (0), 100%" in table


def test_a_suite_runs_in_process_unless_told_a_transport_or_realtime():
    assert suite_sets([]) == ["time.transport=inproc"]
    assert suite_sets(["seed=3"]) == ["time.transport=inproc", "seed=3"]
    assert suite_sets(["time.mode=lockstep"])[0] == "time.transport=inproc"
    assert suite_sets(["time.transport=zenoh"]) == ["time.transport=zenoh"]
    assert suite_sets(["time.mode=realtime"]) == ["time.mode=realtime"]
    cells = suite_cells(load_suite("stress"), scenarios=["swap8"], networks=["none"], configs=["thesis"],
                        sets=suite_sets([]))
    assert cells and all("time.transport=inproc" in c.sets for c in cells)
