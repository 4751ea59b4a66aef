"""Provenance (hocbf_swarm/provenance.py): the checkout's commit and whether it has changes, the
key packages' releases, the numeric profile and the host, and the lines `swarm report` prints."""

from __future__ import annotations

import subprocess
from importlib import metadata

import numpy as np

from hocbf_swarm.provenance import SOURCE_ROOT, describe, git_state, provenance


def _git(root, *args):
    subprocess.run(["git", "-C", str(root), *args], check=True, capture_output=True, timeout=30)


def test_the_block_names_this_checkout_its_packages_and_its_numeric_profile():
    block = provenance()
    head = subprocess.run(["git", "-C", str(SOURCE_ROOT), "rev-parse", "HEAD"], capture_output=True, text=True)
    assert block["git"]["commit"] == head.stdout.strip()
    assert block["packages"]["numpy"] == np.__version__ == metadata.version("numpy")
    assert block["numerics"]["reference"] and block["cpu_count"] >= 1 and block["started_utc"].endswith("+00:00")
    lines = describe(block)
    assert block["git"]["commit"][:12] in lines[0] and "the reference profile" in lines[2]


def test_a_changed_checkout_is_dirty_and_a_plain_directory_has_no_git(tmp_path):
    repo = tmp_path / "repo"
    repo.mkdir()
    _git(repo, "init", "-q")
    (repo / "a.txt").write_text("1")
    _git(repo, "add", "a.txt")
    _git(repo, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "a")
    assert git_state(repo)["dirty"] is False
    git_state.cache_clear()  # read once per process: a test that changes the checkout asks again
    (repo / "b.txt").write_text("untracked files do not count")
    assert git_state(repo)["dirty"] is False
    (repo / "a.txt").write_text("2")
    git_state.cache_clear()
    assert git_state(repo)["dirty"] is True
    plain = tmp_path / "plain"
    plain.mkdir()
    assert git_state(plain) is None
    assert "not a git checkout" in describe({**provenance(), "git": None})[0]
