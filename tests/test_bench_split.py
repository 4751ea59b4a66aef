"""`swarm bench split`: the parts a profiled in-process run's time is put in (hocbf_swarm/bench_split.py)."""

from __future__ import annotations

import cProfile
import pstats

import numpy as np

from hocbf_swarm.bench_split import OTHER, STAGES, bench_split, part_of, split_stats, stage_clocks


def test_source_files_map_to_their_parts():
    assert part_of("/x/hocbf_swarm/agents/controller.py") == "controller"
    assert part_of("/x/hocbf_swarm/agents/node.py") == "transport"
    assert part_of("/x/hocbf_swarm/protocol/messages.py") == "codec"
    assert part_of("/x/hocbf_swarm/world/world.py") == "world"
    assert part_of("/x/hocbf_swarm/spec/schema.py") == OTHER


def test_library_time_goes_to_the_part_that_called_it():
    """numpy's own time (its C functions and Python wrappers) counts where it was called from."""
    from hocbf_swarm.agents import hocbf

    profiler = cProfile.Profile()
    p = np.random.default_rng(0).normal(size=(200, 2))
    profiler.enable()
    for _ in range(200):
        hocbf.wall_barrier(p[0], np.zeros(2), np.zeros(2), np.full(2, 10.0), 0.2)
        np.linalg.norm(p, axis=1)  # called from this test: OTHER
    profiler.disable()
    totals = split_stats(pstats.Stats(profiler))
    assert totals["controller"] > 0 and totals.get(OTHER, 0) > 0
    assert set(totals) <= {"controller", OTHER}


def test_a_short_run_splits_into_the_four_parts_and_keeps_its_trajectory():
    r = bench_split("case_study", ["duration_s=1"])
    parts = r["profiled_us_per_robot_step"]
    assert r["same_trajectory"] and r["robot_steps"] == 5 * 50
    assert all(parts.get(k, 0) > 0 for k in ("controller", "codec", "transport", "world"))
    assert parts.get(OTHER, 0) < 0.2 * sum(parts.values())
    # the unprofiled clocks: every stage ran, and they add up to at most the run's wall time
    stages = r["stage_us_per_robot_step"]
    assert set(stages) == set(STAGES) and all(stages[k] > 0 for k in ("controller", "robots' inbound",
                                                                      "robots' outbound", "world"))
    assert sum(stages.values()) <= r["wall_us_per_robot_step"]


def test_stage_clocks_put_things_back():
    from hocbf_swarm.agents import host
    from hocbf_swarm.agents.node import RobotNode

    before = (host.step_many, RobotNode.pump, RobotNode.end_step)
    with stage_clocks() as spent:
        assert host.step_many is not before[0]
    assert (host.step_many, RobotNode.pump, RobotNode.end_step) == before
    assert spent["controller"] == 0.0 and spent["world"] == 0.0


def test_the_lockstep_benchs_layouts_split_too():
    from hocbf_swarm.bench_split import load_split_scenario

    ring = load_split_scenario("ring:6", ["duration_s=1"])
    assert ring.n_robots == 6 and ring.time.transport == "inproc" and ring.duration_s == 1.0
    assert load_split_scenario("lattice:8", []).n_robots == 8
    r = bench_split("ring:4", ["duration_s=0.5"])
    assert r["robots"] == 4 and r["same_trajectory"]
    try:
        load_split_scenario("ring:many", [])
    except ValueError as err:
        assert "must be an integer" in str(err)
    else:
        raise AssertionError("ring:many was taken")
