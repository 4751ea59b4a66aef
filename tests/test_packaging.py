"""The package as a user gets it: one import name, the Dockerfile in step with pyproject, and a
user's own project (with its own `models/`, `world/` and `agents/`) whose pytest runs swarms
over real processes through the installed wheel and the `swarm` fixture, with an external
package's barrier found by name in every process."""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import sysconfig
import textwrap
import time
from pathlib import Path

import pytest

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

ROOT = Path(__file__).resolve().parent.parent
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
OURS = ("hocbf_swarm", "__editable__", "distance_barrier", "pip", "setuptools", "_distutils_hack",
        "distutils-precedence", "pkg_resources", "__pycache__")


def test_one_import_name_is_installed_and_the_folders_stay_at_the_top():
    mapping = PYPROJECT["tool"]["setuptools"]["package-dir"]
    packages = PYPROJECT["tool"]["setuptools"]["packages"]
    assert all(name == "hocbf_swarm" or name.startswith("hocbf_swarm.") for name in packages)
    assert set(packages) == set(mapping)
    for folder in ("agents", "world", "protocol"):  # the design card's layout
        assert mapping[f"hocbf_swarm.{folder}"] == folder and (ROOT / folder / "__init__.py").exists()


def test_the_dockerfile_copies_every_folder_the_package_installs():
    copied = set(re.findall(r"^COPY (\S+) \1$", (ROOT / "Dockerfile").read_text(), re.M))
    folders = {path.split("/")[0] for path in PYPROJECT["tool"]["setuptools"]["package-dir"].values()}
    assert folders <= copied, f"the Dockerfile lacks {sorted(folders - copied)}"


@pytest.fixture(scope="module")
def venv(tmp_path_factory) -> Path:
    return fresh_environment(tmp_path_factory.mktemp("fresh"))


def fresh_environment(tmp: Path) -> Path:
    """A new venv holding the wheel of this checkout and nothing else of it; the dependencies
    it would download come from this environment's site-packages instead (linked, not copied,
    and without this checkout's editable install)."""
    dist = tmp / "dist"
    for source in (ROOT, ROOT / "examples" / "distance_barrier"):
        subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(dist), str(source)],
                       check=True, capture_output=True, timeout=300)
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, capture_output=True, timeout=300)
    python = venv / "bin" / "python"
    site = Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               check=True, capture_output=True, text=True).stdout.strip())
    deps = tmp / "deps"
    deps.mkdir()
    for entry in Path(sysconfig.get_paths()["purelib"]).iterdir():
        if not entry.name.startswith(OURS):
            (deps / entry.name).symlink_to(entry)
    (site / "_deps.pth").write_text(f"{deps}\n")
    wheels = sorted(str(w) for w in dist.glob("*.whl"))
    subprocess.run([str(python), "-m", "pip", "install", "-q", "--no-deps", "--no-index", *wheels], check=True,
                   capture_output=True, timeout=300)
    return venv


USER_TEST = '''
    import signal
    import time

    import pytest

    import agents
    import models
    import world


    @pytest.mark.integration
    def test_a_faulty_network_over_processes(swarm):
        assert models.OURS and world.OURS and agents.OURS  # the user's own packages, not the testbed's
        result = swarm.run("case_study", {"network.delay": "100ms", "network.loss": "30%", "duration_s": 4,
                                          "time.mode": "lockstep", "world.figures": False})
        assert result.completed and result.robots == 5
        share = result.network["share"]
        assert share["delay_ms_mean"] >= 99.0 and 0.2 < share["loss_measured"] < 0.4
        assert len(set(result.pids)) == 6  # a world and five robots, each its own process
        assert result.timeseries().num_rows == 5 * (2000 + 1)
        print("SHA", result.trajectory_sha256)
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


    def test_ctrl_c_still_stops_this_pytest():
        print("WAITING", flush=True)
        time.sleep(120)
'''


@pytest.mark.lockstep
@pytest.mark.integration
def test_a_users_project_runs_a_faulty_swarm_from_its_own_pytest_and_ctrl_c_still_works(venv, tmp_path):
    project = tmp_path / "project"
    for name in ("models", "world", "agents"):  # what broke the old install: generic top-level names
        (project / name).mkdir(parents=True)
        (project / name / "__init__.py").write_text("OURS = True\n")
    (project / "test_user.py").write_text(textwrap.dedent(USER_TEST))
    # SIGINT as a terminal gives it: a suite started from a background job (`cmd &` in a script)
    # inherits SIGINT ignored, and Python keeps an ignored SIGINT ignored (this test then failed
    # on the handler check and hung on the Ctrl-C). -X faulthandler: should it ever hang after
    # the Ctrl-C, SIGABRT makes it print every thread's stack into the failure message.
    proc = subprocess.Popen([str(venv / "bin" / "python"), "-X", "faulthandler", "-m", "pytest", "-s", "-q", "-p",
                             "no:cacheprovider", "test_user.py"], cwd=project, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    lines = []
    deadline = time.monotonic() + 240
    for line in proc.stdout:
        lines.append(line)
        if "WAITING" in line:
            break
        assert time.monotonic() < deadline, "".join(lines)
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)  # Ctrl-C, after the first test ran a swarm in this pytest
    try:
        rest, _ = proc.communicate(timeout=90)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGABRT)
        stacks, _ = proc.communicate(timeout=30)
        raise AssertionError("the user's pytest did not end after Ctrl-C:\n" + "".join(lines) + stacks) from None
    output = "".join(lines) + rest
    assert "1 passed" in output and "KeyboardInterrupt" in output, output
    assert proc.returncode == 2, output  # pytest's "interrupted"
    assert re.search(r"SHA [0-9a-f]{64}", output)


@pytest.mark.lockstep
@pytest.mark.integration
def test_an_external_packages_barrier_runs_over_processes_and_in_process_alike(venv, tmp_path):
    summaries = {}
    for transport in ("zenoh", "inproc"):
        out = tmp_path / transport
        done = subprocess.run([str(venv / "bin" / "swarm"), "run", "swap_circle", "--out", str(out), "--quiet",
                               "--set", "control.barrier=distance_hocbf", "--set", "time.mode=lockstep",
                               "--set", f"time.transport={transport}", "--set", "duration_s=5",
                               "--set", "world.figures=false"], cwd=tmp_path, capture_output=True, text=True,
                              timeout=300)
        assert done.returncode == 0, done.stderr[-2000:]
        summaries[transport] = json.loads((out / "summary.json").read_text())
    assert summaries["zenoh"]["trajectory_sha256"] == summaries["inproc"]["trajectory_sha256"]
    assert summaries["zenoh"]["controller"]["barrier"] == "distance_hocbf"
    assert summaries["zenoh"]["collisions"] == 0
    robots = [p for p in summaries["zenoh"]["processes"] if p["role"] == "robot"]
    assert len({p["pid"] for p in robots}) == 6 and all(p["exit_code"] == 0 for p in robots)
