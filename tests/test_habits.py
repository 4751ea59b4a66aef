"""The codebase's habits, checked: floors that import only downwards, lint, types on the
lower floors, a docstring and a direct test for every module."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

ROOT = Path(__file__).resolve().parent.parent
PACKAGE_DIRS = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"]
# The floors, bottom up. A module may import its own package and the packages of lower floors,
# never a package of its own floor or above (models and protocol stand side by side, as do
# agents and world: neither of a pair imports the other).
FLOORS = {
    "hocbf_swarm.geometry": 0,
    "hocbf_swarm.spec": 1,
    "hocbf_swarm.models": 2, "hocbf_swarm.protocol": 2,
    "hocbf_swarm.agents": 3, "hocbf_swarm.world": 3,
    "hocbf_swarm": 4,  # the top: the API, the CLI, the launcher, the in-process transport, sweeps
}
GENERIC = {"agents", "world", "protocol", "models", "geometry", "spec", "scenarios", "swarm"}


def package_of(module: str) -> str:
    """The floor package a dotted module name belongs to."""
    parts = module.split(".")
    if parts[0] != "hocbf_swarm":
        return ""
    if len(parts) > 1 and f"hocbf_swarm.{parts[1]}" in FLOORS:
        return f"hocbf_swarm.{parts[1]}"
    if len(parts) > 1 and parts[1] == "scenarios":
        return "hocbf_swarm.scenarios"
    return "hocbf_swarm"


def modules() -> dict[str, Path]:
    """Every module of the package, by its dotted name."""
    out = {}
    for package, folder in PACKAGE_DIRS.items():
        for path in sorted((ROOT / folder).glob("*.py")):
            out[package if path.stem == "__init__" else f"{package}.{path.stem}"] = path
    return out


def imports(path: Path) -> list[tuple[int, str]]:
    """(line, module) of every import in a file, function-level and TYPE_CHECKING ones too."""
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.append((node.lineno, node.module))
            found += [(node.lineno, f"{node.module}.{a.name}") for a in node.names]
    return found


def test_no_floor_imports_a_floor_above_or_beside_it():
    upward = []
    for name, path in modules().items():
        mine = package_of(name)
        if mine not in FLOORS:
            continue
        for line, target in imports(path):
            other = package_of(target)
            if other in ("", mine, "hocbf_swarm.scenarios") or other not in FLOORS:
                continue
            if FLOORS[other] >= FLOORS[mine]:
                upward.append(f"{path.relative_to(ROOT)}:{line}: {mine} imports {target}")
    assert not upward, "imports that run up or sideways:\n" + "\n".join(upward)


def test_the_contract_test_would_catch_an_upward_import(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("from hocbf_swarm.agents.controller import Controller\n")
    assert package_of(imports(bad)[0][1]) == "hocbf_swarm.agents"
    assert FLOORS[package_of(imports(bad)[0][1])] > FLOORS["hocbf_swarm.spec"]


def test_nothing_imports_a_generic_top_level_name():
    """Everything goes through hocbf_swarm: a user's own `models/` must never be imported."""
    offenders = []
    files = list(modules().values()) + sorted((ROOT / "tests").glob("*.py"))
    for path in files:
        for line, target in imports(path):
            if target.split(".")[0] in GENERIC:
                offenders.append(f"{path.relative_to(ROOT)}:{line}: import {target}")
    assert not offenders, "\n".join(offenders)


def test_every_module_opens_with_a_docstring():
    missing = [name for name, path in modules().items()
               if not ast.get_docstring(ast.parse(path.read_text())) and path.read_text().strip()]
    assert not missing, missing


def test_every_module_has_a_direct_test():
    """Some test imports every module (or a name from it) by its own dotted name."""
    imported = set()
    for path in sorted((ROOT / "tests").glob("*.py")):
        for _, target in imports(path):
            imported.add(target)
            imported.add(target.rsplit(".", 1)[0])
    exempt = {"hocbf_swarm.__main__"}
    missing = [name for name, path in modules().items()
               if name not in imported and name not in exempt and not path.name == "__init__.py"]
    assert not missing, "modules no test imports directly: " + ", ".join(missing)


def test_ruff_finds_nothing():
    done = subprocess.run([sys.executable, "-m", "ruff", "check", "--no-cache", str(ROOT)], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stdout[-4000:]


def test_types_check_on_the_lower_floors(tmp_path):
    """mypy over geometry, spec and protocol (their imports followed silently): clean. The
    package maps its folders into one name (pyproject.toml), so mypy gets that layout as links."""
    tree = tmp_path / "tree" / "hocbf_swarm"
    tree.mkdir(parents=True)
    for package, folder in PACKAGE_DIRS.items():
        if package.count(".") == 1:  # a subpackage's folder comes with its package's
            (tree / package.split(".")[1]).symlink_to(ROOT / folder, target_is_directory=True)
    for path in (ROOT / "hocbf_swarm").glob("*.py"):
        (tree / path.name).symlink_to(path)
    done = subprocess.run([sys.executable, "-m", "mypy", "--ignore-missing-imports", "--follow-imports=silent",
                           "--no-incremental", "-p", "hocbf_swarm.geometry", "-p", "hocbf_swarm.spec",
                           "-p", "hocbf_swarm.protocol"], cwd=tmp_path / "tree", capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stdout[-4000:]
