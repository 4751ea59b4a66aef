"""Where a sweep's cells run: a local pool (the default) or a Dask cluster, and the claims that
keep two sweeps from running the same cell.

    swarm sweep ... --jobs J                                   a pool of J workers on this host
    swarm sweep ... --executor dask --scheduler tcp://H:8786   the workers of a Dask cluster
    swarm sweep ... --executor dask                            a Dask cluster of J workers started here

Why Dask distributed (not Ray): it is pure Python (about 35 MB installed with what it brings,
against a Ray wheel of 81 MB before its runtime), a cluster is two commands that pip installs
(`dask scheduler` on one host, `dask worker tcp://H:8786 --nthreads 1` on each), and a task's
return value comes back to the client through the scheduler, so the workers need no shared
file system.

A cell on a Dask worker: the client sends the cell's scenario tree (file and overrides already
applied, so a scenario file on the client's disk is enough), the worker runs it in a temporary
directory, and returns its exit code and the run directory with its log as one gzipped tar,
which the client unpacks into the sweep directory. The worker first checks that it runs the
client's code (package version, git commit, the packages a trajectory depends on) and refuses
the cell otherwise, naming both: a trajectory from other code is another experiment. Each
cell's summary.json still records the worker's host and numeric profile (provenance).
An in-process cell runs in the worker's own interpreter, one at a time per worker process
(a lock: a run redirects the process's stdout); give workers `--nthreads 1` and as many
`--nworkers` as cores.

Claims: before a cell is handed to any worker, the sweep creates `runs/<cell>.claim` with
O_CREAT | O_EXCL (atomic, on one file system: the sweep directory, local or shared). A cell
claimed by another live sweep is skipped and counted; a claim whose process is gone (same
host, pid not running: a sweep killed with -9) is taken over by an atomic rename, so only one
of two sweeps takes it. A claim from another host is never guessed stale: remove the file once
that sweep is known gone. After the claim, a cell already completed (by the sweep that just
released it) is skipped. At most `2 x workers` cells are claimed ahead of the workers, so two
sweeps on one directory share the work instead of one claiming everything.
"""

from __future__ import annotations

import contextlib
import io
import json
import logging
import multiprocessing
import os
import shutil
import socket
import sys
import tarfile
import tempfile
import threading
import time
import traceback
import uuid
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, ThreadPoolExecutor, wait
from pathlib import Path
from typing import Any

from hocbf_swarm.provenance import git_state, package_versions

Job = tuple[str, list[str], Path]  # (scenario, overrides, run directory)
WORKER_CELLS = 100  # in-process cells a local pool worker runs before it is replaced
AHEAD = 2  # cells claimed and handed out per worker slot
# A worker's statistical profiler samples every thread's stack every 10 ms, holding the GIL:
# a cell ran 31 % slower beside it (mean run wall time, the default sweep's 60 cells). Off in
# the local cluster; for workers of your own: DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False
# and DASK_DISTRIBUTED__ADMIN__SYSTEM_MONITOR__GIL__ENABLED=False in their environment.
QUIET_WORKERS = {"distributed.worker.profile.enabled": False, "distributed.admin.system-monitor.gil.enabled": False}


# -- claims -----------------------------------------------------------------------------------
def claim_path(run_dir: Path) -> Path:
    return run_dir.parent / f"{run_dir.name}.claim"


def _claimant_gone(info: dict[str, Any]) -> bool:
    """Whether a claim's process is known gone: only on this host (another host's is unknown)."""
    if info.get("host") != socket.gethostname() or not isinstance(info.get("pid"), int):
        return False
    try:
        os.kill(info["pid"], 0)
    except ProcessLookupError:
        return True
    except PermissionError:  # alive, another user's
        return False
    return False


def claim(run_dir: Path) -> dict[str, Any] | None:
    """Claim a cell for this process (module docstring): None when claimed, else the live
    claim that holds it."""
    path = claim_path(run_dir)
    path.parent.mkdir(parents=True, exist_ok=True)
    mine = json.dumps({"host": socket.gethostname(), "pid": os.getpid(), "claimed_at": time.time()}).encode()
    for _ in range(3):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            try:
                info = json.loads(path.read_text())
            except (OSError, json.JSONDecodeError):  # being written, or removed meanwhile: look again
                time.sleep(0.01)
                info = {}
            if not _claimant_gone(info):
                if info:
                    return info
                continue
            try:  # a dead sweep's claim: whoever renames it away takes the cell
                os.rename(path, path.with_name(f"{path.name}.stale-{uuid.uuid4().hex[:8]}"))
            except FileNotFoundError:
                continue
            for stale in path.parent.glob(f"{path.name}.stale-*"):
                stale.unlink(missing_ok=True)
            continue
        with os.fdopen(fd, "wb") as f:
            f.write(mine)
        return None
    return {"host": "?", "pid": None, "note": "the claim kept changing"}


def release(run_dir: Path) -> None:
    claim_path(run_dir).unlink(missing_ok=True)


# -- the cell, run where the worker is ---------------------------------------------------------
def code_identity() -> dict[str, Any]:
    """What a trajectory depends on of the code: the package version, the git commit (and
    whether the checkout had changes) and the key packages' releases (hocbf_swarm/provenance.py)."""
    from hocbf_swarm import __version__

    return {"version": __version__, "git": git_state(), "packages": package_versions()}


_IN_PROCESS = threading.Lock()  # a worker's cells one at a time per process: a run redirects stdout


def run_logged(make_scenario: Callable[[], Any], run_dir: Path, lock: Any = None) -> int:
    """One cell in this process, as `swarm run` would make it, its output in <run_dir>.log
    beside it; an exception (the scenario's included) is that cell's failure (exit 1, the
    traceback in its log), never the worker's. `lock` is held around it (a Dask worker's)."""
    from hocbf_swarm.launcher import run_swarm

    run_dir.parent.mkdir(parents=True, exist_ok=True)
    with lock or contextlib.nullcontext(), open(run_dir.parent / f"{run_dir.name}.log", "w") as log, \
            contextlib.redirect_stdout(log), contextlib.redirect_stderr(log):
        try:
            return run_swarm(make_scenario(), run_dir, quiet=True)
        except Exception:
            traceback.print_exc()
            return 1


def run_cell_packed(tree: dict[str, Any], name: str, expected: dict[str, Any]) -> tuple[int, bytes]:
    """A Dask task: run the scenario `tree` as cell `name` in a temporary directory; return its
    exit code and the run directory and log as a gzipped tar (module docstring). Refuses to run
    other code than the client's (`expected`: `code_identity()` there)."""
    here = code_identity()
    if here != expected:
        raise RuntimeError(f"worker {socket.gethostname()} runs other code than the sweep: {here} "
                           f"(the sweep: {expected}); install the same commit on every worker")
    from hocbf_swarm.scenario import from_dict

    with tempfile.TemporaryDirectory(prefix="swarm-cell-") as tmp:
        run_dir = Path(tmp) / name
        log_path = Path(tmp) / f"{name}.log"
        code = run_logged(lambda: from_dict(tree), run_dir, _IN_PROCESS)
        buffer = io.BytesIO()
        with tarfile.open(fileobj=buffer, mode="w:gz") as tar:
            if run_dir.exists():
                tar.add(run_dir, arcname=name)
            tar.add(log_path, arcname=log_path.name)
        return code, buffer.getvalue()


def unpack(archive: bytes, runs: Path, name: str) -> None:
    """A cell's tar into the sweep's runs/ directory: only the cell's own directory and log
    (a member elsewhere, a link or a device is refused). Extracted beside it first and then
    moved in, so a sweep interrupted meanwhile leaves the cell as it was (absent or a previous
    attempt without a completed summary: run again on resume), never half of this one."""
    with tarfile.open(fileobj=io.BytesIO(archive), mode="r:gz") as tar:
        members = tar.getmembers()
        for m in members:
            inside = m.name == f"{name}.log" or m.name == name or m.name.startswith(f"{name}/")
            if not inside or ".." in Path(m.name).parts or not (m.isfile() or m.isdir()):
                raise ValueError(f"cell {name}: unexpected member {m.name!r} in the worker's archive")
        staging = runs / f".{name}.unpacking-{uuid.uuid4().hex[:8]}"
        staging.mkdir(parents=True)
        try:
            if hasattr(tarfile, "data_filter"):  # Python >= 3.10.12: no links, devices or odd modes
                tar.extractall(staging, members=members, filter="data")
            else:
                tar.extractall(staging, members=members)  # the members were checked above
            if (staging / name).exists():
                if (runs / name).exists():
                    shutil.rmtree(runs / name)
                os.replace(staging / name, runs / name)
            if (staging / f"{name}.log").exists():
                os.replace(staging / f"{name}.log", runs / f"{name}.log")
        finally:
            shutil.rmtree(staging, ignore_errors=True)


# -- executors ------------------------------------------------------------------------------
class LocalExecutor:
    """`jobs` workers here: processes that each run many in-process cells (spawned: no threads
    or sessions inherited), or threads that each start a `swarm run` for cells over processes."""

    def __init__(self, jobs: int, in_process: bool, runner: Callable[[str, list[str], Path], int]) -> None:
        self.slots = jobs
        self.pool: ProcessPoolExecutor | ThreadPoolExecutor = (
            ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn"),
                                max_tasks_per_child=WORKER_CELLS) if in_process else ThreadPoolExecutor(jobs))
        self.runner = runner

    def submit(self, job: Job):
        return self.pool.submit(self.runner, *job)

    def wait_any(self, handles: set) -> set:
        return wait(handles, return_when=FIRST_COMPLETED).done

    def result(self, handle, job: Job) -> int:
        return handle.result()

    def close(self, cancel: bool) -> None:
        self.pool.shutdown(wait=True, cancel_futures=cancel)


class DaskExecutor:
    """The workers of a Dask cluster at `scheduler` (or, with None, a local cluster of `jobs`
    single-threaded worker processes, started and stopped here)."""

    def __init__(self, scheduler: str | None, jobs: int) -> None:
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise SystemExit("error: --executor dask needs Dask distributed: pip install 'hocbf-swarm[cluster]'") \
                from None
        logging.getLogger("distributed").setLevel(logging.WARNING)  # its INFO lines would bury the progress
        self.cluster = None
        if scheduler is None:
            import dask

            dask.config.set(QUIET_WORKERS)  # inherited by the workers it spawns
            self.cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True, dashboard_address=None)
            scheduler = self.cluster.scheduler_address
        self.client = Client(scheduler)
        workers = self.client.scheduler_info(n_workers=-1)["workers"]
        self.slots = max(1, sum(w.get("nthreads", 1) for w in workers.values()))
        self.expected = code_identity()
        print(f"sweep: Dask scheduler {scheduler}, {len(workers)} worker(s), {self.slots} thread(s)", file=sys.stderr)

    def submit(self, job: Job):
        from hocbf_swarm.scenario import load_tree
        from hocbf_swarm.sweep import cell_sets

        scenario, sets, run_dir = job
        return self.client.submit(run_cell_packed, load_tree(scenario, cell_sets(sets)), run_dir.name, self.expected,
                                  pure=False)

    def wait_any(self, handles: set) -> set:
        from distributed import wait as dask_wait

        return set(dask_wait(list(handles), return_when="FIRST_COMPLETED").done)

    def result(self, handle, job: Job) -> int:
        code, archive = handle.result()
        run_dir = job[2]
        unpack(archive, run_dir.parent, run_dir.name)
        return code

    def close(self, cancel: bool) -> None:
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def run_claimed(pending: list[Job], executor, total: int, on_done: Callable[[], None],
            is_done: Callable[[Path], bool]) -> tuple[int, bool]:
    """Run the jobs on `executor`, each claimed first and at most AHEAD x its slots handed out
    at a time, with a progress line per run (of `total`, the runs already done included).
    Returns (failed runs, interrupted). A cell another sweep holds is skipped and reported."""
    failed = finished = skipped = 0
    start = time.monotonic()
    queue = list(pending)
    running: dict[Any, Job] = {}
    try:
        while queue or running:
            while queue and len(running) < AHEAD * executor.slots:
                job = queue.pop(0)
                held = claim(job[2])
                if held is not None:
                    skipped += 1
                    print(f"{job[2].name[:60]}: claimed by {held.get('host')} pid {held.get('pid')}; skipped",
                          file=sys.stderr)
                    continue
                if is_done(job[2]):  # finished by the sweep whose claim was just released
                    release(job[2])
                    continue
                try:
                    running[executor.submit(job)] = job
                except Exception as exc:  # the cell could not be handed out (its scenario, the cluster)
                    release(job[2])
                    failed += 1
                    print(f"{job[2].name}: not handed out: {exc!r}", file=sys.stderr)
            if not running:
                break
            for handle in executor.wait_any(set(running)):
                job = running.pop(handle)
                try:
                    code = executor.result(handle, job)
                except Exception as exc:  # a worker that died (killed, out of memory): that cell failed
                    print(f"{job[2].name}: worker failed: {exc!r}", file=sys.stderr)
                    code = 1
                release(job[2])
                finished += 1
                failed += code != 0 or not is_done(job[2])
                on_done()
                elapsed = time.monotonic() - start
                eta = elapsed / finished * (len(queue) + len(running))
                print(f"[{finished + total - len(pending):4d}/{total}] {job[2].name[:60]:60s} "
                      f"exit {code}  elapsed {elapsed:6.0f} s  eta {eta:6.0f} s", file=sys.stderr)
    except KeyboardInterrupt:
        executor.close(cancel=True)
        for job in running.values():
            release(job[2])
        print("sweep interrupted; re-run the same command to resume", file=sys.stderr)
        return failed, True
    executor.close(cancel=False)
    if skipped:  # not failures: the other sweep runs them; the last to finish gathers every row
        print(f"sweep: {skipped} cell(s) skipped, another sweep holds them; re-run this command once it is done "
              "to gather their rows", file=sys.stderr)
    return failed, False
