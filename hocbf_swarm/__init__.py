"""hocbf-swarm: decentralized HOCBF multi-robot control, one OS process per robot, over Zenoh.

    import hocbf_swarm
    result = hocbf_swarm.run("swap_circle", {"network.delay": "100ms"})

The Python API (hocbf_swarm/api.py): `run`, `sweep`, `load_scenario`, `RunResult`; the
`swarm` command (hocbf_swarm/cli.py); a pytest plugin with a `swarm` fixture
(hocbf_swarm/pytest_plugin.py). Importing this package imports nothing else (but the standard
library's): each name is loaded when first used, so `import hocbf_swarm.spec` stays light. It
first fixes the numeric profile numpy will compute under, if numpy is not loaded yet
(hocbf_swarm/numerics.py: a trajectory's hash then holds across hosts).
"""

from __future__ import annotations

from typing import Any

from hocbf_swarm import numerics

numerics.apply()

__version__ = "0.1.0"
__all__ = ["RunResult", "SweepResult", "load_scenario", "run", "sweep"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        from hocbf_swarm import api

        return getattr(api, name)
    raise AttributeError(f"module 'hocbf_swarm' has no attribute {name!r}")
