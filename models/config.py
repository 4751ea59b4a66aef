"""A scenario's robot models: `robots.model`, `robots.models`, `robots.model_params`.

    [robots]
    model = "unicycle"                 # every robot's model (default "double_integrator")
    models = ["omni", "unicycle", ...] # or one per robot (overrides `model`)
    [robots.model_params.unicycle]     # parameters per model name (its dataclass fields)
    v_max = 0.5

The double integrator takes no model_params: its bound is robots.u_max, its dimension the
scenario's `dim`, its polygon control.polygon_sides, as before models existed. The other
models are planar (dim = 2) and use the HOCBF barrier of agents/model_rows.py.

Errors are `ModelConfigError(path, message, value)`; hocbf_swarm/scenario.py turns them into the
scenario's usual "key: message (got value)".
"""

from __future__ import annotations

import math
from typing import Any

from hocbf_swarm.models.base import MODELS, RobotModel, model_fields, model_named

DOUBLE_INTEGRATOR = "double_integrator"


class ModelConfigError(ValueError):
    def __init__(self, path: str, message: str, value: Any) -> None:
        super().__init__(path, message, value)
        self.path, self.message, self.value = path, message, value


def known_models() -> list[str]:
    model_named(DOUBLE_INTEGRATOR)  # imports the model modules, so that all are registered
    return sorted(MODELS)


def model_names(robots, n: int) -> list[str]:
    return list(robots.models) if robots.models else [robots.model] * n


def check(robots, n: int, dim: int, barrier: str) -> None:
    """Validate the model keys of a `Robots` table of n robots."""
    known = known_models()
    if robots.model not in known:
        raise ModelConfigError("robots.model", f"must be one of {known}", robots.model)
    if robots.models and len(robots.models) != n:
        raise ModelConfigError("robots.models", f"needs one model per robot ({n})", list(robots.models))
    for i, name in enumerate(robots.models):
        if name not in known:
            raise ModelConfigError(f"robots.models.{i}", f"must be one of {known}", name)
    names = model_names(robots, n)
    for name, params in robots.model_params.items():
        where = f"robots.model_params.{name}"
        if name not in known:
            raise ModelConfigError(where, f"names no model; known: {known}", params)
        if name == DOUBLE_INTEGRATOR:
            raise ModelConfigError(where, "the double integrator takes robots.u_max, dim and control.polygon_sides",
                                   params)
        if not isinstance(params, dict):
            raise ModelConfigError(where, "must be a table of parameters", params)
        allowed = model_fields(name)
        for key, value in params.items():
            if key not in allowed:
                raise ModelConfigError(f"{where}.{key}", f"unknown parameter; known: {', '.join(allowed)}", value)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                    or value <= 0:
                raise ModelConfigError(f"{where}.{key}", "must be a number > 0", value)
            if key == "substeps" and (not float(value).is_integer() or value > 1000):
                raise ModelConfigError(f"{where}.{key}", "must be an integer in [1, 1000]", value)
    planar = sorted({n for n in names if n != DOUBLE_INTEGRATOR})
    if planar and dim != 2:
        key = "robots.models" if robots.models else "robots.model"
        raise ModelConfigError(key, f"{planar} are planar robots: dim must be 2", dim)
    if planar and barrier != "hocbf":
        raise ModelConfigError("control.barrier", f"robots of models {planar} use the HOCBF barrier "
                               "(agents/model_rows.py); braking and backup are double-integrator barriers",
                               barrier)


def build(robots, n: int, dim: int, polygon_sides: int) -> list[RobotModel]:
    """Robot i's model object, for every i (models of one name and parameters are one object)."""
    cache: dict[str, RobotModel] = {}
    out = []
    for name in model_names(robots, n):
        if name not in cache:
            if name == DOUBLE_INTEGRATOR:
                cache[name] = model_named(name, u_max=robots.u_max, dim=dim, polygon_sides=polygon_sides)
            else:
                params = {k: (int(v) if k == "substeps" else float(v))
                          for k, v in robots.model_params.get(name, {}).items()}
                cache[name] = model_named(name, **params)
        out.append(cache[name])
    return out
