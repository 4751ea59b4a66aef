"""The [network] table: faults injected on receipt (protocol/faults.py), per link or for all,
partitions, and how robots learn of their neighbours (shared or sensed, scoped to cells)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from hocbf_swarm.spec.units import Fraction, IdGroups, Margin, Seconds, fail

_CHANNELS = ("share", "sense", "act")


def _check_channels(channels: tuple[str, ...], path: str) -> None:
    for c in channels:
        if c not in _CHANNELS:
            fail(path, f"channels must be among {list(_CHANNELS)}", list(channels))


def _check_fault_choices(obj: Any, path: str) -> None:
    if getattr(obj, "jitter_distribution", None) not in (None, "uniform", "normal", "pareto"):
        fail(path + "jitter_distribution", "must be uniform, normal or pareto", obj.jitter_distribution)
    if getattr(obj, "loss_model", None) not in (None, "bernoulli", "gilbert_elliott"):
        fail(path + "loss_model", "must be bernoulli or gilbert_elliott", obj.loss_model)


@dataclass(frozen=True)
class PartitionConfig:
    start_s: Seconds  # the links are cut from start_s ...
    end_s: Seconds  # ... until end_s (world time)
    groups: IdGroups  # robot ids; links between different groups are cut (-1 is the world)
    channels: tuple[str, ...] = ("share",)

    def check(self, path: str, dim: int) -> None:
        if self.end_s <= self.start_s:
            fail(path + "end_s", f"must exceed start_s={self.start_s}", self.end_s)
        if len(self.groups) < 2:
            fail(path + "groups", "needs at least two groups", [list(g) for g in self.groups])
        _check_channels(self.channels, path + "channels")


@dataclass(frozen=True)
class LinkConfig:
    """Faults for one directed link (or all links from `src`, or to `dst`); unset keys
    take the [network] values."""

    src: int | None = None  # sender id (-1 = the world); unset = any
    dst: int | None = None  # receiver id (-1 = the world); unset = any
    channels: tuple[str, ...] | None = None
    delay: Seconds | None = None
    jitter: Seconds | None = None
    jitter_distribution: str | None = None
    loss: Fraction | None = None
    loss_model: str | None = None
    ge_p: Fraction | None = None
    ge_r: Fraction | None = None
    ge_1_h: Fraction | None = None
    ge_1_k: Fraction | None = None
    duplicate: Fraction | None = None
    reorder: Fraction | None = None
    corrupt: Fraction | None = None

    def check(self, path: str, dim: int) -> None:
        if self.channels is not None:
            _check_channels(self.channels, path + "channels")
        _check_fault_choices(self, path)


@dataclass(frozen=True)
class Network:
    """Faults injected on receipt (protocol/faults.py), and how robots know neighbours."""

    delay: Seconds = 0.0  # constant one-way delay
    jitter: Seconds = 0.0  # jitter amplitude (uniform: +-jitter; normal: sigma; pareto: mean)
    jitter_distribution: str = "uniform"  # uniform | normal | pareto
    loss: Fraction = 0.0  # Bernoulli loss probability
    loss_model: str = "bernoulli"  # bernoulli | gilbert_elliott (netem gemodel p r 1-h 1-k)
    ge_p: Fraction = 0.0  # P(good -> bad)
    ge_r: Fraction = 1.0  # P(bad -> good)
    ge_1_h: Fraction = 1.0  # loss probability in the bad state
    ge_1_k: Fraction = 0.0  # loss probability in the good state
    duplicate: Fraction = 0.0
    reorder: Fraction = 0.0  # probability a message skips its delay
    corrupt: Fraction = 0.0  # probability one byte is flipped
    channels: tuple[str, ...] = ("share",)  # where the faults above apply: share, sense, act
    neighbour_states: str = "shared"  # "shared": from peer messages; "sensed": fresh, from the world
    neighbour_timeout: Seconds = 0.5  # a neighbour silent longer is treated by its reachable set
    partitions: tuple[PartitionConfig, ...] = ()
    links: tuple[LinkConfig, ...] = ()
    # Who hears a share (geometry/cells.py): "all" robots, or only those whose grid cells of
    # side share_cell_m lie near the sender's ("cells": deliveries grow with the neighbourhood,
    # not with the swarm); "auto" derives the side from R, the speeds and the delays.
    share_scope: str = "all"
    share_cell_m: Margin = "auto"
    # realtime: Zenoh `express` for sense, act and share (each message written at once, its
    # own system call and router wake-up); false lets Zenoh batch them (less CPU under load:
    # 30 robots, command age p99 109 -> 43 ms, docs/scale.md)
    express: bool = True

    def check(self, path: str, dim: int) -> None:
        _check_channels(self.channels, path + "channels")
        _check_fault_choices(self, path)
        if self.neighbour_states not in ("shared", "sensed"):
            fail(path + "neighbour_states", "must be 'shared' or 'sensed'", self.neighbour_states)
        if self.neighbour_timeout <= 0:
            fail(path + "neighbour_timeout", "must be > 0", self.neighbour_timeout)
        if self.share_scope not in ("all", "cells"):
            fail(path + "share_scope", "must be 'all' or 'cells'", self.share_scope)
        if not (self.share_cell_m == "auto" or (isinstance(self.share_cell_m, float) and self.share_cell_m > 0)):
            fail(path + "share_cell_m", 'must be a cell side > 0 in metres, or "auto"', self.share_cell_m)

    def act_delay_bound_s(self) -> float | None:
        """The longest the network can hold a robot's actuation on its way to the world
        (delay + jitter on every link whose channels include "act"), or None when that is
        unbounded (normal or Pareto jitter). A robot known dead may have commands in flight
        this long (agents/topology.braked_disc)."""
        return self.delay_bound_s("act")

    def delay_bound_s(self, channel: str) -> float | None:
        """The longest the injected faults can hold a message of `channel` (delay + jitter on
        every link that carries it), or None when that is unbounded (normal or Pareto jitter)."""
        bound = 0.0
        configs = [(self.channels, self.delay, self.jitter, self.jitter_distribution)]
        for link in self.links:
            if channel == "act" and link.dst is not None and link.dst != -1:
                continue  # a link to a robot never carries actuation
            configs.append((link.channels if link.channels is not None else self.channels,
                            self.delay if link.delay is None else link.delay,
                            self.jitter if link.jitter is None else link.jitter,
                            link.jitter_distribution or self.jitter_distribution))
        for channels, delay, jitter, distribution in configs:
            if channel not in channels:
                continue
            if jitter > 0 and distribution != "uniform":
                return None
            bound = max(bound, delay + jitter)
        return bound

    def act_faultless(self) -> bool:
        """Whether no fault of the scenario touches actuation (no "act" in the channels of
        [network], its links or its partitions): every command reaches the world at once."""
        return ("act" not in self.channels and all("act" not in (link.channels or self.channels) for link in self.links)
                and all("act" not in part.channels for part in self.partitions))
