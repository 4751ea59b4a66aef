"""`swarm bench sweep`: how long a sweep takes, in runs per minute, and what the default sweep at
20 seeds (1,200 runs: the target of the fast-core issue is < 15 min) would take at that rate.

    swarm bench sweep [--grid KEY=V1,V2,...] [--seeds N] [--jobs J] [--executor local|dask]
                      [--repeat R] [--python OLD_VENV_PYTHON]

Each repetition runs the same `swarm sweep` (default: the default sweep's grid, one seed,
in process, `--jobs 2`) into a fresh directory; with `--python` an older checkout's
interpreter runs it in turn with this one (from a folder outside both checkouts, so neither
shadows the other's code), and the ratio of their wall times is printed pair by pair (this
machine drifts by +-10 % from minute to minute). The trajectory hashes of each code's cells
are compared across repetitions (a sweep is deterministic), and between the codes (they may
differ on purpose: the old code's is printed, not asserted).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

DEFAULT_SWEEP_RUNS_20_SEEDS = 1200  # the default grid (60 cells) x 20 seeds


def time_sweep(python: str, args: list[str], out: Path) -> dict:
    """One `swarm sweep` by `python` into `out`: its wall time, runs and trajectory hashes."""
    import pyarrow.parquet as pq

    start = time.monotonic()
    done = subprocess.run([python, "-m", "hocbf_swarm", "sweep", *args, "--out", str(out)], capture_output=True,
                          text=True, cwd=out.parent)
    wall_s = time.monotonic() - start
    rows = pq.read_table(out / "results.parquet").to_pylist() if (out / "results.parquet").exists() else []
    return {"exit": done.returncode, "wall_s": wall_s, "runs": len(rows), "stderr": done.stderr[-2000:],
            "hashes": {r["cell"]: r["trajectory_sha256"] for r in rows},
            "collisions": sum(int(r["collisions"] or 0) for r in rows)}


def bench_sweep(args: list[str], repeat: int = 1, old_python: str | None = None) -> list[dict]:
    """`repeat` rounds of the sweep `args`, this code then (with `old_python`) the old one."""
    pythons = {"this": sys.executable, **({"old": old_python} if old_python else {})}
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(repeat):
            for code, python in pythons.items():
                r = time_sweep(python, args, Path(tmp) / f"{code}_{k}")
                rows.append({"code": code, "round": k, **r})
    return rows


def main_sweep(args: list[str], repeat: int = 1, old_python: str | None = None) -> int:
    rows = bench_sweep(args, repeat, old_python)
    print(f"sweep speed: swarm sweep {' '.join(args)}" + ("; old: --python's code" if old_python else ""))
    print(f"{'code':>5s} {'round':>5s} {'runs':>5s} {'wall s':>8s} {'runs/min':>9s} {'1,200 runs min':>15s} "
          f"{'collisions':>11s}  exit")
    for r in rows:
        rate = r["runs"] / r["wall_s"] * 60 if r["wall_s"] > 0 else float("nan")
        big_min = DEFAULT_SWEEP_RUNS_20_SEEDS / rate if rate else float("nan")
        print(f"{r['code']:>5s} {r['round']:5d} {r['runs']:5d} {r['wall_s']:8.1f} {rate:9.1f} {big_min:15.1f} "
              f"{r['collisions']:11d}  {r['exit']}")
    ok = all(r["exit"] == 0 and r["runs"] > 0 for r in rows)
    for code in {r["code"] for r in rows}:
        mine = [r["hashes"] for r in rows if r["code"] == code]
        same = all(h == mine[0] for h in mine)
        ok = ok and same
        print(f"{code}: {'the same' if same else 'DIFFERENT'} trajectories in every round ({len(mine[0])} cells)")
    if old_python:
        this = [r["wall_s"] for r in rows if r["code"] == "this"]
        old = [r["wall_s"] for r in rows if r["code"] == "old"]
        ratios = [b / a for a, b in zip(this, old)]
        print(f"old / this wall time, pair by pair: median {np.median(ratios):.2f} "
              f"({', '.join(f'{x:.2f}' for x in ratios)})")
        first = {r["code"]: r["hashes"] for r in rows if r["round"] == 0}
        moved = sum(first["this"].get(c) != h for c, h in first["old"].items())
        print(f"cells whose trajectory differs between the codes: {moved} of {len(first['old'])}")
    for r in rows:
        if r["exit"] != 0:
            print(f"{r['code']} round {r['round']} failed:\n{r['stderr']}", file=sys.stderr)
    print(json.dumps({"median_wall_s": {c: float(np.median([r["wall_s"] for r in rows if r["code"] == c]))
                                         for c in {r["code"] for r in rows}}}))
    return 0 if ok else 1
