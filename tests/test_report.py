"""Per-cell statistics over seeds (hocbf_swarm/report.py): the Wilson interval and the grouping."""

from __future__ import annotations

import pytest

from hocbf_swarm.report import cell_stats, wilson


@pytest.mark.parametrize("k,n,low,high", [
    (0, 10, 0.0, 0.2775),     # the rule of three's neighbour: 0 of 10 still allows 28 %
    (5, 10, 0.2366, 0.7634),
    (10, 10, 0.7225, 1.0),
    (1, 20, 0.0089, 0.2361),
    (0, 1, 0.0, 0.7935),
])
def test_the_wilson_interval_matches_its_published_values(k, n, low, high):
    lo, hi = wilson(k, n)
    assert lo == pytest.approx(low, abs=1e-4) and hi == pytest.approx(high, abs=1e-4)


def test_no_runs_say_nothing():
    assert wilson(0, 0) == (0.0, 1.0)


def test_cells_group_the_seeds_and_count_colliding_runs_not_collisions():
    rows = [{"estimator": "last", "seed": s, "collisions": c, "min_h_robot": h, "goals_reached": g, "robots": 6,
             "status": "completed"}
            for s, (c, h, g) in enumerate([(0, 0.1, 6), (3, -0.02, 5), (0, 0.3, 6), (1, -0.01, 6)])]
    rows += [{"estimator": "zero", "seed": 0, "collisions": 0, "min_h_robot": 0.2, "goals_reached": 6, "robots": 6,
              "status": "completed"}]
    last, zero = cell_stats(rows, ["estimator"])
    assert last["runs"] == 4 and last["colliding_runs"] == 2 and last["p_collision"] == 0.5
    assert (last["p_collision_ci_low"], last["p_collision_ci_high"]) == pytest.approx(wilson(2, 4))
    assert last["min_h_robot_min"] == -0.02 and last["goals_rate"] == pytest.approx(23 / 24)
    assert zero["runs"] == 1 and zero["p_collision"] == 0.0


def test_a_cell_with_degraded_runs_is_flagged_in_the_table():
    import io

    from hocbf_swarm.report import print_cells

    rows = [{"estimator": "last", "seed": s, "collisions": 0, "min_h_robot": 0.1, "goals_reached": 6, "robots": 6,
             "status": "completed", "health": h} for s, h in enumerate(["ok", "degraded", "ok"])]
    rows += [{"estimator": "zero", "seed": 0, "collisions": 0, "min_h_robot": 0.2, "goals_reached": 6, "robots": 6,
              "status": "completed", "health": "ok"}]
    stats = cell_stats(rows, ["estimator"])
    assert [c["degraded_runs"] for c in stats] == [1, 0]
    out = io.StringIO()
    print_cells(stats, ["estimator"], out)
    lines = out.getvalue().splitlines()
    assert "DEGRADED 1/3" in lines[1] and lines[2].rstrip().endswith("ok")
    assert "1 of 2 cells hold degraded runs" in lines[-1]
