"""Integration: real processes over real Zenoh with injected faults, lockstep time, sweeps.

The estimators' safety (with and without heavy delay) is a property of the control law, not of
the transport: those runs use the in-process transport, which is the multi-process run bit for
bit (tests/test_inproc.py checks it by hash with each estimator and fault kind)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from conftest import runs_two_at_a_time

pytestmark = [pytest.mark.integration, pytest.mark.lockstep]
SWARM = [sys.executable, "-m", "hocbf_swarm"]
LOCKSTEP = ["--set", "time.mode=lockstep", "--set", "world.figures=false"]
INPROC = "time.transport=inproc"


def run(out: Path, scenario: str, *sets: str, timeout: float = 240) -> dict:
    """A lockstep run without figures (over real processes unless `sets` holds INPROC)."""
    args = [*SWARM, "run", scenario, "--out", str(out), "--quiet", *LOCKSTEP]
    for item in sets:
        args += ["--set", item]
    proc = subprocess.run(args, capture_output=True, text=True, timeout=timeout, start_new_session=True)
    assert proc.returncode == 0, diagnosis(out, proc)
    return json.loads((out / "summary.json").read_text())


def diagnosis(out: Path, proc: subprocess.CompletedProcess) -> str:
    """What to read when a run fails: exit codes and the end of every log."""
    parts = [f"exit {proc.returncode}", proc.stderr[-2000:]]
    if (out / "summary.json").exists():
        summary = json.loads((out / "summary.json").read_text())
        parts.append(f"status {summary.get('status')} processes {summary.get('processes')}")
    for log in sorted((out / "logs").glob("*.log")) if (out / "logs").exists() else []:
        parts.append(f"--- {log.name}\n" + "\n".join(log.read_text().splitlines()[-8:]))
    return "\n".join(parts)


FAULTS = ("network.delay=60ms", "network.jitter=20ms", "network.loss=30%", "network.duplicate=5%",
          "network.reorder=10%", "network.corrupt=2%", "duration_s=6.0")


def test_lockstep_is_bit_identical_per_seed_and_differs_across_seeds(tmp_path):
    # b and c in process: the same run as over processes (tests/test_inproc.py), at less cost
    a = run(tmp_path / "a", "crossing", *FAULTS)
    b = run(tmp_path / "b", "crossing", *FAULTS, INPROC)
    c = run(tmp_path / "c", "crossing", *FAULTS, "seed=1", INPROC)
    assert len({p["pid"] for p in a["processes"]}) == 4
    assert a["time_mode"] == "lockstep" and a["dead_robots"] == []
    assert a["trajectory_sha256"] == b["trajectory_sha256"]
    for key in ("dropped_loss", "duplicated", "corrupted", "released"):
        assert a["network"]["share"][key] == b["network"]["share"][key], key
    assert c["trajectory_sha256"] != a["trajectory_sha256"]
    # Lockstep runs faster than real time even with 3 robots and faults.
    assert a["speed_x"] > 1.0


def test_measured_loss_and_delay_match_the_configured_faults(tmp_path):
    s = run(tmp_path / "r", "crossing", "network.delay=40ms", "network.loss=30%", "network.corrupt=5%",
            "duration_s=8.0")
    share = s["network"]["share"]
    assert share["received"] >= 0.95 * 2 * share["sent"]  # each share reaches the 2 other robots
    assert abs(share["loss_measured"] - 0.30) < 0.03
    # Every corrupted copy released was caught by the codec (some may still be in flight).
    assert share["corrupted"] > 0 and share["rejected"] == share["corrupted"] - share["held_corrupted"]
    assert 40.0 <= share["delay_ms_mean"] <= 60.0  # 40 ms injected, quantised to control steps
    assert s["network"]["act"]["dropped_loss"] == 0  # faults were on the share channel only


def test_a_partition_cuts_exactly_its_links_for_exactly_its_window(tmp_path):
    s = run(tmp_path / "r", "crossing", "duration_s=4.0",
            "network.partitions=[{start_s=1.0, end_s=2.0, groups=[[0], [1, 2]]}]")
    share = s["network"]["share"]
    # 50 control steps in [1, 2): robot 0 misses 2 senders, robots 1 and 2 miss robot 0.
    assert share["dropped_partition"] == 50 * 2 + 50 * 2
    assert share["dropped_loss"] == 0
    # Without injected delay a robot computes tick k from tick k's own sensing, and from the
    # shares its peers sent at tick k-1, one control period (20 ms) earlier.
    assert s["network"]["sense"]["delay_ms_mean"] == 0.0
    assert s["network"]["share"]["delay_ms_mean"] == pytest.approx(20.0)


ESTIMATORS = ["last", "zero", "split", "robust", "predict"]
DELAYED = ("network.delay=200ms", "duration_s=10.0", INPROC)
RUNS = {**{estimator: ("swap_circle", f"estimator={estimator}", "duration_s=10.0", INPROC) for estimator in ESTIMATORS},
        **{f"{estimator}_200ms": ("swap_circle", f"estimator={estimator}", *DELAYED)
           for estimator in ("last", "robust", "predict")},
        "last_200ms_sensed": ("swap_circle", "estimator=last", *DELAYED, "network.neighbour_states=sensed")}


@pytest.fixture(scope="module")
def estimator_runs(tmp_path_factory):
    """The in-process runs of the estimators' tests, two at a time (tests/conftest.py)."""
    yield from runs_two_at_a_time(run, tmp_path_factory.mktemp("estimators"), RUNS)


@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_every_estimator_is_safe_without_faults(estimator_runs, estimator):
    s = estimator_runs[estimator].result()
    assert s["collisions"] == 0 and s["min_h_robot"] > 0, s["collision_events"][:3]


def test_heavy_delay_breaks_the_thesis_rule_and_robust_estimators_hold(estimator_runs):
    last = estimator_runs["last_200ms"].result()
    assert last["collisions"] > 0 and last["min_h_robot"] < 0 and last["violation_time_s"] > 0
    for estimator in ("robust", "predict"):
        s = estimator_runs[f"{estimator}_200ms"].result()
        assert s["collisions"] == 0 and s["min_h_robot"] > 0, (estimator, s["collision_events"][:3])


def test_sweep_writes_a_row_per_run_and_resumes(tmp_path):
    out = tmp_path / "sweep"
    args = [*SWARM, "sweep", "crossing", "--grid", "network.delay=0ms,100ms", "--grid", "estimator=last,predict",
            "--set", "time.mode=lockstep", "--set", "time.transport=inproc", "--set", "duration_s=3.0",
            "--jobs", "2", "--out", str(out)]
    first = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert first.returncode == 0, first.stderr[-3000:]
    table = pq.read_table(out / "results.parquet").to_pylist()
    assert len(table) == 4
    assert {(r["network.delay"], r["estimator"]) for r in table} == {(0.0, "last"), (0.0, "predict"),
                                                                       (0.1, "last"), (0.1, "predict")}
    assert all(r["status"] == "completed" and r["min_h_robot"] is not None for r in table), \
        [(r["cell"], r["status"], r["min_h_robot"], r["dead_robots"]) for r in table]
    assert (out / "results.csv").read_text().count("\n") == 5
    for fig in ("fig_heatmap_min_h_robot.png", "fig_heatmap_collisions.png", "fig_min_h_vs_delay.png"):
        assert (out / fig).stat().st_size > 5000
    again = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0 and "4 already done" in again.stderr
    assert len(pq.read_table(out / "results.parquet")) == 4


def test_a_bad_grid_key_fails_before_anything_runs(tmp_path):
    proc = subprocess.run([*SWARM, "sweep", "--grid", "network.dealy=0ms,50ms", "--out", str(tmp_path / "s")],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "network.dealy: unknown key" in proc.stderr
    assert not (tmp_path / "s").exists()


def test_sensed_neighbour_states_separate_stale_inputs_from_stale_states(estimator_runs):
    """With 200 ms on the peer link, `last` collides when states come from peers (above) but
    not when the world senses neighbours' states: then only u_hat_j is stale."""
    s = estimator_runs["last_200ms_sensed"].result()
    assert s["collisions"] == 0 and s["min_h_robot"] > 0
    assert s["u_hat_age_s"]["p50"] >= 0.2  # the inputs used were still 200 ms old
