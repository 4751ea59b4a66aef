"""hocbf-swarm: decentralized HOCBF multi-robot control, one OS process per robot, over Zenoh.

    import hocbf_swarm
    result = hocbf_swarm.run("swap_circle", {"network.delay": "100ms"})

The Python API (hocbf_swarm/api.py): `run`, `sweep`, `load_scenario`, `RunResult`; the
`swarm` command (hocbf_swarm/cli.py); a pytest plugin with a `swarm` fixture
(hocbf_swarm/pytest_plugin.py). Importing this package imports nothing else: each name is
loaded when first used, so `import hocbf_swarm.spec` stays light.
"""

from __future__ import annotations

from typing import Any

__version__ = "0.1.0"
__all__ = ["RunResult", "SweepResult", "load_scenario", "run", "sweep"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        from hocbf_swarm import api

        return getattr(api, name)
    raise AttributeError(f"module 'hocbf_swarm' has no attribute {name!r}")
