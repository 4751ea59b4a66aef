"""The world's parts beside the physics, on one recorded formation run with a killed leader:
its summary (world/summary.py), the end of a run (world/process.py), process faults, the
topology monitor, rebuilding a summary from the record, the figures, the formation metrics, and
the rerun view."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import numpy as np
import pytest

from hocbf_swarm.inproc import run_inproc
from hocbf_swarm.protocol.messages import RejectCounter, Rejected
from hocbf_swarm.scenario import load
from hocbf_swarm.world.figures import plot_run
from hocbf_swarm.world.formation_metrics import achieved_deformation, formation_metrics
from hocbf_swarm.world.live import make_view
from hocbf_swarm.world.monitor import SafetyMonitor
from hocbf_swarm.world.process import collect_stats, finish_run
from hocbf_swarm.world.process_faults import ProcessFaults, process_state
from hocbf_swarm.world.recorder import load_trajectories
from hocbf_swarm.world.summarize import rebuild_summary
from hocbf_swarm.world.summary import safety_summary
from hocbf_swarm.world.topology_figures import active_arcs, beliefs_at
from hocbf_swarm.world.topology_monitor import TopologyMonitor
from hocbf_swarm.world.world import World

SETS = ["time.mode=lockstep", "time.transport=inproc", "duration_s=5"]


@pytest.fixture(scope="module")
def leader_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("leader_failure")
    with contextlib.redirect_stdout(io.StringIO()):
        assert run_inproc(load("leader_failure", SETS), out) == 0
    return out


def test_the_summary_of_a_fresh_world_says_nothing_happened_yet(tmp_path):
    s = load("case_study")
    summary = safety_summary(s, SafetyMonitor.for_scenario(s), "running", 0.0, s.starts)
    assert summary["status"] == "running" and summary["collisions"] == 0 and summary["min_h_robot"] is None
    assert summary["goals_reached"] == 0 and summary["models"] == ["double_integrator"] * 5


def test_a_run_ended_before_it_began_is_still_a_consistent_directory(tmp_path):
    world = World(load("case_study"), tmp_path)
    rejects = RejectCounter(None)
    collect_stats(world, _NoStats(), rejects, timeout_s=0.0)
    finish_run(world, tmp_path, "robots_missing", rejects, [{"role": "world", "id": None, "pid": 1}])
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == "robots_missing" and summary["simulated_s"] == 0.0
    assert not list(tmp_path.glob("*.png"))  # no figures of nothing


class _NoStats:
    def try_recv(self):
        return None


def test_process_faults_fire_once_in_time_order_and_know_a_process_that_has_gone():
    s = load("leader_failure")
    faults = ProcessFaults.for_scenario(s)
    fired = []
    faults.local_signal = lambda robot, action: fired.append((robot, action))
    faults.fire_due(1.0)
    assert fired == []
    faults.fire_due(2.5)
    faults.fire_due(3.0)
    assert fired == [(0, "kill")] and faults.events[0]["robot"] == 0
    assert process_state(2**22 + 12345) is None and process_state(1) is not None
    assert faults.liveness(3) == "unknown"  # no pid known: another host, as far as it can tell


def test_the_topology_monitor_follows_the_leaders_the_robots_report():
    s = load("leader_failure")
    monitor = TopologyMonitor(s)
    monitor.check(2)
    with pytest.raises(Rejected, match="unknown_robot"):
        monitor.check(7)
    monitor.observe(3.0, 1, 1, dead={0})
    summary = monitor.summary(3.0, {0})
    assert summary["topology_switches"][0]["to"] == "leader_follower:1"
    assert "dead" in summary["topology_switches"][0]["reason"]


def test_a_summary_rebuilt_from_the_record_agrees_with_the_worlds_own(leader_run):
    live = json.loads((leader_run / "summary.json").read_text())
    rebuilt = rebuild_summary(leader_run, "crashed")
    assert rebuilt["status"] == "crashed" and rebuilt["trajectory_sha256"] is None
    for key in ("collisions", "min_h_robot", "goals_reached", "violation_steps"):
        assert rebuilt[key] == pytest.approx(live[key]), key


def test_a_part_half_written_when_the_world_was_killed_is_not_read(leader_run, tmp_path):
    """A SIGKILL during a part's write leaves its temporary file: the record's readers skip it."""
    import shutil

    from hocbf_swarm.world.recorder import temporary_name

    run = shutil.copytree(leader_run, tmp_path / "run")
    for folder in ("timeseries", "safety", "assumptions"):
        part = sorted((run / folder).glob("*.parquet"))[-1]
        half = temporary_name(part.with_name("part-99999.parquet"))
        half.write_bytes(part.read_bytes()[: part.stat().st_size // 2])  # cut short, no footer
    rebuilt = rebuild_summary(run, "crashed")
    assert rebuilt["rebuilt"].startswith("rebuilt from")
    assert len(load_trajectories(run)["t"]) == len(load_trajectories(leader_run)["t"])


def test_the_figures_are_drawn_from_the_record(leader_run):
    paths = plot_run(leader_run, load("leader_failure", SETS))
    assert paths and all(p.exists() and p.stat().st_size > 10_000 for p in paths)


def test_the_formation_metrics_of_the_record_and_a_perfect_formation(leader_run):
    s = load("leader_failure", SETS)
    traj = load_trajectories(leader_run)
    metrics = formation_metrics(s, traj["t"][::50], traj["p"][::50], traj["v"][::50], dead={0})
    assert metrics["formation_error_final"] >= 0 and "_errors" in metrics
    reference = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    turned = 2.0 * reference @ np.array([[0.0, -1.0], [1.0, 0.0]]).T
    scale, theta = achieved_deformation(reference, turned)
    assert scale == pytest.approx(2.0) and theta == pytest.approx(np.pi / 2)


def test_the_topology_figure_knows_who_follows_whom(leader_run):
    s = load("leader_failure", SETS)
    summary = json.loads((leader_run / "summary.json").read_text())
    before = beliefs_at(s, summary.get("topology_switches", []), 1.0)
    assert set(before.values()) == {"leader_follower:0"}
    assert (0, 1) in active_arcs(s, summary.get("topology_switches", []), {}, 1.0)


def test_the_rerun_view_is_off_without_a_target_and_records_to_a_file_with_one(tmp_path, monkeypatch):
    s = load("case_study")
    assert make_view(None, "r1", s) is None
    monkeypatch.setenv("RERUN", "off")
    assert make_view(str(tmp_path / "x.rrd"), "r1", s) is None
    monkeypatch.delenv("RERUN")
    view = make_view(str(tmp_path / "x.rrd"), "r1", s)
    view.log(0.0, np.asarray(s.starts), (1.0, 1.0, 1.0))
    view.close()
    assert (tmp_path / "x.rrd").stat().st_size > 0


def test_every_figure_says_what_run_it_shows_and_the_minimum_of_h_stands_out(tmp_path):
    import matplotlib.pyplot as plt

    from hocbf_swarm.world.figures import caption, faults_label, mark_minimum, text_colour_on

    noisy = load("swap_circle", ["network.delay=100ms", "network.jitter=20ms", "network.loss=30%"])
    assert faults_label(noisy) == "delay 100 ms ± 20 ms uniform, loss 30 % on share"
    assert faults_label(load("swap_circle")) == "no network faults"
    assert caption(noisy, tmp_path / "r7").startswith("swap_circle (") and "run r7" in caption(noisy, tmp_path / "r7")
    fig, ax = plt.subplots()
    t = np.linspace(0.0, 4.0, 401)
    h = 3.0 * (t - 2.0) ** 2 - 0.04  # 12 m^2 at the ends, just below zero at t = 2 s
    ax.plot(t, h)
    mark_minimum(ax, t, h, d_safe=0.4)
    assert ax.get_yscale() == "symlog"  # a linear axis up to 12 flattens the -0.04 it exists to show
    (note,) = [c for c in ax.get_children() if hasattr(c, "get_text") and "min" in c.get_text()]
    assert "min -0.04 m² at t = 2.00 s (contact)" == note.get_text()
    plt.close(fig)
    assert text_colour_on((0.4, 0.0, 0.05, 1.0)) == "white" and text_colour_on((1.0, 0.96, 0.94, 1.0)) == "black"


def test_a_sweeps_figures_name_the_sweep(tmp_path):
    from hocbf_swarm.report import sweep_caption

    assert sweep_caption(tmp_path) == f"sweep {tmp_path.name}"
    (tmp_path / "sweep.json").write_text(json.dumps({"scenario": "swap_circle", "cells": 60, "seeds": 2,
                                                     "sets": ["time.mode=lockstep"],
                                                     "effective": {"modes": ["lockstep in process"]}}))
    assert sweep_caption(tmp_path) == (f"sweep {tmp_path.name}: swap_circle, 60 runs, lockstep in process, "
                                       "2 seeds | time.mode=lockstep")


def test_the_recorders_batch_of_steps_writes_what_step_by_step_writes(tmp_path, rng):
    """append_many (a slice of the chunk at a time, across chunk boundaries) = append, step by step."""
    import pyarrow.parquet as pq

    from hocbf_swarm.world.recorder import Recorder

    n, d, T = 3, 2, 10
    one, many = Recorder(tmp_path / "one", n, d, chunk_steps=7), Recorder(tmp_path / "many", n, d, chunk_steps=7)
    for batch in range(3):
        ts = (batch * T + np.arange(T)) * 0.01
        P, V = rng.normal(size=(T, n, d)), rng.normal(size=(T, n, d))
        u, status, braked = rng.normal(size=(n, d)), np.array([0, 1, 2], np.int8), np.array([False, True, False])
        mins = tuple(rng.normal(size=T) for _ in range(3))
        for k in range(T):
            one.append(batch * T + k, float(ts[k]), P[k], V[k], u, status, braked, (mins[0][k], mins[1][k], mins[2][k]))
        many.append_many(batch * T, ts, P, V, u, status, braked, mins)
    one.flush()
    many.flush()
    for part in ("timeseries", "safety"):
        a, b = pq.read_table(tmp_path / "one" / part), pq.read_table(tmp_path / "many" / part)
        assert a.num_rows == b.num_rows > 0 and a.equals(b)
