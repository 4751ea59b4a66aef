"""A sweep's figures follow its grid: the keys that vary, in the grid's order, x, y and a panel each."""

from __future__ import annotations

import itertools

import pytest

from hocbf_swarm.report import cell_stats, plot_probability
from hocbf_swarm.sweep import plot_sweep
from hocbf_swarm.sweep_figures import axis_label, cell_means, choose_layout, tick


def rows_over(axes: dict[str, list], seeds: int = 2) -> list[dict]:
    """Synthetic result rows, min h falling with every axis's index (a figure to look at)."""
    out = []
    keys = list(axes)
    for combo in itertools.product(*axes.values(), range(seeds)):
        *values, seed = combo
        depth = sum(axes[k].index(v) for k, v in zip(keys, values))
        out.append({**dict(zip(keys, values)), "seed": seed, "min_h_robot": 0.5 - 0.2 * depth + 0.01 * seed,
                    "collisions": int(depth > 2), "status": "completed", "robots": 4, "goals_reached": 4})
    return out


def test_the_default_sweep_keeps_delay_across_loss_up_and_a_panel_per_estimator(tmp_path):
    rows = rows_over({"network.delay": [0.0, 0.05, 0.1], "network.loss": [0.0, 0.2], "estimator": ["last", "zero"]})
    layout = choose_layout(rows, ["network.delay", "network.loss", "estimator", "seed"])
    assert (layout.x, layout.y, layout.facet, layout.averaged) == ("network.delay", "network.loss", "estimator", ())
    names = sorted(p.name for p in plot_sweep(rows, tmp_path, ["network.delay", "network.loss", "estimator"]))
    assert names == ["fig_heatmap_collisions.png", "fig_heatmap_min_h_robot.png", "fig_min_h_vs_delay.png"]
    assert all((tmp_path / n).stat().st_size > 5000 for n in names)


def test_any_grid_is_drawn_over_its_own_axes_and_further_keys_are_averaged(tmp_path):
    axes = {"control.gamma": [1.0, 2.0, 4.0], "robots.sensing_radius": [2.0, 3.0], "estimator": ["last", "split"],
            "network.delay": [0.0, 0.1]}
    rows = rows_over(axes)
    layout = choose_layout(rows, list(axes))
    assert (layout.x, layout.y, layout.facet) == ("control.gamma", "robots.sensing_radius", "estimator")
    assert layout.averaged == ("network.delay",)
    means = cell_means(rows, layout, "min_h_robot")
    # over seeds and both delays: depth 0 + {0, 1} for the delay, seeds 0 and 1
    assert means[("last", 1.0, 2.0)] == pytest.approx(0.5 - 0.1 + 0.005)
    paths = plot_sweep(rows, tmp_path, list(axes))
    assert [p.name for p in paths][-1] == "fig_min_h_vs_gamma.png"
    prob = plot_probability(cell_stats(rows, list(axes)), tmp_path, list(axes))
    assert prob is not None and prob.stat().st_size > 5000


def test_a_grid_with_one_varying_key_draws_one_row_and_constant_keys_are_not_axes(tmp_path):
    rows = rows_over({"estimator": ["last", "zero", "split"], "network.loss": [0.2]})
    layout = choose_layout(rows, ["network.loss", "estimator"])
    assert (layout.x, layout.y, layout.facet) == ("estimator", None, None)
    paths = plot_sweep(rows, tmp_path, ["network.loss", "estimator"])
    assert paths[-1].name == "fig_min_h_vs_estimator.png"


def test_values_are_labelled_in_the_units_people_read():
    assert (tick("network.delay", 0.05), axis_label("network.delay")) == ("50", "delay [ms]")
    assert (tick("network.loss", 0.3), axis_label("network.loss")) == ("30", "loss [%]")
    assert (tick("control.gamma", 2.5), axis_label("control.gamma")) == ("2.5", "control.gamma")
    assert tick("estimator", "split") == "split"
