"""The container deployment without a Docker daemon (this machine has the client only): the
image's build context installs the whole package, docker-compose.yml's services fit together,
and its mesh profile's command lines, run as processes on loopback addresses with the
volumes as directories (and a 6 s lockstep scenario), give the pinned one-router trajectory
with credentials and both routers."""

from __future__ import annotations

import json
import re
import shutil
import socket
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
import yaml
from test_mesh_runs import wait_port
from test_pinned_trajectories import PINNED

from hocbf_swarm.cli import build_parser

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

ROOT = Path(__file__).resolve().parent.parent
COMPOSE = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
SERVICES: dict[str, dict] = COMPOSE["services"]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
APP = "/app"  # the image's WORKDIR, where the Dockerfile copies the checkout's folders


def profile(name: str | None) -> dict[str, dict]:
    """The services `docker compose [--profile name] up` starts: those without a profile, or
    those of the profile."""
    return {k: v for k, v in SERVICES.items() if (name in v.get("profiles", [])) or (name is None and
                                                                                  "profiles" not in v)}


def test_the_image_context_builds_a_wheel_with_every_module(tmp_path):
    """What `docker build` would install: the Dockerfile's COPY lines into a context, then its
    `pip install .` as a wheel build from exactly that context (a missing folder failed here)."""
    context = tmp_path / "context"
    context.mkdir()
    dockerfile = (ROOT / "Dockerfile").read_text()
    for line in re.findall(r"^COPY (.+)$", dockerfile, re.M):
        *sources, dest = line.split()
        for source in sources:
            target = context / (source if dest.endswith("/") or dest == "./" else dest)
            if (ROOT / source).is_dir():
                shutil.copytree(ROOT / source, target, ignore=shutil.ignore_patterns("__pycache__"))
            else:
                shutil.copy(ROOT / source, target)
    built = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(tmp_path / "dist"),
                            str(context)], capture_output=True, text=True, timeout=300)
    assert built.returncode == 0, built.stderr[-3000:]
    (wheel,) = (tmp_path / "dist").glob("*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for package, folder in PYPROJECT["tool"]["setuptools"]["package-dir"].items():
        for source in (ROOT / folder).glob("*.py"):
            assert f"{package.replace('.', '/')}/{source.name}" in names, (package, source.name)
    assert "hocbf_swarm/scenarios/case_study.toml" in names and "hocbf_swarm/scenarios/stress/suite.toml" in names


@pytest.mark.parametrize("name", [None, "mesh"])
def test_the_compose_services_are_swarm_commands_that_fit_together(name):
    services = profile(name)
    parser = build_parser()
    volumes = set(COMPOSE.get("volumes", {}))
    args = {}
    for service, spec in services.items():
        assert spec.get("build") == ".", service  # the one image (Dockerfile: ENTRYPOINT swarm)
        args[service] = parser.parse_args(spec["command"])  # a typo'd flag would exit here
        for dep in spec.get("depends_on", {}):
            assert dep in services, (service, dep)
        for mount in spec.get("volumes", []):
            source = mount.split(":")[0]
            assert source.startswith("./") or source in volumes, (service, mount)
        for path in re.findall(rf"{APP}/(\S+)", " ".join(spec["command"])):  # files of the image
            assert (ROOT / path).exists(), (service, path)
    (creds,) = [a for a in args.values() if a.command == "credentials"]
    robots = {s: a for s, a in args.items() if a.command == "agent"}
    assert sorted(a.id for a in robots.values()) == list(range(creds.robots))  # one service per robot id
    worlds = [a for a in args.values() if a.command == "world"]
    assert len(worlds) == 1 and {a.run_id for a in [*worlds, *robots.values()]} == {worlds[0].run_id}
    for service, a in args.items():
        given = getattr(a, "credentials", None)
        files = given if isinstance(given, list) else [given]
        expected = {"world": "world", "agent": f"robot-{getattr(a, 'id', '')}"}.get(a.command)
        if expected is not None:  # each process passes its own identity's file
            assert [Path(str(f)).name for f in files] == [f"{expected}.json"], service
        for endpoint in getattr(a, "connect", None) or []:  # a peer by service name, which listens there
            host, port = re.fullmatch(r"tcp/([\w-]+):(\d+)", endpoint).groups()
            assert host in services, (service, endpoint)
            listens = args[host].listen if isinstance(args[host].listen, list) else [args[host].listen or ""]
            assert any(e.endswith(f":{port}") for e in listens), (service, endpoint)
    routers = [a for a in args.values() if a.command == "router"]
    assert all(r.routers == len(routers) == creds.routers for r in routers) if routers else not creds.routers


def _free_port(host: str) -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def as_processes(services: dict[str, dict], tmp: Path) -> tuple[dict[str, list[str]], dict[str, tuple[str, int]]]:
    """Each service's command line as a process here: service k on 127.0.1.k (its listen port a
    free one), its peers' names by their addresses, its volumes as directories of `tmp` and
    /app as this checkout."""
    hosts = {s: f"127.0.1.{k + 1}" for k, s in enumerate(services)}
    ports = {s: _free_port(hosts[s]) for s in services}
    out = {}
    for service, spec in services.items():
        line = json.dumps(spec["command"])
        for mount in spec.get("volumes", []):
            source, target = mount.split(":")[:2]
            here = tmp / source.lstrip("./")
            here.mkdir(parents=True, exist_ok=True)
            line = line.replace(f'"{target}/', f'"{here}/').replace(f'"{target}"', f'"{here}"')
        line = line.replace(f'"{APP}/', f'"{ROOT}/')
        line = re.sub(r"tcp/0\.0\.0\.0:\d+", f"tcp/{hosts[service]}:{ports[service]}", line)
        for peer in services:
            line = re.sub(rf"tcp/{re.escape(peer)}:\d+", f"tcp/{hosts[peer]}:{ports[peer]}", line)
        out[service] = json.loads(line)
    return out, {s: (hosts[s], ports[s]) for s in services}


@pytest.mark.integration
def test_the_compose_mesh_profile_runs_as_processes_with_its_credentials_and_routers(tmp_path):
    """Its command lines as they are, but for the scenario: the case study for 6 s in lockstep
    (the compose file's runs 20 s in realtime), so the mesh must give its pinned trajectory."""
    services = profile("mesh")
    lines, addresses = as_processes(services, tmp_path)
    swarm = [sys.executable, "-m", "hocbf_swarm"]
    short = tmp_path / "case_study_6s.json"
    short.write_text(subprocess.run([*swarm, "check", "case_study", "--set", "duration_s=6", "--set",
                                     "time.mode=lockstep", "--set", "world.figures=false"], capture_output=True,
                                    text=True, check=True).stdout)
    compose_scenario = str(ROOT / "scenarios" / "case_study.toml")
    assert all(compose_scenario in line for s, line in lines.items() if "--scenario" in line)
    lines = {s: [str(short) if arg == compose_scenario else arg for arg in line] for s, line in lines.items()}
    one_shot = [s for s in services if any(d.get("condition") == "service_completed_successfully"
                                           for spec in services.values() for dep, d in spec.get("depends_on",
                                                                                                {}).items()
                                           if dep == s)]
    for service in one_shot:
        done = subprocess.run([*swarm, *lines[service]], capture_output=True, text=True, timeout=60)
        assert done.returncode == 0, done.stderr
    procs: dict[str, subprocess.Popen] = {}
    order = ["router", "edge-router", "world-mesh"] + [s for s in services if s.startswith("mesh-robot")]
    assert set(order) | set(one_shot) == set(services)
    try:
        for service in order:
            procs[service] = subprocess.Popen([*swarm, *lines[service]], stdout=open(tmp_path / f"{service}.log", "w"),
                                              stderr=subprocess.STDOUT)
            if "router" in service:  # up before whoever connects to it (depends_on: service_started)
                wait_port(*addresses[service], procs[service])
        assert procs["world-mesh"].wait(timeout=240) == 0, (tmp_path / "world-mesh.log").read_text()[-3000:]
        assert all(procs[s].wait(timeout=60) == 0 for s in order if s.startswith("mesh-robot"))
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.terminate()
                proc.wait(timeout=10)
    summary = json.loads((tmp_path / "runs" / "compose-mesh" / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["trajectory_sha256"] == PINNED["case_study_6s"]
    assert summary["robots"] == 5 and summary["rejected_messages"] == {}
