"""`swarm bench sweep` (hocbf_swarm/bench_sweep.py): a sweep's runs per minute, two codes side by
side; here both "codes" are this checkout, so their trajectories must agree."""

from __future__ import annotations

import subprocess
import sys


def test_bench_sweep_times_two_codes_in_turn_and_compares_their_trajectories():
    done = subprocess.run([sys.executable, "-m", "hocbf_swarm", "bench", "sweep", "--grid", "estimator=last,predict",
                           "--set", "duration_s=1", "--python", sys.executable], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    out = done.stdout
    assert "this: the same trajectories in every round (2 cells)" in out
    assert "cells whose trajectory differs between the codes: 0 of 2" in out
    assert "old / this wall time, pair by pair: median" in out
    rows = [line.split() for line in out.splitlines() if line.split()[:1] in (["this"], ["old"])
            and len(line.split()) == 8]
    assert len(rows) == 2 and all(int(r[2]) == 2 and float(r[4]) > 0 for r in rows)  # 2 runs each, a rate


def test_the_extrapolation_is_to_the_default_grid_at_20_seeds():
    from hocbf_swarm.bench_sweep import DEFAULT_SWEEP_RUNS_20_SEEDS
    from hocbf_swarm.sweep import DEFAULT_GRID, cells, parse_grid

    assert DEFAULT_SWEEP_RUNS_20_SEEDS == len(cells(parse_grid(DEFAULT_GRID), 20))
