"""Loading a scenario: the typed spec (hocbf_swarm/spec/), then what only the implementations
can say about it.

    from hocbf_swarm.scenario import load
    s = load("case_study", ["robots.d_safe=0.5"])   # a file, a run's scenario.json, or a built-in name

`hocbf_swarm.spec.parse` checks everything a scenario file decides alone (types, units,
ranges, the rules between keys, registered names); `validate` then asks the robot models
(their parameters and dimensions), the barrier (which robots and obstacles it serves), and the
physics of the run (the grid of scoped shares; the sensing-radius rule, a warning). Every
refusal is a `ScenarioError` naming the key and the value.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

from hocbf_swarm.agents.barriers import barrier_class
from hocbf_swarm.models import config as model_config
from hocbf_swarm.models.config import robot_models
from hocbf_swarm.models.rules import sensing_radius_needed, share_grid
from hocbf_swarm.spec import *  # noqa: F403  (the spec's vocabulary, in the loader's namespace too)
from hocbf_swarm.spec import Scenario, ScenarioWarning, load_tree, parse
from hocbf_swarm.spec import __all__ as _spec_names
from hocbf_swarm.spec.units import fail

__all__ = [*_spec_names, "from_dict", "load", "sensing_radius_needed", "validate"]


def validate(s: Scenario) -> Scenario:
    """The checks that need the implementations (module docstring); returns `s`."""
    barrier = barrier_class(s.control.barrier)()
    kinds = barrier.obstacle_kinds
    for k, o in enumerate(s.obstacles):
        if kinds is not None and o.kind not in kinds:
            fail(f"obstacles.{k}.kind", f"the {barrier.name} barrier knows the kinds {', '.join(kinds)}; "
                 f"a {o.kind} needs control.barrier = \"hocbf\"", o.kind)
    model_config.check(s)
    models = robot_models(s)
    for name, model in {m.name: m for m in models}.items():
        why = barrier.serves(model)
        if why is not None:
            fail("control.barrier", f"robots of model {name}: {why}", s.control.barrier)
    if s.formation is not None and s.formation.topology != "distributed":
        others = sorted({m.name for m in models if not m.inputs_are_output_accel})
        if others:
            fail("formation.topology", f"leader-follower, hierarchical and switched formations track a reference's "
                 f"acceleration (u = p''): built for double integrators so far, not for {others}",
                 s.formation.topology)
    share_grid(s)  # its own checks, naming the key
    _warn_if_blind(s)
    return s


def _warn_if_blind(s: Scenario) -> None:
    if not s.control.inter_robot:
        return
    needed, closing = sensing_radius_needed(s)
    if s.robots.sensing_radius < needed:
        warnings.warn(
            f"robots.sensing_radius={s.robots.sensing_radius} m is below the {needed:.2f} m that two robots "
            f"closing head-on at their nominal peak speeds ({closing:.2f} m/s) need to brake in time; a "
            "neighbour first seen nearer may be unavoidable (the rule: docs/crowds.md)",
            ScenarioWarning, stacklevel=3)


def from_dict(data: dict[str, Any]) -> Scenario:
    """Parse and validate a scenario tree (as read from TOML or JSON)."""
    return validate(parse(data))


def load(source: str | Path | None = None, overrides: list[str] | None = None) -> Scenario:
    """Load a scenario file (or the built-in default when `source` is None), apply
    overrides, parse and validate. A bare name such as `crossing` finds a built-in scenario."""
    return from_dict(load_tree(source, overrides))
