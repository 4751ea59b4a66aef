"""From a tree (a TOML or JSON document, overrides applied) to a typed `Scenario`.

A field's type says how its value is read: `float` a finite number, `int` an integer (not a
bool), `tuple[X, ...]` an array of X, `Seconds` a duration with an optional unit, `Fraction`
a probability or a percentage, `Margin` metres or "auto", a dataclass a table (built the same
way, then its `check`). Unknown keys are refused with the known ones listed.
"""

from __future__ import annotations

import dataclasses
import math
import types
from dataclasses import fields
from typing import Any, Union, get_args, get_origin, get_type_hints

import numpy as np

from hocbf_swarm.geometry.formation import formation_slots
from hocbf_swarm.geometry.obstacles import obstacle_h, wall_h
from hocbf_swarm.spec.formation import Formation
from hocbf_swarm.spec.schema import Scenario, check_apart
from hocbf_swarm.spec.units import (
    DISTANCE_OR_AUTO,
    DURATION,
    DURATION_OR_AUTO,
    PROBABILITY,
    SPEED_OR_AUTO,
    ModelParams,
    fail,
    parse_fraction,
    parse_lease,
    parse_margin,
    parse_seconds,
    parse_speed_limit,
    unit_of,
)


def _coerce(tp: Any, value: Any, path: str, dim: int) -> Any:
    origin = get_origin(tp)
    if origin in (Union, types.UnionType):
        options = [a for a in get_args(tp) if a is not type(None)]
        return None if value is None else _coerce(options[0], value, path, dim)
    unit = unit_of(tp)
    if unit == DURATION:
        return parse_seconds(value, path)
    if unit == PROBABILITY:
        return parse_fraction(value, path)
    if unit == DISTANCE_OR_AUTO:
        return parse_margin(value, path)
    if unit == SPEED_OR_AUTO:
        return parse_speed_limit(value, path)
    if unit == DURATION_OR_AUTO:
        return parse_lease(value, path)
    if tp is ModelParams:
        if not isinstance(value, dict) or not all(isinstance(v, dict) for v in value.values()):
            fail(path, "must be a table of tables: [robots.model_params.<model>]", value)
        return ModelParams({k: dict(v) for k, v in value.items()})
    if tp is bool:
        if not isinstance(value, bool):
            fail(path, "must be true or false", value)
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            fail(path, "must be an integer", value)
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            fail(path, "must be a number", value)
        if not math.isfinite(value):
            fail(path, "must be finite", value)
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            fail(path, "must be a string", value)
        return value
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            fail(path, "must be an array", value)
        item_type = get_args(tp)[0]
        return tuple(_coerce(item_type, v, f"{path}.{i}", dim) for i, v in enumerate(value))
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return _build(tp, value, path + ".", dim)
    raise TypeError(f"unsupported scenario field type {tp!r} at {path}")  # a bug, not input


def _build(cls: type, data: Any, prefix: str, dim: int) -> Any:
    where = prefix.rstrip(".") or "scenario"
    if not isinstance(data, dict):
        fail(where, "must be a table", data)
    hints = get_type_hints(cls, include_extras=True)
    names = [f.name for f in fields(cls)]
    for key in data:
        if key not in names:
            fail(prefix + key, f"unknown key; known keys here: {', '.join(names)}", data[key])
    kwargs = {}
    for f in fields(cls):
        if f.name in data:
            kwargs[f.name] = _coerce(hints[f.name], data[f.name], prefix + f.name, dim)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            fail(prefix + f.name, "missing required key")
    obj = cls(**kwargs)
    obj.check(prefix, dim)
    return obj


def parse(data: dict[str, Any]) -> Scenario:
    """Check a scenario tree (as read from TOML or JSON) and build its `Scenario`: types,
    units, ranges, the rules between keys, and registered names. What needs an implementation
    (a model's parameters, a barrier's reach) is `hocbf_swarm.scenario.validate`'s."""
    dim = data.get("dim", 2)
    if isinstance(dim, bool) or dim not in (2, 3):
        fail("dim", "must be 2 or 3", dim)
    if isinstance(data.get("formation"), dict):
        data = _with_formation_slots(data, dim)
    scenario = _build(Scenario, data, "", dim)
    _check_clear(scenario, scenario.starts, "start")
    _check_clear(scenario, np.asarray(scenario.robots.goal, dtype=float), "goal")
    if scenario.robots.start_jitter > 0:
        check_apart(tuple(map(tuple, scenario.starts)), scenario.robots.d_safe, "robots.start_jitter",
                     f"start (jittered with seed={scenario.seed})")
    return scenario


def _with_formation_slots(data: dict[str, Any], dim: int) -> dict[str, Any]:
    """Fill robots.start / robots.goal from [formation] when the file leaves them out: the
    shape at the start centre, and the final shape (deformed and morphed) at the goal."""
    formation = _build(Formation, data["formation"], "formation.", dim)
    robots = dict(data.get("robots", {}))
    if "start" not in robots:
        robots["start"] = (np.asarray(formation.centre_start) + formation_slots(formation, 0.0, dim)).tolist()
    if "goal" not in robots:
        end = float(data.get("duration_s", 30.0))
        robots["goal"] = (np.asarray(formation.centre_goal) + formation_slots(formation, end, dim)).tolist()
    if len(robots["start"]) != formation.count:
        fail("formation.count", f"robots.start has {len(robots['start'])} robots", formation.count)
    return {**data, "robots": robots}


def _check_clear(s: Scenario, p: np.ndarray, key: str) -> None:
    """Starts must lie strictly inside the safe set, or no HOCBF can hold (Theorem 3.4), and
    goals too, or a robot is sent where it may not go. Positions outside the workspace are
    refused even without walls: the world's records and figures are drawn over it."""
    jitter = " (after robots.start_jitter)" if key == "start" and s.robots.start_jitter > 0 else ""
    lower, upper = np.asarray(s.workspace.lower), np.asarray(s.workspace.upper)
    for i in np.nonzero(np.any((p < lower) | (p > upper), axis=1))[0]:
        fail(f"robots.{key}.{i}", f"is outside the workspace {list(lower)} - {list(upper)}{jitter}",
              p[i].round(4).tolist())
    h_obs = obstacle_h(p, s.obstacles, s.robots.r_safe)
    for i, k in zip(*np.nonzero(h_obs <= 0)):
        fail(f"robots.{key}.{i}", f"is within r_safe={s.robots.r_safe} of obstacles.{k}{jitter}",
              p[i].round(4).tolist())
    if s.workspace.walls:
        h_wall = wall_h(p, lower, upper, s.robots.r_safe)
        for i, _ in zip(*np.nonzero(h_wall <= 0)):
            fail(f"robots.{key}.{i}", f"is within r_safe={s.robots.r_safe} of a workspace wall{jitter}",
                  p[i].round(4).tolist())
