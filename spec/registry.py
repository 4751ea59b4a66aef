"""Registries: the names a scenario may give for a barrier, an estimator or a robot model.

Every implementation is found through a Python entry point, the package's own as much as a
user's: pyproject.toml registers the built-ins under the same groups a user's package uses,

    [project.entry-points."hocbf_swarm.barriers"]
    my_barrier = "my_package.barrier:MyBarrier"

so a name works in every process of a run (each robot process reads the installed entry
points), with nothing to import by hand. `register` adds one in this process only (an
in-process run, a quick experiment in a notebook); a run over processes needs the entry point.

The scenario spec checks names against `names(kind)` without importing anything; the floor
that uses an implementation calls `load(kind, name)`, which imports it then. A name two
installed packages both claim is refused when it is used, with both named.
"""

from __future__ import annotations

import functools
from importlib import metadata
from typing import Any

GROUPS = {
    "barrier": "hocbf_swarm.barriers",
    "estimator": "hocbf_swarm.estimators",
    "model": "hocbf_swarm.models",
}
_REGISTERED: dict[str, dict[str, Any]] = {kind: {} for kind in GROUPS}


class RegistryError(LookupError):
    """An unknown, ambiguous or broken name; the message lists what is known."""


def _group(kind: str) -> str:
    try:
        return GROUPS[kind]
    except KeyError:
        raise ValueError(f"kind must be one of {sorted(GROUPS)}. Got: {kind!r}") from None


@functools.cache
def _entry_points(group: str) -> dict[str, tuple[metadata.EntryPoint, ...]]:
    """The installed entry points of `group` by name (one scan of the installed metadata
    per process; a name may come from several distributions)."""
    found: dict[str, list[metadata.EntryPoint]] = {}
    for ep in metadata.entry_points(group=group):
        same = found.setdefault(ep.name, [])
        if all(other.value != ep.value for other in same):  # one package seen twice on sys.path
            same.append(ep)
    return {name: tuple(eps) for name, eps in found.items()}


def names(kind: str) -> list[str]:
    """Every name of `kind` this process can use, sorted."""
    return sorted(set(_entry_points(_group(kind))) | set(_REGISTERED[kind]))


def load(kind: str, name: str) -> Any:
    """The implementation registered as `name` (a class, usually), imported now."""
    group = _group(kind)
    if name in _REGISTERED[kind]:
        return _REGISTERED[kind][name]
    eps = _entry_points(group).get(name)
    if not eps:
        raise RegistryError(f"unknown {kind} {name!r}; known: {names(kind)} (a package adds one with an "
                            f"entry point in the group {group!r})")
    if len(eps) > 1:
        raise RegistryError(f"{kind} {name!r} is registered twice, by {[ep.value for ep in eps]}: "
                            "uninstall one of the packages")
    try:
        return eps[0].load()
    except Exception as exc:  # a broken plugin: say which, and why
        raise RegistryError(f"{kind} {name!r} ({eps[0].value}) failed to load: {type(exc).__name__}: {exc}") from exc


def register(kind: str, name: str, implementation: Any) -> None:
    """Make `implementation` known as `name` in this process (not in the processes of a run
    over Zenoh: those find entry points only)."""
    _group(kind)
    if not name or not name.replace("_", "").isalnum():
        raise ValueError(f"a registered name is letters, digits and _. Got: {name!r}")
    _REGISTERED[kind][name] = implementation


def unregister(kind: str, name: str) -> None:
    """Forget a name `register` added (tests)."""
    _group(kind)
    _REGISTERED[kind].pop(name, None)
