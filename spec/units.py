"""The scenario's vocabulary of values: units, and the one way an invalid value is refused.

Units: metres, seconds, m/s, m/s^2, Hz, radians, as the key names say (`delay_s`, `u_max`
in m/s^2, `rate_hz`). A duration key typed `Seconds` also takes a string with a unit
("50ms", "0.2s", "1500us"); a probability typed `Fraction` also takes a percentage ("20%");
a `Margin` is a distance in metres or "auto"; a `SpeedLimit` is a speed in m/s, "auto" or "off";
a `Lease` is a duration or "auto".

Every refusal is a `ScenarioError` whose message names the dotted key and shows the value:
`robots.d_safe: must be > 0 (got -0.4)`.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from typing import Annotated, Any, get_args, get_origin

Vector = tuple[float, ...]
Points = tuple[Vector, ...]
IdGroups = tuple[tuple[int, ...], ...]


class ScenarioError(ValueError):
    """A scenario file or override is invalid; the message names the key and the value."""


class ScenarioWarning(UserWarning):
    """A scenario that runs but may not do what it seems to promise."""


def fail(path: str, message: str, value: Any = dataclasses.MISSING) -> typing.NoReturn:
    """Refuse the value at dotted key `path`: `path: message (got value)`."""
    got = "" if value is dataclasses.MISSING else f" (got {value!r})"
    raise ScenarioError(f"{path}: {message}{got}")


DURATION = "duration"  # the markers the builder reads off an annotated field (spec/build.py)
PROBABILITY = "probability"
DISTANCE_OR_AUTO = "distance or auto"
SPEED_OR_AUTO = "speed, auto or off"
DURATION_OR_AUTO = "duration or auto"

# A duration: a number of seconds, or a string with a unit: "50ms", "0.2s", "1500us".
Seconds = Annotated[float, DURATION]
# A probability in [0, 1]: a number, or a percentage string: "20%".
Fraction = Annotated[float, PROBABILITY]
# A safety margin in metres (a number >= 0), or "auto": derived from the bounds (agents/margins.py).
Margin = Annotated["float | str", DISTANCE_OR_AUTO]
# A speed limit in m/s (a number > 0), "auto" (derived from the sensing radius: models/rules.py), or "off".
SpeedLimit = Annotated["float | str", SPEED_OR_AUTO]
# A command lease: a duration (as `Seconds`), or "auto": two control periods (spec/schema.py).
Lease = Annotated["float | str", DURATION_OR_AUTO]


class ModelParams(dict):
    """robots.model_params: a table of parameter tables by model name (models/config.py)."""


def unit_of(tp: Any) -> str | None:
    """The unit marker of an annotated field type (DURATION, ...), or None."""
    if get_origin(tp) is Annotated:
        return next((m for m in get_args(tp)[1:] if isinstance(m, str)), None)
    return None


def parse_margin(value: Any, path: str) -> float | str:
    if value == "auto":
        return "auto"
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
        fail(path, 'must be a distance >= 0 in metres, or "auto"', value)
    return float(value)


def parse_speed_limit(value: Any, path: str) -> float | str:
    if value in ("auto", "off"):
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        fail(path, 'must be a speed > 0 in m/s, "auto" or "off"', value)
    return float(value)


def parse_lease(value: Any, path: str) -> float | str:
    return "auto" if value == "auto" else parse_seconds(value, path)


_TIME_UNITS = {"us": 1e-6, "ms": 1e-3, "s": 1.0, "min": 60.0}


def parse_seconds(value: Any, path: str) -> float:
    if isinstance(value, str):
        text = value.strip().lower()
        for unit in sorted(_TIME_UNITS, key=len, reverse=True):
            if text.endswith(unit):
                try:
                    number = float(text[: -len(unit)])
                except ValueError:
                    break
                return _finite_nonnegative(number * _TIME_UNITS[unit], path, value)
        fail(path, "must be a duration such as 50ms, 0.2s or 0.05", value)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        fail(path, "must be a duration such as 50ms, 0.2s or 0.05", value)
    return _finite_nonnegative(float(value), path, value)


def parse_fraction(value: Any, path: str) -> float:
    original = value
    if isinstance(value, str) and value.strip().endswith("%"):
        try:
            value = float(value.strip()[:-1]) / 100.0
        except ValueError:
            fail(path, "must be a probability such as 0.2 or 20%", original)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= value <= 1.0:
        fail(path, "must be a probability in [0, 1], such as 0.2 or 20%", original)
    return float(value)


def _finite_nonnegative(x: float, path: str, original: Any) -> float:
    if not math.isfinite(x) or x < 0:
        fail(path, "must be a finite duration >= 0", original)
    return x


def check_len(vector: Vector | None, dim: int, path: str) -> None:
    if vector is None or len(vector) != dim:
        fail(path, f"must have {dim} components (dim = {dim})", None if vector is None else list(vector))


def check_positive(value: float | None, path: str) -> None:
    if value is None or not value > 0:
        fail(path, "must be > 0", value)
