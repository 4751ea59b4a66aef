"""Network fault injection, applied on receipt, per directed link and per channel.

The model follows Linux netem, whose parameter names it keeps:

- delay: a constant plus jitter drawn from `uniform` (+-jitter), `normal` (sigma = jitter)
  or `pareto` (shape 3, scaled so its mean is `jitter`); a negative draw is clipped to 0;
- loss: `bernoulli` with probability `loss`, or `gilbert_elliott` with netem's gemodel
  parameters p (good -> bad), r (bad -> good), 1-h (loss probability in the bad state) and
  1-k (loss probability in the good state);
- duplicate: with probability `duplicate` a message is delivered twice;
- reorder: with probability `reorder` a message skips its delay (netem's "sent
  immediately"), so it overtakes earlier ones;
- corrupt: with probability `corrupt` one random byte is flipped (the codec must then
  reject the message);
- partitions: time windows during which links between different groups are cut.

Every random draw comes from a generator seeded by (seed, channel, sender, receiver), so a
link's fate does not depend on the traffic of other links and runs are reproducible.
Times are whatever clock the caller passes: wall-clock seconds in `realtime` mode, virtual
seconds in `lockstep` mode.
"""

from __future__ import annotations

import bisect
import functools
import hashlib
import heapq
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hocbf_swarm.protocol.stats import Running
from hocbf_swarm.spec.network import Network

WORLD = -1  # the world's id on links; robots are 0..N-1
CHANNELS = ("share", "sense", "act")
SAME_INSTANT_S = 1e-9  # two virtual times closer than this are one instant (lockstep ticks)


@dataclass(frozen=True)
class Faults:
    """The faults of one link (or the default for every link)."""

    delay_s: float = 0.0
    jitter_s: float = 0.0
    jitter_distribution: str = "uniform"
    loss: float = 0.0
    loss_model: str = "bernoulli"
    ge_p: float = 0.0
    ge_r: float = 1.0
    ge_1_h: float = 1.0
    ge_1_k: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    corrupt: float = 0.0

    @property
    def is_clean(self) -> bool:
        return (self.delay_s == 0 and self.jitter_s == 0 and self.duplicate == 0 and self.reorder == 0
                and self.corrupt == 0 and (self.loss == 0 if self.loss_model == "bernoulli" else
                                           self.ge_1_h == 0 and self.ge_1_k == 0))

    def expected_loss(self) -> float:
        """The long-run loss probability (for gilbert_elliott: the stationary mix)."""
        if self.loss_model == "bernoulli":
            return self.loss
        pi_bad = self.ge_p / (self.ge_p + self.ge_r) if self.ge_p + self.ge_r > 0 else 0.0
        return pi_bad * self.ge_1_h + (1 - pi_bad) * self.ge_1_k


@dataclass(frozen=True)
class Partition:
    start_s: float
    end_s: float
    groups: tuple[tuple[int, ...], ...]  # robot ids; WORLD (-1) may appear too
    channels: tuple[str, ...] = CHANNELS

    def cuts(self, channel: str, sender: int, receiver: int, t: float) -> bool:
        if not (self.start_s <= t < self.end_s) or channel not in self.channels:
            return False
        side = {member: g for g, group in enumerate(self.groups) for member in group}
        return sender in side and receiver in side and side[sender] != side[receiver]


@dataclass(frozen=True)
class LinkRule:
    """Faults for the links matching `src` -> `dst` (None matches any end)."""

    faults: Faults
    src: int | None = None
    dst: int | None = None
    channels: tuple[str, ...] = ("share",)


@dataclass(frozen=True)
class NetworkModel:
    """Which faults apply where: rules are tried in order, the last match wins."""

    rules: tuple[LinkRule, ...] = ()
    partitions: tuple[Partition, ...] = ()
    seed: int = 0

    def faults_for(self, channel: str, sender: int, receiver: int) -> Faults:
        chosen = Faults()
        for rule in self.rules:
            if channel in rule.channels and rule.src in (None, sender) and rule.dst in (None, receiver):
                chosen = rule.faults
        return chosen

    @property
    def is_clean(self) -> bool:
        return not self.partitions and all(r.faults.is_clean for r in self.rules)


def network_model(network: Network, seed: int) -> NetworkModel:
    """The NetworkModel a scenario's [network] table describes: its own faults on its channels
    for every link, then each [[network.links]] rule (unset keys take the [network] values),
    and the partitions."""

    def faults(source: Any, base: Network | None = None) -> Faults:
        def get(key: str) -> Any:
            value = getattr(source, key)
            return getattr(base, key) if value is None and base is not None else value
        return Faults(delay_s=get("delay"), jitter_s=get("jitter"),
                      jitter_distribution=get("jitter_distribution"), loss=get("loss"),
                      loss_model=get("loss_model"), ge_p=get("ge_p"), ge_r=get("ge_r"),
                      ge_1_h=get("ge_1_h"), ge_1_k=get("ge_1_k"), duplicate=get("duplicate"),
                      reorder=get("reorder"), corrupt=get("corrupt"))

    rules = [LinkRule(faults(network), None, None, network.channels)]
    rules += [LinkRule(faults(link, network), link.src, link.dst,
                       link.channels if link.channels is not None else network.channels)
              for link in network.links]
    partitions = tuple(Partition(p.start_s, p.end_s, p.groups, p.channels) for p in network.partitions)
    return NetworkModel(tuple(rules), partitions, seed)


def _link_seed(seed: int, channel: str, sender: int, receiver: int) -> int:
    digest = hashlib.sha256(f"{seed}/{channel}/{sender}/{receiver}".encode()).digest()
    return int.from_bytes(digest[:8], "little")


@dataclass
class _Link:
    faults: Faults
    seed: int  # its generator's (_link_seed): made on the first draw, the same generator as made at once
    ge_bad: bool = False
    clean: bool = False  # faults.is_clean, once (it is asked of every message)
    # Bernoulli loss and a fixed delay, nothing else (the sweeps' links): `receive` takes them
    # without `lost` and `delay`, drawing what they draw, once per message only if loss > 0
    simple: bool = False

    def __post_init__(self) -> None:
        f = self.faults
        self.clean = f.is_clean
        self.simple = (f.loss_model == "bernoulli" and f.jitter_s == 0 and f.duplicate == 0 and f.reorder == 0
                       and f.corrupt == 0)

    @functools.cached_property
    def rng(self) -> np.random.Generator:
        """The link's generator. A clean link never draws, and in process there are N^2 of
        them: made when first asked for, in the state it would have had from the start."""
        return np.random.default_rng(self.seed)

    def lost(self) -> bool:
        f = self.faults
        if f.loss_model == "bernoulli":
            return f.loss > 0 and self.rng.random() < f.loss
        # Gilbert-Elliott: move the two-state chain, then lose with the state's probability.
        if self.ge_bad:
            self.ge_bad = not (self.rng.random() < f.ge_r)
        else:
            self.ge_bad = self.rng.random() < f.ge_p
        return self.rng.random() < (f.ge_1_h if self.ge_bad else f.ge_1_k)

    def delay(self) -> float:
        f = self.faults
        if f.reorder > 0 and self.rng.random() < f.reorder:
            return 0.0
        extra = 0.0
        if f.jitter_s > 0:
            if f.jitter_distribution == "uniform":
                extra = self.rng.uniform(-f.jitter_s, f.jitter_s)
            elif f.jitter_distribution == "normal":
                extra = self.rng.normal(0.0, f.jitter_s)
            else:  # pareto, shape 3: mean of (x_m / U^(1/3)) - x_m is x_m / 2, so x_m = 2 jitter
                extra = 2.0 * f.jitter_s * (self.rng.random() ** (-1.0 / 3.0) - 1.0)
        return max(0.0, f.delay_s + extra)


@dataclass
class ChannelStats:
    received: int = 0  # arrived on the wire, before injection
    dropped_loss: int = 0
    dropped_partition: int = 0
    duplicated: int = 0
    corrupted: int = 0
    released: int = 0  # handed on to the application after injection
    delays: Running = field(default_factory=Running)  # the injected delays, s (streaming)
    zero_delays: int = 0  # messages of clean links: a delay of 0 each, counted only (not in `delays`)

    def as_dict(self) -> dict[str, object]:
        n = self.delays.count + self.zero_delays
        mean = self.delays.total / n if n else None
        return {
            "received": self.received, "dropped_loss": self.dropped_loss,
            "dropped_partition": self.dropped_partition, "duplicated": self.duplicated,
            "corrupted": self.corrupted, "released": self.released,
            "injected_loss": round(self.dropped_loss / self.received, 6) if self.received else None,
            "injected_delay_ms_mean": round(mean * 1e3, 4) if mean is not None else None,
        }


def _due_of(entry: tuple) -> float:
    return entry[0]


class FaultInjector:
    """The receiving end of every link into one process (`receiver`): decide each arriving
    message's fate, hold delayed ones, release them when due."""

    def __init__(self, model: NetworkModel, receiver: int) -> None:
        self.model = model
        self.receiver = receiver
        self._links: dict[tuple[str, int], _Link] = {}
        self._queue: list[tuple[float, int, str, int, bytes, Any]] = []  # a heap: the delayed ones
        # A clean link's message is due when it arrives: in arrival order it extends its
        # channel's list, sorted like the heap by (due, arrival), and skips the heap's push and
        # pop (every robot hears every peer's share each step). One that would come before its
        # list's last (a lockstep share of the tick before, a realtime stamp that ran back a
        # little) goes to the heap; release merges them all in the heap's order.
        self._lanes: dict[str, list[tuple[float, int, str, int, bytes, Any]]] = {c: [] for c in CHANNELS}
        self._counter = 0
        self.stats: dict[str, ChannelStats] = {c: ChannelStats() for c in CHANNELS}

    def link(self, channel: str, sender: int) -> _Link:
        """The link from `sender` on `channel` into this receiver: its faults and its generator
        (made on first use, seeded by the link)."""
        key = (channel, sender)
        if key not in self._links:
            faults = self.model.faults_for(channel, sender, self.receiver)
            self._links[key] = _Link(faults, _link_seed(self.model.seed, channel, sender, self.receiver))
        return self._links[key]

    def receive(self, channel: str, sender: int, payload: bytes, now_s: float, meta: Any = None) -> None:
        """A message arrived at now_s: drop it, corrupt it, duplicate it and/or delay it.

        `meta` (e.g. the already decoded message) travels with the bytes and is released
        with them, except with a corrupted copy, whose meta is None: decode it again."""
        stats = self.stats[channel]
        stats.received += 1
        partitions = self.model.partitions
        if partitions and any(p.cuts(channel, sender, self.receiver, now_s) for p in partitions):
            stats.dropped_partition += 1
            return
        link = self._links.get((channel, sender)) or self.link(channel, sender)
        if link.clean:
            self._counter += 1
            lane = self._lanes[channel]
            if not lane or lane[-1][0] <= now_s:
                lane.append((now_s, self._counter, channel, sender, payload, meta))
            else:
                heapq.heappush(self._queue, (now_s, self._counter, channel, sender, payload, meta))
            stats.zero_delays += 1
            return
        if link.simple:
            f = link.faults
            if f.loss > 0 and link.rng.random() < f.loss:
                stats.dropped_loss += 1
                return
            delay = max(0.0, f.delay_s + 0.0)  # `delay` without jitter or reordering
            stats.delays.add(delay)
            self._counter += 1
            heapq.heappush(self._queue, (now_s + delay, self._counter, channel, sender, payload, meta))
            return
        if link.lost():
            stats.dropped_loss += 1
            return
        copies = 2 if link.faults.duplicate > 0 and link.rng.random() < link.faults.duplicate else 1
        stats.duplicated += copies - 1
        for _ in range(copies):
            data, data_meta = payload, meta
            if link.faults.corrupt > 0 and link.rng.random() < link.faults.corrupt and data:
                flipped = bytearray(data)
                flipped[int(link.rng.integers(len(flipped)))] ^= int(link.rng.integers(1, 256))
                data, data_meta = bytes(flipped), None
                stats.corrupted += 1
            delay = link.delay()
            stats.delays.add(delay)
            self._push(now_s + delay, channel, sender, data, data_meta)

    def _push(self, due_s: float, channel: str, sender: int, payload: bytes, meta: Any) -> None:
        self._counter += 1  # ties keep arrival order
        heapq.heappush(self._queue, (due_s, self._counter, channel, sender, payload, meta))

    def release(self, now_s: float, strictly_before: tuple[str, ...] = (), with_due: bool = False) -> list[tuple]:
        """Every held message due by now_s, in due order: (channel, sender, bytes, meta), and
        the time it fell due last if `with_due`. Messages of the channels in `strictly_before`
        must be due before now_s (by more than `SAME_INSTANT_S`); those due at now_s itself
        stay held."""
        due, kept = [], []
        while self._queue and self._queue[0][0] <= now_s:
            entry = heapq.heappop(self._queue)
            if entry[2] in strictly_before and entry[0] > now_s - SAME_INSTANT_S:
                kept.append(entry)
                continue
            due.append(entry)
        for entry in kept:
            heapq.heappush(self._queue, entry)
        runs = 1 if due else 0
        for channel, lane in self._lanes.items():
            if not lane or lane[0][0] > now_s:
                continue
            # sorted: the ones due are a prefix; of a strict channel's, those due at now itself
            # stay, still before the rest
            until = now_s - SAME_INSTANT_S if channel in strictly_before else now_s
            k = bisect.bisect_right(lane, until, key=_due_of)
            if k:
                due += lane[:k]
                del lane[:k]
                runs += 1
        if runs > 1:  # the heap's order over them all, (due, arrival): arrivals are unique, so
            due.sort()  # tuples compare on those two alone (sorted runs: a merge)
        if not due:
            return due
        stats = self.stats
        for entry in due:
            stats[entry[2]].released += 1
        if with_due:
            return [(channel, sender, payload, meta, due_s) for due_s, _, channel, sender, payload, meta in due]
        return [(channel, sender, payload, meta) for _, _, channel, sender, payload, meta in due]

    def held(self, channel: str) -> tuple[int, int]:
        """Messages of a channel still held (not yet due), and how many of them are corrupted."""
        entries = [e for e in self._queue + self._lanes[channel] if e[2] == channel]
        return len(entries), sum(1 for e in entries if e[5] is None)

    def next_due(self) -> float | None:
        firsts = [q[0][0] for q in (self._queue, *self._lanes.values()) if q]
        return min(firsts) if firsts else None

    @property
    def pending(self) -> int:
        return len(self._queue) + sum(len(lane) for lane in self._lanes.values())

    def summary(self) -> dict[str, dict[str, object]]:
        return {c: s.as_dict() for c, s in self.stats.items() if s.received}


class SequenceTracker:
    """Per-sender sequence numbers at a receiver: stale and duplicate messages are discarded,
    gaps are counted (they are losses or reorderings upstream)."""

    def __init__(self, count_gaps: bool = True) -> None:
        self.last: dict[int, int] = {}
        self.counts: Counter[str] = Counter()
        self.count_gaps = count_gaps  # off for counters that are not consecutive (a physics step)

    def accept(self, sender: int, seq: int) -> bool:
        last = self.last.get(sender)
        if last is not None and seq <= last:
            self.counts["duplicate" if seq == last else "stale"] += 1
            return False
        if self.count_gaps and last is not None and seq > last + 1:
            self.counts["gap_messages"] += seq - last - 1
        self.last[sender] = seq
        self.counts["accepted"] += 1
        return True
