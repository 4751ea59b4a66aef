"""Barriers: the seam between a robot's state and knowledge and the rows of its QP.

The interface is agents/barriers/base.py; the built-ins are `hocbf` (the thesis),
`braking` (Wang, Ames and Egerstedt 2017) and `backup` (braking along the backup
trajectory). Every barrier, built-in or a user's, is found through the registry
(spec/registry.py, entry points in the group hocbf_swarm.barriers).
"""

from __future__ import annotations

from hocbf_swarm.agents.barriers.base import Barrier
from hocbf_swarm.spec import registry


def barrier_class(name: str) -> type:
    """The class registered as barrier `name`."""
    try:
        return registry.load("barrier", name)
    except registry.RegistryError as exc:
        raise ValueError(str(exc)) from None


def make_barrier(name: str) -> Barrier:
    """A barrier object by its registered name."""
    return barrier_class(name)()


__all__ = ["Barrier", "barrier_class", "make_barrier"]
