"""`swarm rerun RUN_DIR`: a recording from a finished run's record, for runs made without --rerun."""

from __future__ import annotations

import contextlib
import io
import json
import logging
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
from conftest import env_with_rerun

from hocbf_swarm import api
from hocbf_swarm.inproc import run_inproc
from hocbf_swarm.world.replay import BRAKED_COLOUR, STATUS_COLOURS, replay, status_colours


def test_a_finished_run_becomes_a_recording_with_every_entity(tmp_path, monkeypatch):
    s = api.load_scenario("crossing", ["time.transport=inproc", "time.mode=lockstep", "world.figures=false",
                                       "duration_s=2"])
    logging.disable(logging.CRITICAL)
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            run_inproc(s, tmp_path / "r")
    finally:
        logging.disable(logging.NOTSET)
    assert not (tmp_path / "r" / "recording.rrd").exists()  # RERUN=off under test (tests/conftest.py)
    monkeypatch.delenv("RERUN")  # rerun-sdk itself writes nothing under RERUN=off
    path = replay(tmp_path / "r", s)
    assert path == tmp_path / "r" / "recording.rrd"
    data = path.read_bytes()
    assert data[:4] == b"RRF2"  # rerun's file magic
    for entity in (b"world/robots", b"world/velocities", b"world/goals", b"world/workspace",
                   b"safety/min_h_robot", b"safety/pairs/", b"sim_time"):
        assert entity in data, entity
    out = subprocess.run([sys.executable, "-m", "hocbf_swarm", "rerun", str(tmp_path / "r"), "--out",
                          str(tmp_path / "again.rrd")], capture_output=True, text=True, timeout=120,
                         env=env_with_rerun())
    assert out.returncode == 0 and (tmp_path / "again.rrd").stat().st_size > 1000, out.stderr
    assert "rerun " in out.stdout


def test_a_directory_without_a_record_or_rerun_off_is_an_error_that_says_so(tmp_path):
    out = subprocess.run([sys.executable, "-m", "hocbf_swarm", "rerun", str(tmp_path)], capture_output=True,
                         text=True, timeout=60, env=env_with_rerun())
    assert out.returncode == 2 and "no run record" in out.stderr
    out = subprocess.run([sys.executable, "-m", "hocbf_swarm", "rerun", str(tmp_path)], capture_output=True,
                         text=True, timeout=60)  # RERUN=off (tests/conftest.py)
    assert out.returncode == 2 and "RERUN=off" in out.stderr


def test_robots_are_coloured_by_qp_status_and_grey_when_braked():
    colours = status_colours(np.array([0, 1, 2, 3, 0]), np.array([0, 0, 0, 0, 1]))
    assert (colours[:4] == STATUS_COLOURS).all() and (colours[4] == BRAKED_COLOUR).all()


def _run(run_dir, scenario: str, *sets: str) -> None:
    """`scenario` in process, lockstep, quiet, without figures, into run_dir."""
    s = api.load_scenario(scenario, ["time.transport=inproc", "time.mode=lockstep", "world.figures=false", *sets])
    logging.disable(logging.CRITICAL)
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            run_inproc(s, run_dir)
    finally:
        logging.disable(logging.NOTSET)


def _run_here(run_dir, *sets):
    _run(run_dir, "crossing", "duration_s=1", *sets)


def test_every_run_writes_its_recording_unless_told_not_to(tmp_path, monkeypatch):
    monkeypatch.delenv("RERUN", raising=False)
    _run_here(tmp_path / "default")
    assert (tmp_path / "default" / "recording.rrd").read_bytes()[:4] == b"RRF2"
    _run_here(tmp_path / "off", "world.recording=false")
    assert not (tmp_path / "off" / "recording.rrd").exists()
    monkeypatch.setenv("RERUN", "off")
    _run_here(tmp_path / "env")
    assert not (tmp_path / "env" / "recording.rrd").exists()


def test_contacts_are_events_on_the_timeline(tmp_path, monkeypatch):
    """A run without pair rows collides (tests/test_integration.py's case, in process): its
    contacts are in the recording as events."""
    monkeypatch.delenv("RERUN", raising=False)
    _run_here(tmp_path / "hit", "control.inter_robot=false", "duration_s=4")
    assert json.loads((tmp_path / "hit" / "summary.json").read_text())["collisions"] > 0
    assert b"events/contacts" in (tmp_path / "hit" / "recording.rrd").read_bytes()
    _run_here(tmp_path / "clean", "duration_s=4")  # the same crossing with its rows: no contact, no events
    assert b"events/contacts" not in (tmp_path / "clean" / "recording.rrd").read_bytes()


def rrd_contents(path) -> tuple[set[str], str]:
    """The entity paths of a .rrd and its tables as rerun's own reader prints them (`rerun rrd
    print -vvv`: the data too, so view names can be found), after `rerun rrd verify` passed."""
    rerun = [str(Path(sys.executable).parent / "rerun")]  # rerun-sdk's command, installed beside python
    checked = subprocess.run([*rerun, "rrd", "verify", str(path)], capture_output=True, text=True, timeout=120)
    assert checked.returncode == 0, checked.stderr[-2000:]
    printed = subprocess.run([*rerun, "rrd", "print", "-vvv", str(path)], capture_output=True, text=True, timeout=120)
    assert printed.returncode == 0, printed.stderr[-2000:]
    entities = set(re.findall(r" - (/[^ ]+) - ", printed.stdout))
    return entities, printed.stdout


def _recording(run_dir, scenario, *sets):
    _run(run_dir, scenario, *sets)
    return rrd_contents(run_dir / "recording.rrd")


def test_a_killed_leaders_run_records_its_inputs_graph_network_and_events(tmp_path, monkeypatch):
    monkeypatch.delenv("RERUN", raising=False)
    entities, printed = _recording(tmp_path / "lf", "leader_failure", "duration_s=4", "network.delay=50ms",
                                   "network.loss=20%")
    summary = json.loads((tmp_path / "lf" / "summary.json").read_text())
    assert summary["topology_switches"] and summary["dead_at_s"]  # what the events must show
    for entity in ("/world/robots", "/world/inputs", "/world/velocities", "/world/formation",
                   "/network/totals", "/events/topology", "/events/deaths", "/safety/min_h_robot"):
        assert entity in entities, (entity, sorted(entities))
    assert {f"/network/{series}/robot_{i}" for i in range(4) for series in ("age_s", "missed")} <= entities
    assert any(e.startswith("/network/age_s/pair_") for e in entities)
    assert any(e.startswith("/safety/pairs/") for e in entities)
    for view in ("[workspace]", "[safety: h]", "[network: knowledge age (s)]", "[events]"):  # the blueprint
        assert view in printed, view
    assert not any(e.startswith("/world3d") for e in entities)  # a planar swarm has no 3-D view


def test_a_3d_swarm_is_recorded_in_3d_and_the_views_are_declared(tmp_path, monkeypatch):
    from test_pinned_trajectories import THREE_D

    monkeypatch.delenv("RERUN", raising=False)
    entities, printed = _recording(tmp_path / "3d", "case_study", *THREE_D, "duration_s=2")
    for entity in ("/world3d/robots", "/world3d/velocities", "/world3d/inputs", "/world3d/goals",
                   "/world3d/workspace", "/world/robots"):
        assert entity in entities, entity
    assert "[workspace 3-D]" in printed and "[3D]" in printed


def test_swarm_rerun_takes_reruns_own_script_flags(tmp_path):
    _run_here(tmp_path / "r")
    out = subprocess.run([sys.executable, "-m", "hocbf_swarm", "rerun", str(tmp_path / "r"), "--save",
                          str(tmp_path / "saved.rrd")], capture_output=True, text=True, timeout=120,
                         env=env_with_rerun())
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "saved.rrd").read_bytes()[:4] == b"RRF2"
    helped = subprocess.run([sys.executable, "-m", "hocbf_swarm", "rerun", "--help"], capture_output=True, text=True,
                            timeout=60)
    assert all(flag in helped.stdout for flag in ("--connect", "--serve", "--save", "--stdout"))


def test_knowledge_ages_count_the_steps_a_neighbours_share_came_too_late(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    from hocbf_swarm.world.replay import knowledge_ages

    (tmp_path / "assumptions").mkdir()
    t = [0.02, 0.04, 0.06, 0.08, 0.10]
    rows = {"t_s": t + t, "robot": [0] * 5 + [1] * 5, "neighbour": [1] * 5 + [0] * 5,
            "u_hat_error": [0.0] * 10,
            # robot 0's knowledge of 1 ages twice in a row (two shares lost), then is fresh again
            "age_s": [0.02, 0.02, 0.04, 0.06, 0.02] + [0.02] * 5}
    pq.write_table(pa.table(rows), tmp_path / "assumptions" / "part-0.parquet")
    known = knowledge_ages(tmp_path, np.array(t), 2, 0.02)
    assert known["missed"][:, 0].tolist() == [0, 0, 1, 1, 0] and known["missed"][:, 1].tolist() == [0] * 5
    assert known["age"][:, 0].tolist() == [0.02, 0.02, 0.04, 0.06, 0.02]
    assert known["pair_missed"][(0, 1)].sum() == 2 and known["pair_missed"][(1, 0)].sum() == 0
    frames = np.array([0.04, 0.10])  # two frames: the steps since the previous frame add up
    assert knowledge_ages(tmp_path, frames, 2, 0.02)["missed"][:, 0].tolist() == [0, 2]


def test_a_run_recorded_before_the_braked_column_and_the_assumptions_still_replays(tmp_path, monkeypatch):
    import shutil

    import pyarrow.parquet as pq

    _run_here(tmp_path / "r")
    for part in (tmp_path / "r" / "timeseries").glob("*.parquet"):  # as an old record: no braked column
        pq.write_table(pq.read_table(part).drop(["braked"]), part)
    shutil.rmtree(tmp_path / "r" / "assumptions")
    monkeypatch.delenv("RERUN", raising=False)
    s = api.load_scenario(tmp_path / "r" / "scenario.json")
    path = replay(tmp_path / "r", s, str(tmp_path / "old.rrd"))
    entities, _ = rrd_contents(path)
    assert {"/world/robots", "/world/velocities", "/safety/min_h_robot", "/network/totals"} <= entities
    assert not any(e.startswith("/network/age_s") for e in entities)  # nothing recorded to show
