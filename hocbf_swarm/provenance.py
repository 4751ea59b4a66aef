"""Where a result came from: the code, its dependencies, the numeric profile and the host, as
written into summary.json and sweep.json (`provenance`) and printed by `swarm report`.

A run's `trajectory_sha256` is reproducible given the code (the package version and git
commit, and whether the checkout had changes), numpy's release and numeric profile
(hocbf_swarm/numerics.py: SIMD level and BLAS kernels move last bits), the QP solvers' releases
and the scenario; the rest (host, CPU, start time) says where and when it ran. Each value is
what this process sees: a robot process launched by the same `swarm` on the same host sees the
same. Nothing here fails a run: a fact that cannot be read is null.
"""

from __future__ import annotations

import datetime
import functools
import os
import platform
import socket
import subprocess
from importlib import metadata
from pathlib import Path
from typing import Any

from hocbf_swarm import __version__, numerics

# The packages whose releases a trajectory or a timing depends on
KEY_PACKAGES = ("numpy", "daqp", "osqp", "scipy", "msgpack", "eclipse-zenoh", "rerun-sdk")
SOURCE_ROOT = Path(__file__).resolve().parent.parent  # the checkout, for an editable install


@functools.lru_cache(maxsize=8)
def git_state(root: Path = SOURCE_ROOT) -> dict[str, Any] | None:
    """The checkout's commit and whether tracked files differ from it (None outside git); read
    once per process (a sweep's worker runs many cells)."""
    try:
        commit = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                                timeout=5)
        if commit.returncode != 0:
            return None
        status = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                                capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    return {"commit": commit.stdout.strip(), "dirty": bool(status.stdout.strip()) if status.returncode == 0 else None}


def package_versions(names: tuple[str, ...] = KEY_PACKAGES) -> dict[str, str | None]:
    out: dict[str, str | None] = {}
    for name in names:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def cpu_model() -> str | None:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or None


def provenance(started: datetime.datetime | None = None) -> dict[str, Any]:
    """The `provenance` block (module docstring); `started` defaults to now (UTC)."""
    started = started or datetime.datetime.now(datetime.timezone.utc)
    return {
        "package": "hocbf-swarm", "version": __version__, "git": dict(state) if (state := git_state()) else None,
        "python": platform.python_version(), "packages": package_versions(), "numerics": numerics.profile(),
        "host": socket.gethostname(), "platform": platform.platform(), "cpu": cpu_model(),
        "cpu_count": os.cpu_count(), "started_utc": started.isoformat(timespec="seconds"),
    }


def describe(block: dict[str, Any]) -> list[str]:
    """A provenance block as the lines `swarm report` prints."""
    git = block.get("git") or {}
    commit = git.get("commit")
    code = f"{block.get('package')} {block.get('version')}" + (
        f", commit {commit[:12]}{' with uncommitted changes' if git.get('dirty') else ''}" if commit else
        ", not a git checkout")
    packages = ", ".join(f"{k} {v}" for k, v in (block.get("packages") or {}).items() if v)
    num = block.get("numerics") or {}
    profile = (f"numpy SIMD {'+'.join(num.get('numpy_simd') or []) or 'baseline'}, OpenBLAS {num.get('openblas_core')}"
               f" ({'the reference profile' if num.get('reference') else 'NOT the reference profile'})")
    return [f"code: {code}", f"python {block.get('python')}; {packages}", f"numerics: {profile}",
            f"host: {block.get('host')} ({block.get('cpu')}, {block.get('cpu_count')} CPUs, {block.get('platform')}); "
            f"started {block.get('started_utc')}"]
