"""Scenario files and `--set` overrides, before any checking: trees of plain values.

`--set KEY=VALUE` overrides any key by its dotted path (`robots.d_safe=0.4`,
`obstacles.0.upper=[5, 7]`; numeric parts index arrays); VALUE is read as a TOML value, or as
a string if it is not one.
"""

from __future__ import annotations

import copy
import json
import sys
from importlib import resources
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from hocbf_swarm.spec.units import ScenarioError

DEFAULT_SCENARIO = "case_study"


def read_file(path: str | Path) -> dict[str, Any]:
    """Read a scenario tree from TOML (or JSON, as written into run directories)."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read scenario file ({exc.strerror})") from None
    try:
        return json.loads(text) if path.suffix == ".json" else tomllib.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as exc:
        raise ScenarioError(f"{path}: not valid {path.suffix.lstrip('.').upper() or 'TOML'}: {exc}") from None


def builtin_path(name: str) -> Path:
    return Path(str(resources.files("hocbf_swarm.scenarios").joinpath(f"{name}.toml")))


def apply_overrides(data: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Apply `KEY=VALUE` overrides by dotted path; numeric parts index arrays."""
    data = copy.deepcopy(data)
    for item in overrides:
        if "=" not in item:
            raise ScenarioError(f"--set {item!r}: expected KEY=VALUE")
        key, raw = item.split("=", 1)
        key = key.strip()
        parts = key.split(".")
        if not key or not all(parts):
            raise ScenarioError(f"--set {item!r}: bad key {key!r}")
        value = _parse_value(raw.strip())
        node: Any = data
        for depth, part in enumerate(parts[:-1]):
            node = _child(node, part, ".".join(parts[: depth + 1]), create=True)
        last = parts[-1]
        if isinstance(node, list):
            index = _index(node, last, key)
            node[index] = value
        elif isinstance(node, dict):
            node[last] = value
        else:
            raise ScenarioError(f"--set {key}: {'.'.join(parts[:-1])} is not a table")
    return data


def _child(node: Any, part: str, path: str, create: bool) -> Any:
    if isinstance(node, list):
        return node[_index(node, part, path)]
    if not isinstance(node, dict):
        raise ScenarioError(f"--set {path}: parent is not a table")
    if part not in node and create:
        node[part] = {}
    return node[part]


def _index(node: list, part: str, path: str) -> int:
    if not part.isdigit() or int(part) >= len(node):
        raise ScenarioError(f"--set {path}: index {part!r} out of range (the array has {len(node)} items)")
    return int(part)


def _parse_value(raw: str) -> Any:
    try:
        return tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        return raw


def load_tree(source: str | Path | None = None, overrides: list[str] | None = None) -> dict[str, Any]:
    """Read a scenario file (or the built-in default when `source` is None) and apply the
    overrides; the tree is checked by `parse`. A bare name such as `crossing` finds a built-in
    scenario (`stress/swap8` one of the stress suite's)."""
    if source is None:
        path = builtin_path(DEFAULT_SCENARIO)
    else:
        path = Path(source)
        if not path.exists() and builtin_path(str(source)).exists():
            path = builtin_path(str(source))
    data = read_file(path)
    return apply_overrides(data, overrides or [])
