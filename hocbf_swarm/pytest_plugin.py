"""A pytest plugin (registered by the package's pytest11 entry point): a `swarm` fixture for
a user's own tests, and the `integration` marker.

    import pytest

    @pytest.mark.integration
    def test_my_barrier_survives_a_bad_network(swarm):
        result = swarm.run("swap_circle", {"control.barrier": "mine", "network.delay": "100ms",
                                           "network.loss": "30%", "time.mode": "lockstep"})
        assert result.completed and result.collisions == 0

Each run gets its own directory under the test's tmp_path (`swarm.runs` lists them); it runs
over real processes and real Zenoh sessions unless the scenario or `transport="inproc"` says
otherwise. It draws no figures and writes no rerun recording unless the scenario or the
overrides set `world.figures` or `world.recording` (`swarm plot` and `swarm rerun` make them
from a run's directory later). At teardown any process of the test's runs still alive is killed by its pid (only a
process whose command line is one of this package's and names the run's directory), and the
test fails if one was found: a run must leave none behind.
"""

from __future__ import annotations

import os
import signal
from pathlib import Path
from typing import Any

import pytest

INTEGRATION = "integration: starts real processes talking over real Zenoh sessions"


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", INTEGRATION)


class SwarmRunner:
    """The `swarm` fixture's object: `run` like hocbf_swarm.run, each run in a fresh directory."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.runs: list[Path] = []

    def run(self, scenario: Any = None, overrides: Any = (), **options: Any):
        """hocbf_swarm.run(scenario, overrides, out=<a fresh directory>, **options), without the
        end's figures and rerun recording unless the scenario or the overrides set
        world.figures or world.recording: a test wants the result, and for a short run those
        two cost more than the run (`swarm plot RUN_DIR` and `swarm rerun RUN_DIR` make them
        from the directory later)."""
        from hocbf_swarm.api import run, scenario_tree

        out = self.root / f"run-{len(self.runs)}"
        self.runs.append(out)
        tree = scenario_tree(scenario, overrides)  # a Scenario object's tree sets every key: its own stand
        world = tree.setdefault("world", {})
        if isinstance(world, dict):  # anything else: the scenario's check names it
            for key in ("figures", "recording"):
                world.setdefault(key, False)
        return run(tree, (), out, **options)

    def leftovers(self) -> list[int]:
        """The pids of this test's runs (from their summaries) whose processes are still alive
        and are this package's, for that run."""
        import json

        alive = []
        for out in self.runs:
            try:
                processes = json.loads((out / "summary.json").read_text()).get("processes", [])
            except (OSError, ValueError):
                continue
            for entry in processes:
                pid = entry.get("pid")
                if pid and pid != os.getpid() and _runs_in(pid, out):
                    alive.append(int(pid))
        return alive


def _runs_in(pid: int, run_dir: Path) -> bool:
    """Whether process `pid` is alive and is one of this package's processes of `run_dir`
    (its command line names the package and the run's directory or scenario file)."""
    try:
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return False
    text = b" ".join(cmdline).decode(errors="replace")
    return "hocbf_swarm" in text and str(run_dir) in text


@pytest.fixture
def swarm(tmp_path: Path):
    """Runs of swarms for one test (module docstring)."""
    runner = SwarmRunner(tmp_path / "swarm")
    runner.root.mkdir(parents=True, exist_ok=True)
    yield runner
    leftovers = runner.leftovers()
    for pid in leftovers:
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass
    if leftovers:
        pytest.fail(f"processes left behind by the test's runs (killed now): {leftovers}")
