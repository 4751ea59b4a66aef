"""Shared fixtures and helpers of the test suite."""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

# Hypothesis, for every property test: 300 examples by default, HYPOTHESIS_PROFILE=long for 20,000
# (a profile is global once loaded; the codec tests' modules used to load this one themselves).
settings.register_profile("ci", max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("long", max_examples=20000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

# Runs under test write no rerun recording at their end (world.recording; ~1 s each over ~200
# runs): the tests of the recording, and of --rerun, run with RERUN taken out of their env.
os.environ["RERUN"] = "off"


def env_with_rerun() -> dict[str, str]:
    """This environment without RERUN=off: for a run that must record its rerun view."""
    return {k: v for k, v in os.environ.items() if k != "RERUN"}


@pytest.fixture(autouse=True)
def zenoh_only_in_integration_tests(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> None:
    """A test that opens a Zenoh session in this process must carry `pytest.mark.integration`:
    the suite runs the others side by side (README), and a session's timing is not theirs."""
    if request.node.get_closest_marker("integration") is None:
        import zenoh

        def refuse(*args: object, **kwargs: object) -> None:
            raise AssertionError(f"{request.node.nodeid} opens a Zenoh session: mark it pytest.mark.integration")

        monkeypatch.setattr(zenoh, "open", refuse)


@pytest.fixture(autouse=True)
def lockstep_tests_run_lockstep_only(request: pytest.FixtureRequest) -> Iterator[None]:
    """A test marked `lockstep` runs beside another one (README: the suite's second stage runs
    them two at a time), which a lockstep run allows (its trajectory does not depend on the
    host's load) and a realtime one does not. So every run it leaves under its tmp_path must
    be lockstep, and the mark goes only with `integration` (the first stage's tests share the
    host already)."""
    marked = request.node.get_closest_marker("lockstep") is not None
    if marked:
        assert request.node.get_closest_marker("integration") is not None, \
            f"{request.node.nodeid}: the lockstep mark is for integration tests"
    # taken now, so that tmp_path is torn down after this fixture, not before
    tmp_path = request.getfixturevalue("tmp_path") if marked and "tmp_path" in request.fixturenames else None
    yield
    if tmp_path is None:
        return
    for path in tmp_path.rglob("scenario.json"):
        mode = json.loads(path.read_text()).get("time", {}).get("mode")
        assert mode == "lockstep", f"{request.node.nodeid} ran {path.parent} as a {mode} run: not a lockstep test"


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


def runs_two_at_a_time(run: Callable[..., dict], base: Path, jobs: dict[str, tuple]) -> Iterator[dict[str, Future]]:
    """For a module-scoped fixture (`yield from`): start every `run(base / name, *args)` of
    `jobs`, as many at once as there are CPUs (two here); a test takes its summary with
    `.result()`, which re-raises what its run raised. The module ends only when every run has
    (so no run competes with the next module's tests, some of which keep real time).

    For in-process runs (one process each, one CPU each): a module's runs then take half the
    wall time they take one after another, and lockstep trajectories do not depend on the load.
    """
    with ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
        yield {name: pool.submit(run, base / name, *args) for name, args in jobs.items()}
