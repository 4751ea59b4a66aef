"""Default run and sweep directories are claimed, so runs started in the same second stay apart."""

from __future__ import annotations

import multiprocessing
from pathlib import Path

import hocbf_swarm
from hocbf_swarm import rundirs


def test_a_claimed_directory_is_new_and_the_next_claim_of_its_name_gets_a_suffix(tmp_path):
    first = rundirs.claim(tmp_path / "runs", "20261224-120000-swap")
    second = rundirs.claim(tmp_path / "runs", "20261224-120000-swap")
    assert first.is_dir() and second.is_dir()
    assert (first.name, second.name) == ("20261224-120000-swap", "20261224-120000-swap-2")


def _claim(parent: str) -> str:
    return str(rundirs.claim(Path(parent), "same-second"))


def test_processes_claiming_one_name_at_once_each_get_their_own(tmp_path):
    with multiprocessing.get_context("spawn").Pool(4) as pool:
        got = pool.map(_claim, [str(tmp_path)] * 16)
    assert len(set(got)) == 16
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(Path(g).name for g in got)


def test_two_runs_in_the_same_second_write_two_directories(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(rundirs, "stamp", lambda: "20261224-120000")
    short = {"duration_s": 1, "time.mode": "lockstep", "world.figures": False}
    first = hocbf_swarm.run("case_study", short, transport="inproc")
    kept = (first.run_dir / "summary.json").read_text()
    second = hocbf_swarm.run("case_study", {**short, "duration_s": 2}, transport="inproc")
    assert (first.run_dir.name, second.run_dir.name) == ("20261224-120000-case_study", "20261224-120000-case_study-2")
    assert (first.run_dir / "summary.json").read_text() == kept  # the second run did not write over it
    assert (first.summary["simulated_s"], second.summary["simulated_s"]) == (1.0, 2.0)
