"""A JSON Schema of scenario files, from the spec's dataclasses (`swarm schema`).

For editors (TOML and JSON language servers take a JSON Schema): the keys of every table, their
types, defaults and the comments the spec writes beside them, so a misspelt key or a wrong type
shows where it is typed. The spec itself stays the judge: the schema says less than `parse`
(rules between keys, registered names) and never more.
"""

from __future__ import annotations

import dataclasses
import inspect
import io
import tokenize
import types
from typing import Any, Union, get_args, get_origin, get_type_hints

from hocbf_swarm.spec import units
from hocbf_swarm.spec.schema import Scenario
from hocbf_swarm.spec.units import ModelParams, unit_of

DURATION = {"anyOf": [{"type": "number", "minimum": 0},
                      {"type": "string", "pattern": r"^\s*[0-9.eE+-]+\s*(us|ms|s|min)\s*$"}]}
PROBABILITY = {"anyOf": [{"type": "number", "minimum": 0, "maximum": 1},
                         {"type": "string", "pattern": r"^\s*[0-9.]+\s*%\s*$"}]}
MARGIN = {"anyOf": [{"type": "number", "minimum": 0}, {"const": "auto"}]}
LEASE = {"anyOf": [*DURATION["anyOf"], {"const": "auto"}]}
SPEED_LIMIT = {"anyOf": [{"type": "number", "exclusiveMinimum": 0}, {"enum": ["auto", "off"]}]}


def field_comments(cls: type) -> dict[str, str]:
    """The comments the source writes beside each field of dataclass `cls` (on its line, and
    on the comment lines right above it)."""
    try:
        source = inspect.getsource(cls)
    except (OSError, TypeError):
        return {}
    names = {f.name for f in dataclasses.fields(cls)}
    out: dict[str, str] = {}
    above: list[str] = []
    line_tokens: list[tokenize.TokenInfo] = []
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT and not any(t.type == tokenize.NAME for t in line_tokens):
            above.append(tok.string.lstrip("# ").strip())
            continue
        line_tokens.append(tok)
        if tok.type in (tokenize.NEWLINE, tokenize.NL):
            words = [t for t in line_tokens if t.type not in (tokenize.INDENT, tokenize.DEDENT)]
            if len(words) > 2 and words[0].type == tokenize.NAME and words[1].string == ":" \
                    and words[0].string in names:
                trailing = [t.string.lstrip("# ").strip() for t in line_tokens if t.type == tokenize.COMMENT]
                out[words[0].string] = " ".join(above + trailing)
            if any(t.type == tokenize.NAME for t in line_tokens) or tok.type == tokenize.NEWLINE:
                above = []
            line_tokens = []
    return out


def _type_schema(tp: Any, defs: dict[str, Any]) -> dict[str, Any]:
    origin = get_origin(tp)
    if origin in (Union, types.UnionType):
        options = [a for a in get_args(tp) if a is not type(None)]
        return _type_schema(options[0], defs)
    unit = unit_of(tp)
    if unit == units.DURATION:
        return dict(DURATION)
    if unit == units.PROBABILITY:
        return dict(PROBABILITY)
    if unit == units.DISTANCE_OR_AUTO:
        return dict(MARGIN)
    if unit == units.SPEED_OR_AUTO:
        return dict(SPEED_LIMIT)
    if unit == units.DURATION_OR_AUTO:
        return dict(LEASE)
    if tp is ModelParams:
        return {"type": "object", "additionalProperties": {"type": "object"}}
    if tp is bool:
        return {"type": "boolean"}
    if tp is int:
        return {"type": "integer"}
    if tp is float:
        return {"type": "number"}
    if tp is str:
        return {"type": "string"}
    if origin is tuple:
        return {"type": "array", "items": _type_schema(get_args(tp)[0], defs)}
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        name = tp.__name__
        if name not in defs:
            defs[name] = {}  # placeholder: recursion
            defs[name] = table_schema(tp, defs)
        return {"$ref": f"#/$defs/{name}"}
    raise TypeError(f"no JSON Schema for {tp!r}")  # a bug: a new field type the spec reads


def table_schema(cls: type, defs: dict[str, Any]) -> dict[str, Any]:
    """The schema of one table (dataclass) of the spec."""
    hints = get_type_hints(cls, include_extras=True)
    comments = field_comments(cls)
    props: dict[str, Any] = {}
    required = []
    for f in dataclasses.fields(cls):
        prop = _type_schema(hints[f.name], defs)
        if comments.get(f.name):
            prop["description"] = comments[f.name]
        if f.default is not dataclasses.MISSING and isinstance(f.default, (int, float, str, bool)):
            prop["default"] = f.default
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            required.append(f.name)
        props[f.name] = prop
    out: dict[str, Any] = {"type": "object", "properties": props, "additionalProperties": False}
    if cls.__doc__ and not cls.__doc__.startswith(cls.__name__ + "("):
        out["description"] = " ".join(cls.__doc__.split())
    if required:
        out["required"] = required
    return out


def scenario_schema() -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of a scenario file."""
    defs: dict[str, Any] = {}
    root = table_schema(Scenario, defs)
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": "hocbf-swarm scenario",
            **root, "$defs": defs}

