"""The soak benchmark's table: growth after the first mark, per process."""

import math

from hocbf_swarm.soak import growth_table


def test_growth_is_measured_from_the_first_mark():
    marks = [{"wall_s": 60, "rss_mb": {"world": 100.0, "robot-0": 50.0}, "cpu_pct": {"world": 10, "robot-0": 5}},
             {"wall_s": 120, "rss_mb": {"world": 110.0, "robot-0": 50.0}, "cpu_pct": {"world": 11, "robot-0": 5}}]
    table, worst = growth_table(marks)
    assert worst == 10.0
    assert "| world | 100.0 | 110.0 | +10.00 % | 11.0 |" in table
    assert "| robot-0 | 50.0 | 50.0 | +0.00 % | 5.0 |" in table


def test_one_mark_is_not_a_growth():
    table, worst = growth_table([{"wall_s": 60, "rss_mb": {"world": 1.0}, "cpu_pct": {"world": 1}}])
    assert math.isnan(worst) and "fewer than two marks" in table
