"""The run directory's record, written as Parquet parts so that a crash loses little.

    timeseries/part-NNNNN.parquet   one row per (physics step, robot): step, t_s, robot,
                                    p_x, p_y[, p_z], v_*, u_* (the input held over the step),
                                    qp_status (0 solved, 1 infeasible, 2 failed, 3 backup), braked;
                                    with robot models (models/): theta[, s], input_0..
                                    (each model's own inputs; u_* = the output's y'')
    safety/part-NNNNN.parquet       one row per physics step: min_h_robot, min_h_obstacle,
                                    min_h_wall
    assumptions/part-NNNNN.parquet  one row per (actuation, neighbour): t_s, robot, neighbour,
                                    u_hat_error, age_s

A part is written every `world.record_period_s` of simulated time (1 s) and on every stop
path, to a temporary name and renamed: a reader never sees half a file, and a world killed
with SIGKILL loses at most the last period. Load a folder with one call:
`pyarrow.parquet.read_table(dir)` or `pandas.read_parquet(dir)`.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pyarrow as pa
import pyarrow.parquet as pq

Array = npt.NDArray[np.float64]
AXES = "xyz"
STATUS_CODES = {"solved": 0, "infeasible": 1, "failed": 2, "backup": 3, "braking": 4}


def temporary_name(path: Path) -> Path:
    """Where a file is written before it is renamed to `path`: beside it, named by this process,
    so that two processes writing the same file (two sweeps on one directory) never rename
    each other's half-written copy, and hidden (a leading dot), so that a folder's reader
    (`pyarrow.parquet.read_table(dir)`, pandas) skips the half-written part a kill leaves."""
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


def write_json_atomic(path: Path, data: Any) -> None:
    """JSON to a temporary name, then renamed: a reader never sees half a file. A non-finite
    number is written as null (JSON has no Infinity or NaN; `json.dumps` would write them,
    and strict readers then refuse the whole file)."""
    tmp = temporary_name(path)
    tmp.write_text(json.dumps(finite_json(data), indent=2, default=_json_default, allow_nan=False) + "\n")
    os.replace(tmp, path)


def finite_json(value: Any) -> Any:
    """`value` with every non-finite float (numpy's too) replaced by None, recursively."""
    if isinstance(value, dict):
        return {k: finite_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite_json(v) for v in value]
    if isinstance(value, np.ndarray):
        return finite_json(value.tolist())
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    return value


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(type(value).__name__)


def write_table_atomic(table: pa.Table, path: Path) -> None:
    tmp = temporary_name(path)
    pq.write_table(table, tmp)
    os.replace(tmp, path)


class Recorder:
    def __init__(self, run_dir: Path, n: int, dim: int, chunk_steps: int = 500,
                 extra_columns: tuple[str, ...] = ()) -> None:
        """`extra_columns`: per-robot columns beyond p, v, u, for robot models with more state
        (theta, s; NaN for a robot whose model has none) and their own inputs (input_k, the
        model's input_names in order; u_* is then the safety output's acceleration y'')."""
        self.n, self.dim, self.chunk = n, dim, chunk_steps
        self.extra_columns = extra_columns
        self.ts_dir = run_dir / "timeseries"
        self.safety_dir = run_dir / "safety"
        self.assumptions_dir = run_dir / "assumptions"
        for d in (self.ts_dir, self.safety_dir, self.assumptions_dir):
            d.mkdir(parents=True, exist_ok=True)
        self.run_dir = run_dir
        self._part = 0
        self._assumptions: list[tuple[float, int, int, float, float]] = []
        self._reset()

    def _reset(self) -> None:
        c, n, d = self.chunk, self.n, self.dim
        self._k = 0
        self._step = np.zeros(c, dtype=np.int64)
        self._t = np.zeros(c)
        self._p = np.zeros((c, n, d))
        self._v = np.zeros((c, n, d))
        self._u = np.zeros((c, n, d))
        self._status = np.zeros((c, n), dtype=np.int8)
        self._braked = np.zeros((c, n), dtype=bool)
        self._h = np.zeros((c, 3))
        self._extra = np.zeros((c, n, len(self.extra_columns)))

    def append(self, step: int, t: float, p: Array, v: Array, u: Array, status: Array,
               braked: Array, min_h: tuple[float, float, float], extra: Array | None = None) -> None:
        k = self._k
        if extra is not None:
            self._extra[k] = extra
        self._step[k], self._t[k] = step, t
        self._p[k], self._v[k], self._u[k] = p, v, u
        self._status[k], self._braked[k] = status, braked
        self._h[k] = min_h
        self._k += 1
        if self._k == self.chunk:
            self.flush()

    def append_many(self, step0: int, ts: Array, P: Array, V: Array, u: Array, status: Array,
                    braked: Array, mins: tuple[Array, Array, Array]) -> None:
        """len(ts) consecutive steps from step0 with one held input u: `append` of each, a
        slice of the chunk at a time."""
        done, m = 0, len(ts)
        while done < m:
            k = self._k
            take = min(m - done, self.chunk - k)
            rows = slice(k, k + take)
            self._step[rows] = step0 + done + np.arange(take)
            self._t[rows] = ts[done:done + take]
            self._p[rows], self._v[rows], self._u[rows] = P[done:done + take], V[done:done + take], u
            self._status[rows], self._braked[rows] = status, braked
            for c in range(3):
                self._h[rows, c] = mins[c][done:done + take]
            self._k += take
            done += take
            if self._k == self.chunk:
                self.flush()

    def add_assumptions(self, rows: list[tuple[float, int, int, float, float]]) -> None:
        """Rows of the AssumptionMonitor, written with the next part."""
        self._assumptions.extend(rows)

    def flush(self) -> None:
        k, n = self._k, self.n
        if k == 0:
            return
        cols: dict[str, np.ndarray] = {
            "step": np.repeat(self._step[:k], n),
            "t_s": np.repeat(self._t[:k], n),
            "robot": np.tile(np.arange(n, dtype=np.int32), k),
        }
        for name, arr in (("p", self._p), ("v", self._v), ("u", self._u)):
            for a in range(self.dim):
                cols[f"{name}_{AXES[a]}"] = arr[:k, :, a].ravel()
        for a, name in enumerate(self.extra_columns):
            cols[name] = self._extra[:k, :, a].ravel()
        cols["qp_status"] = self._status[:k].ravel()
        cols["braked"] = self._braked[:k].ravel()
        name = f"part-{self._part:05d}.parquet"
        write_table_atomic(pa.table(cols), self.ts_dir / name)
        h = self._h[:k]
        write_table_atomic(pa.table({
            "step": self._step[:k], "t_s": self._t[:k],
            "min_h_robot": h[:, 0], "min_h_obstacle": h[:, 1], "min_h_wall": h[:, 2],
        }), self.safety_dir / name)
        if self._assumptions:
            arr = np.array(self._assumptions, dtype=float).reshape(-1, 5)
            write_table_atomic(pa.table({
                "t_s": arr[:, 0], "robot": arr[:, 1].astype(np.int32), "neighbour": arr[:, 2].astype(np.int32),
                "u_hat_error": arr[:, 3], "age_s": arr[:, 4],
            }), self.assumptions_dir / name)
            self._assumptions = []
        self._part += 1
        self._reset()


def load_trajectories(run_dir: Path) -> dict[str, np.ndarray]:
    """The time series as arrays: t (T,), p, v, u (T, N, d), qp_status (T, N)."""
    table = pq.read_table(Path(run_dir) / "timeseries").sort_by([("step", "ascending"), ("robot", "ascending")])
    robots = table.column("robot").to_numpy()
    n = int(robots.max()) + 1
    steps = len(robots) // n
    dim = sum(1 for a in AXES if f"p_{a}" in table.column_names)
    out: dict[str, np.ndarray] = {"t": table.column("t_s").to_numpy()[::n]}
    for name in ("p", "v", "u"):
        out[name] = np.stack([table.column(f"{name}_{AXES[a]}").to_numpy().reshape(steps, n)
                              for a in range(dim)], axis=2)
    out["qp_status"] = table.column("qp_status").to_numpy().reshape(steps, n)
    if "braked" in table.column_names:  # braked by the world (a record from before it has none)
        out["braked"] = table.column("braked").to_numpy().reshape(steps, n)
    for name in ("theta", "s"):  # robot models' extra state (NaN for robots without it)
        if name in table.column_names:
            out[name] = table.column(name).to_numpy().reshape(steps, n)
    return out


def load_safety(run_dir: Path) -> dict[str, np.ndarray]:
    table = pq.read_table(Path(run_dir) / "safety").sort_by("step")
    return {name: table.column(name).to_numpy() for name in table.column_names}
