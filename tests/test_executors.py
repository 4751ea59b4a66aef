"""Where a sweep's cells run (hocbf_swarm/executors.py): the claims that keep two sweeps from
running one cell, the archive a Dask worker returns, a sweep on a real two-worker Dask
cluster that gives the local pool's rows and trajectories, and a resumed sweep that says which
of the runs it reuses other code made."""

from __future__ import annotations

import io
import json
import multiprocessing
import os
import socket
import subprocess
import sys
import tarfile
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from hocbf_swarm.executors import claim, claim_path, code_identity, release, run_cell_packed, unpack

SWARM = [sys.executable, "-m", "hocbf_swarm"]
GRID = ["crossing", "--grid", "estimator=last,predict", "--seeds", "2", "--set", "duration_s=2"]
WALL_COLUMNS = ("wall_s", "speed_x")  # the only columns that depend on the host's speed


def test_a_cell_is_claimed_once_and_free_again_after_release(tmp_path):
    cell = tmp_path / "runs" / "c1"
    assert claim(cell) is None
    held = claim(cell)
    assert held is not None and held["pid"] == os.getpid() and held["host"] == socket.gethostname()
    release(cell)
    assert not claim_path(cell).exists() and claim(cell) is None


def test_a_dead_sweeps_claim_is_taken_over_but_another_hosts_is_not(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    cell = tmp_path / "runs" / "c1"
    cell.parent.mkdir()
    claim_path(cell).write_text(json.dumps({"host": socket.gethostname(), "pid": int(dead.stdout)}))
    assert claim(cell) is None  # its process is gone: the cell is ours now
    assert json.loads(claim_path(cell).read_text())["pid"] == os.getpid()
    other = tmp_path / "runs" / "c2"
    claim_path(other).write_text(json.dumps({"host": "another-host", "pid": 1}))
    assert claim(other) == {"host": "another-host", "pid": 1}


def _race(cell: str, queue) -> None:
    queue.put(claim(Path(cell)) is None)


def test_of_eight_processes_claiming_one_cell_at_once_exactly_one_wins(tmp_path):
    context = multiprocessing.get_context("spawn")
    queue = context.Queue()
    procs = [context.Process(target=_race, args=(str(tmp_path / "runs" / "c"), queue)) for _ in range(8)]
    for p in procs:
        p.start()
    wins = [queue.get(timeout=60) for _ in procs]
    for p in procs:
        p.join(timeout=60)
    assert sum(wins) == 1


def _write_results_often(out: str, tag: int, queue) -> None:
    from hocbf_swarm.sweep import write_results

    try:
        for k in range(150):
            write_results([{"cell": f"c{tag}", "seed": k}], Path(out))
        queue.put(None)
    except Exception as exc:  # the other writer renamed this one's half-written file away
        queue.put(repr(exc))


def test_two_sweeps_writing_one_directorys_results_at_once_never_trip_over_each_other(tmp_path):
    # Each writes beside the file under a name of its own, then renames: a shared temporary
    # name let one sweep rename the other's copy away, which then failed its own rename.
    context = multiprocessing.get_context("spawn")
    queue = context.Queue()
    procs = [context.Process(target=_write_results_often, args=(str(tmp_path), tag, queue)) for tag in range(2)]
    for p in procs:
        p.start()
    errors = [queue.get(timeout=120) for _ in procs]
    for p in procs:
        p.join(timeout=60)
    assert errors == [None, None]
    assert pq.read_table(tmp_path / "results.parquet").num_rows == 1
    assert not list(tmp_path.glob("*.tmp"))


def test_a_grid_key_of_numbers_and_words_is_one_column_of_strings_in_the_parquet(tmp_path):
    # --grid world.command_lease_s=0.25,auto (or control.margin=0.02,auto): the sweep once died
    # writing results.parquet after its first cells, as a column may hold one type only
    from hocbf_swarm.sweep import write_results

    rows = [{"cell": "a", "world.command_lease_s": 0.25, "seed": 0, "min_h_robot": 0.1},
            {"cell": "b", "world.command_lease_s": "auto", "seed": 1, "min_h_robot": None}]
    write_results(rows, tmp_path)
    table = pq.read_table(tmp_path / "results.parquet")
    assert table.column("world.command_lease_s").to_pylist() == ["0.25", "auto"]
    assert table.column("seed").to_pylist() == [0, 1]  # columns of one type are left alone
    assert table.column("min_h_robot").to_pylist() == [0.1, None]
    assert (tmp_path / "results.csv").read_text().splitlines()[2].startswith("b,auto,1,")


def test_a_worker_running_other_code_refuses_the_cell():
    other = {**code_identity(), "version": "0.0.0-other"}
    with pytest.raises(RuntimeError, match="other code than the sweep"):
        run_cell_packed({}, "c", other)


def _archive(members: dict[str, bytes]) -> bytes:
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w:gz") as tar:
        for name, data in members.items():
            info = tarfile.TarInfo(name)
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))
    return buffer.getvalue()


def test_an_archive_unpacks_only_into_its_own_cell(tmp_path):
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "stale.parquet").write_bytes(b"an interrupted attempt's")
    unpack(_archive({"c/summary.json": b"{}", "c.log": b"ok"}), tmp_path, "c")
    assert (tmp_path / "c" / "summary.json").read_bytes() == b"{}" and (tmp_path / "c.log").read_text() == "ok"
    assert not (tmp_path / "c" / "stale.parquet").exists()  # the cell is the worker's run, whole
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c", "c.log"]  # nothing left of the staging
    for hostile in ("../escape", "other/summary.json", "c/../../escape"):
        with pytest.raises(ValueError, match="unexpected member"):
            unpack(_archive({hostile: b"x"}), tmp_path, "c")
    assert not (tmp_path.parent / "escape").exists()


def _rows(out: Path) -> list[dict]:
    rows = pq.read_table(out / "results.parquet").to_pylist()
    return sorted(({k: v for k, v in r.items() if k not in WALL_COLUMNS} for r in rows), key=lambda r: r["cell"])


@pytest.mark.lockstep
@pytest.mark.integration
def test_a_sweep_on_a_two_worker_dask_cluster_gives_the_local_pools_rows(tmp_path):
    from distributed import LocalCluster

    local = subprocess.run([*SWARM, "sweep", *GRID, "--jobs", "2", "--out", str(tmp_path / "local")],
                           capture_output=True, text=True, timeout=300)
    assert local.returncode == 0, local.stderr[-3000:]
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        dask = subprocess.run([*SWARM, "sweep", *GRID, "--executor", "dask", "--scheduler", cluster.scheduler_address,
                               "--out", str(tmp_path / "dask")], capture_output=True, text=True, timeout=300)
    assert dask.returncode == 0, dask.stderr[-3000:]
    assert "2 worker(s)" in dask.stderr and dask.stderr.count("exit 0") == 4
    rows = _rows(tmp_path / "dask")
    assert len(rows) == 4 and rows == _rows(tmp_path / "local")
    assert len({r["trajectory_sha256"] for r in rows}) == 4  # four different runs, each the pool's
    recorded = json.loads((tmp_path / "dask" / "sweep.json").read_text())["executor"]
    assert recorded == {"name": "dask", "scheduler": cluster.scheduler_address}
    assert not list((tmp_path / "dask" / "runs").glob("*.claim"))  # every claim released


@pytest.mark.lockstep
@pytest.mark.integration
def test_two_sweeps_started_together_on_one_directory_run_each_cell_once(tmp_path):
    out = tmp_path / "shared"
    args = [*SWARM, "sweep", *GRID, "--jobs", "1", "--out", str(out)]
    both = [subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(2)]
    errs = [p.communicate(timeout=300)[1] for p in both]
    assert [p.returncode for p in both] == [0, 0], errs
    ran = sum(e.count(" exit 0 ") for e in errs)
    assert ran == 4, errs  # each of the 4 cells by one sweep or the other, never by both
    again = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0 and "4 already done" in again.stderr and len(_rows(out)) == 4


def test_a_resumed_sweep_names_the_runs_it_reuses_that_other_code_made(tmp_path, monkeypatch, capsys):
    """hocbf_swarm/sweep.reused_from_other_code: a run done at this commit on a clean checkout
    is this code's; one at another commit, one with uncommitted changes (on either side) and
    one without provenance are not, and the resume prints and records them."""
    import importlib

    sweep = importlib.import_module("hocbf_swarm.sweep")  # the module (the package's `sweep` is the API's)

    def run(name: str, git: dict | None) -> Path:
        d = tmp_path / name
        d.mkdir()
        summary = {"status": "completed", **({"provenance": {"git": git}} if git is not None else {})}
        (d / "summary.json").write_text(json.dumps(summary))
        return d

    here = {"commit": "a" * 40, "dirty": False}
    monkeypatch.setattr(sweep, "git_state", lambda: here)
    runs = [run("same", dict(here)), run("older", {"commit": "b" * 40, "dirty": False}),
            run("changed", {"commit": "a" * 40, "dirty": True}), run("bare", None)]
    assert sweep.reused_from_other_code(runs) == {"commit bbbbbbbbbbbb": 1,
                                                  "commit aaaaaaaaaaaa with uncommitted changes": 1,
                                                  "unknown code": 1}
    recorded = sweep.report_reused("sweep", runs)
    assert recorded["done"] == 4 and sum(recorded["other_code"].values()) == 3
    assert "3 of the 4 runs already done were made by other code" in capsys.readouterr().err
    monkeypatch.setattr(sweep, "git_state", lambda: {**here, "dirty": True})  # this checkout changed
    assert sweep.reused_from_other_code(runs[:1]) == {"commit aaaaaaaaaaaa": 1}
    assert sweep.report_reused("sweep", []) == {"done": 0, "other_code": {}}
