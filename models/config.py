"""A scenario's robot models: `robots.model`, `robots.models`, `robots.model_params`.

    [robots]
    model = "unicycle"                 # every robot's model (default "double_integrator")
    models = ["omni", "unicycle", ...] # or one per robot (overrides `model`)
    [robots.model_params.unicycle]     # parameters per model name (the model's `params`)
    v_max = 0.5

A model class says how a scenario builds it (`from_scenario(s, params)`: the double
integrator takes robots.u_max, dim and control.polygon_sides and no model_params), which
parameters it takes (`params`) and in which dimensions it exists (`dims`). Names come from
the registry (spec/registry.py), so a user's model is checked the same way as a built-in one.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from hocbf_swarm.models.base import RobotModel, model_class
from hocbf_swarm.spec import Scenario, registry
from hocbf_swarm.spec.units import fail


def known_models() -> list[str]:
    return registry.names("model")


def check(s: Scenario) -> None:
    """Validate the model keys of a scenario against the models themselves (names were
    checked by the spec): parameters, their values, the dimension."""
    used = sorted(set(s.model_names))
    for name, params in s.robots.model_params.items():
        where = f"robots.model_params.{name}"
        if name not in known_models():
            fail(where, f"names no model; known: {known_models()}", params)
        allowed = tuple(model_class(name).params)
        if not allowed:
            fail(where, f"{name} takes no model_params: {model_class(name).takes}", params)
        for key, value in params.items():
            if key not in allowed:
                fail(f"{where}.{key}", f"unknown parameter; known: {', '.join(allowed)}", value)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                    or value <= 0:
                fail(f"{where}.{key}", "must be a number > 0", value)
            if key == "substeps" and (not float(value).is_integer() or value > 1000):
                fail(f"{where}.{key}", "must be an integer in [1, 1000]", value)
    for name in used:
        dims = tuple(model_class(name).dims)
        if s.dim not in dims:
            key = "robots.models" if s.robots.models else "robots.model"
            kind = "planar robots" if dims == (2,) else f"robots in {' or '.join(f'{d}-D' for d in dims)}"
            fail(key, f"{name} robots are {kind}: dim must be {' or '.join(map(str, dims))}", s.dim)


def robot_models(s: Scenario) -> list[RobotModel]:
    """Robot i's model object, for every i (models of one name and parameters are one object),
    built once per scenario object."""
    cache = s.__dict__.setdefault("_derived", {})
    if "robot_models" not in cache:
        built: dict[str, RobotModel] = {}
        out = []
        for name in s.model_names:
            if name not in built:
                cls = model_class(name)
                built[name] = cls.from_scenario(s, dict(s.robots.model_params.get(name, {})))
            out.append(built[name])
        cache["robot_models"] = out
    return cache["robot_models"]


def model_parameters(model: RobotModel) -> dict[str, Any]:
    """What defines a model object, for the summary: its `params`, or all its fields."""
    names = tuple(model.params) or tuple(f.name for f in dataclasses.fields(model))
    return {k: getattr(model, k) for k in names}
