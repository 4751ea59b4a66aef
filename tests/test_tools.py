"""The top floor's tools, module by module: the launcher's pieces, the sweep's grid, the
benchmarks' runners, the junk flooder, the standalone router, the pytest plugin's leftovers."""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import threading
import time
from contextlib import redirect_stdout
from pathlib import Path

import pytest
import zenoh

from hocbf_swarm import flood
from hocbf_swarm.bench_models import bench_model_qp
from hocbf_swarm.bench_scale import scale_once
from hocbf_swarm.launcher import Progress, free_port, loopback_port
from hocbf_swarm.protocol.session import open_session
from hocbf_swarm.pytest_plugin import SwarmRunner, _runs_in
from hocbf_swarm.router import run_router
from hocbf_swarm.sweep import DEFAULT_SETS, cell_name, cells, effective_modes, parse_grid


def test_the_launcher_takes_only_loopback_endpoints_and_draws_progress():
    assert loopback_port("tcp/127.0.0.1:7447") == 7447
    with pytest.raises(ValueError, match="for a local run"):
        loopback_port("tcp/10.0.0.1:7447")
    out = io.StringIO()
    bar = Progress(out, quiet=False)
    bar.line("READY 5 robots connected")
    bar.line("PROGRESS 15.00 30.00 collisions=0")
    assert "clock started" in out.getvalue() and "[###############...............]" in out.getvalue()


def test_a_sweep_grid_is_every_combination_times_the_seeds():
    grid = parse_grid(["network.delay=0ms,50ms", "estimator=last,split"])
    todo = cells(grid, 3)
    assert len(todo) == 12 and todo[0] == {"network.delay": "0ms", "estimator": "last", "seed": "0"}
    assert len({cell_name(c) for c in todo}) == 12
    with pytest.raises(ValueError, match="a key appears twice"):
        parse_grid(["seed=1,2", "seed=3"])


def test_the_per_model_qp_bench_times_every_model():
    for name in ("double_integrator", "unicycle_dynamic"):
        stats = bench_model_qp(name, 150)
        assert stats["iterations"] == 150 and stats["status_solved"] > 100 and stats["qp_p50_us"] > 0


@pytest.mark.integration
def test_the_flooder_puts_junk_on_a_runs_keys(capsys):
    port = free_port()
    conf = zenoh.Config()
    conf.insert_json5("mode", '"router"')
    conf.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    got = []
    with open_session(conf) as session:
        sub = session.declare_subscriber("swarm/flood1/**", lambda sample: got.append(sample))
        assert flood.main(["--connect", f"tcp/127.0.0.1:{port}", "--run-id", "flood1", "--rate", "500",
                           "--seconds", "0.5", "--big", "0"]) == 0
        time.sleep(0.3)
        sub.undeclare()
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert report["session"] and report["sent"] >= 150 and len(got) >= 0.9 * report["sent"]


@pytest.mark.integration
def test_the_router_serves_until_a_signal_and_leaves_the_handler_as_it_was():
    port = free_port()
    conf = zenoh.Config()
    conf.insert_json5("mode", '"router"')
    conf.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    before = signal.getsignal(signal.SIGINT)
    timer = threading.Timer(1.5, os.kill, (os.getpid(), signal.SIGINT))
    timer.start()
    out = io.StringIO()
    with redirect_stdout(out):
        assert run_router(conf, poll_s=0.05) == 0
    timer.join()
    assert out.getvalue().startswith("ROUTER ") and signal.getsignal(signal.SIGINT) is before


@pytest.mark.integration
def test_the_fixture_finds_only_its_own_runs_processes(tmp_path):
    run_dir = tmp_path / "run-0"
    run_dir.mkdir()
    mine = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)", "hocbf_swarm", str(run_dir)])
    other = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        # Popen returns once exec has begun; the kernel sets the new argv a moment later, and till then
        # /proc/PID/cmdline reads empty (CI saw it). Wait for both command lines.
        deadline = time.monotonic() + 10.0
        while not all(Path(f"/proc/{p.pid}/cmdline").read_bytes() for p in (mine, other)):
            assert time.monotonic() < deadline, "a child's command line never appeared"
            time.sleep(0.01)
        (run_dir / "summary.json").write_text(json.dumps({"processes": [{"pid": mine.pid}, {"pid": other.pid}]}))
        runner = SwarmRunner(tmp_path)
        runner.runs.append(run_dir)
        assert _runs_in(mine.pid, run_dir) and not _runs_in(other.pid, run_dir)
        assert runner.leftovers() == [mine.pid]
    finally:
        mine.kill(), other.kill()
        mine.wait(), other.wait()
    assert runner.leftovers() == []


@pytest.mark.integration
def test_the_scale_bench_measures_one_small_swarm(tmp_path):
    row = scale_once(4, 20.0, 2, 3.0, Path(tmp_path), layout="lattice")  # realtime: CPU sampled as it runs
    assert row["robots"] == 4 and row["collisions"] == 0 and row["processes"] == 3  # a world, two hosts
    assert row["cpu_per_step_ms"] > 0 and row["deliveries"] > 0


def test_set_and_grid_add_to_the_sweep_defaults_instead_of_dropping_them(tmp_path, capsys):
    from hocbf_swarm.sweep import run_sweep

    assert run_sweep("crossing", ["estimator=last"], 1, 1, tmp_path, ["duration_s=0.4"]) == 0
    effective = json.loads((tmp_path / "sweep.json").read_text())["effective"]
    assert effective == {"modes": ["lockstep in process"], "seeds": 1, "start_jitter_m": [0.05]}
    assert "sweep: cells run lockstep in process" in capsys.readouterr().err
    from hocbf_swarm.sweep import sweep_sets

    assert "robots.start_jitter=0.05" not in sweep_sets("stress/crowd16", [])  # the file's own stands
    assert sweep_sets("crossing", ["time.mode=realtime"])[-1] == "time.mode=realtime"  # named: changed


def test_a_sweep_says_how_its_cells_really_run():
    from hocbf_swarm.scenario import load

    mixed = effective_modes([load("swap_circle", DEFAULT_SETS), load("crossing"), load("crossing")], 3)
    assert mixed == {"modes": ["lockstep in process", "realtime over processes"], "seeds": 3,
                     "start_jitter_m": [0.0, 0.05]}


def test_bench_lockstep_runs_each_case_again_with_the_against_set_and_prints_the_ratio(capsys):
    from hocbf_swarm.bench import main_lockstep

    assert main_lockstep([3], 0.5, transports=("inproc",), against=["control.core=compiled"]) == 0
    out = capsys.readouterr().out
    assert "set: this code with control.core=compiled" in out
    assert "3 robots, inproc: set / this speed, pair by pair" in out
    rows = [line.split() for line in out.splitlines() if line.split()[:2] == ["3", "inproc"]]
    assert {r[2] for r in rows} == {"this", "set"}
    assert rows[0][-1] != rows[1][-1]  # the compiled core rounds otherwise: another trajectory
