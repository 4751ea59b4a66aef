"""The typed scenario spec: the vocabulary every other floor speaks.

    from hocbf_swarm.spec import Scenario, parse, load_tree
    s = parse(load_tree("case_study", ["robots.d_safe=0.5"]))

`Scenario` and its parts are frozen dataclasses (spec/schema.py, formation.py, network.py);
`parse` checks a tree against them (spec/build.py) and `load_tree` reads a file and applies
`--set` overrides (spec/files.py); `registry` holds the names of barriers, estimators and
models. Everything here imports only the geometry below it. The complete loader, which also
asks the implementations (a model's parameters, a barrier's reach), is
`hocbf_swarm.scenario.load`.
"""

from hocbf_swarm.spec.build import parse
from hocbf_swarm.spec.files import DEFAULT_SCENARIO, apply_overrides, builtin_path, load_tree, read_file
from hocbf_swarm.spec.formation import (
    DeformationConfig,
    Formation,
    MorphConfig,
    ShapeConfig,
    TopologySwitch,
)
from hocbf_swarm.spec.network import LinkConfig, Network, PartitionConfig
from hocbf_swarm.spec.schema import (
    Control,
    FaultsConfig,
    LaunchConfig,
    Obstacle,
    ProcessFault,
    Robots,
    Scenario,
    SecurityConfig,
    TimeConfig,
    Workspace,
    WorldConfig,
)
from hocbf_swarm.spec.units import ScenarioError, ScenarioWarning

__all__ = [
    "Control", "DEFAULT_SCENARIO", "DeformationConfig", "FaultsConfig", "Formation", "LaunchConfig", "LinkConfig",
    "MorphConfig", "Network", "Obstacle", "PartitionConfig", "ProcessFault", "Robots", "Scenario", "ScenarioError",
    "ScenarioWarning", "SecurityConfig", "ShapeConfig", "TimeConfig", "TopologySwitch", "WorldConfig", "Workspace",
    "apply_overrides", "builtin_path", "load_tree", "parse", "read_file",
]
