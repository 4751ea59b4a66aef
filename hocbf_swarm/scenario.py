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

from hocbf_swarm.models import config as model_config
from hocbf_swarm.models.rules import sensing_radius_needed, share_grid
from hocbf_swarm.spec import *  # noqa: F403  (the spec's vocabulary, in the loader's namespace too)
from hocbf_swarm.spec import Scenario, ScenarioWarning, load_tree, parse
from hocbf_swarm.spec import __all__ as _spec_names
from hocbf_swarm.spec.units import fail

__all__ = [*_spec_names, "from_dict", "load", "sensing_radius_needed", "validate"]


def validate(s: Scenario) -> Scenario:
    """The checks that need the implementations (module docstring); returns `s`."""
    if s.control.barrier != "hocbf":  # braking, backup: closed forms for boxes and circles
        for k, o in enumerate(s.obstacles):
            if o.kind not in ("box", "circle"):
                fail(f"obstacles.{k}.kind", f"the {s.control.barrier} barrier knows boxes and circles; "
                     f"a {o.kind} needs control.barrier = \"hocbf\"", o.kind)
    model_config.check(s)
    planar = sorted({n for n in s.model_names if n != "double_integrator"})
    if planar and s.control.barrier != "hocbf":
        fail("control.barrier", f"robots of models {planar} use the HOCBF barrier "
             "(agents/model_rows.py); braking and backup are double-integrator barriers", s.control.barrier)
    if s.formation is not None and s.formation.topology != "distributed" and planar:
        fail("formation.topology", "leader-follower, hierarchical and switched formations are built for "
             "double integrators so far", s.formation.topology)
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
            "neighbour first seen nearer may be unavoidable (the rule: README, 'Safety in crowds')",
            ScenarioWarning, stacklevel=3)


def from_dict(data: dict[str, Any]) -> Scenario:
    """Parse and validate a scenario tree (as read from TOML or JSON)."""
    return validate(parse(data))


def load(source: str | Path | None = None, overrides: list[str] | None = None) -> Scenario:
    """Load a scenario file (or the built-in default when `source` is None), apply
    overrides, parse and validate. A bare name such as `crossing` finds a built-in scenario."""
    return from_dict(load_tree(source, overrides))
