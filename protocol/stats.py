"""Streaming statistics: per-message figures in constant memory, however long a run lasts.

`Tally` keeps count, sum and max; `Running` also min and a running variance. `LogHistogram`
keeps counts in log-spaced bins between `lo` and `hi` (values outside land in the end bins,
and the exact min and max are kept), so quantiles come back to within one bin's width: with 64 bins per decade, 3.7 %.
"""

from __future__ import annotations

import bisect
import math

import numpy as np


class Tally:
    """Count, sum and max of a stream: what the per-message delay figures report (their mean
    is sum / count). Two additions and a comparison per message: every robot adds one per
    share it hears."""

    __slots__ = ("count", "total", "max")

    def __init__(self) -> None:
        self.count, self.total, self.max = 0, 0.0, -math.inf

    def add(self, x: float) -> None:
        self.count += 1
        self.total += x
        if x > self.max:
            self.max = x

    @property
    def mean(self) -> float | None:
        return self.total / self.count if self.count else None


class Running:
    """Count, mean, standard deviation (Welford's update, stable over long runs), min, max."""

    __slots__ = ("count", "total", "min", "max", "_mean", "_m2")

    def __init__(self) -> None:
        self.count, self.total = 0, 0.0
        self.min, self.max = math.inf, -math.inf
        self._mean, self._m2 = 0.0, 0.0

    def add(self, x: float) -> None:
        self.count += 1
        self.total += x
        if x > self.max:
            self.max = x
        if x < self.min:
            self.min = x
        delta = x - self._mean
        self._mean += delta / self.count
        self._m2 += delta * (x - self._mean)

    def add_all(self, xs: list[float]) -> None:
        """`add` of each, in order (the same figures to the bit), in one loop."""
        count, total, low, high, mean, m2 = self.count, self.total, self.min, self.max, self._mean, self._m2
        for x in xs:
            count += 1
            total += x
            if x > high:
                high = x
            if x < low:
                low = x
            delta = x - mean
            mean += delta / count
            m2 += delta * (x - mean)
        self.count, self.total, self.min, self.max, self._mean, self._m2 = count, total, low, high, mean, m2

    @property
    def mean(self) -> float | None:
        return self.total / self.count if self.count else None

    @property
    def std(self) -> float | None:
        """Population standard deviation."""
        return math.sqrt(self._m2 / self.count) if self.count else None


FEW = 24  # LogHistogram.add_many: up to this many values, bisected one by one (the same bins)


class LogHistogram:
    def __init__(self, lo: float, hi: float, bins_per_decade: int = 64) -> None:
        if not 0 < lo < hi:
            raise ValueError(f"need 0 < lo < hi. Got: lo={lo}, hi={hi}")
        self.lo, self.hi = lo, hi
        self.edges = np.logspace(math.log10(lo), math.log10(hi), int(bins_per_decade * math.log10(hi / lo)) + 1)
        self._edges = self.edges.tolist()  # `add`'s bisection: np.searchsorted's bin (nan last), ~20x cheaper
        self.counts = np.zeros(len(self.edges) + 1, dtype=np.int64)  # [<lo], bins..., [>=hi]
        self.count = 0
        self.min, self.max = math.inf, -math.inf

    def add(self, x: float) -> None:
        self.counts[bisect.bisect_right(self._edges, x)] += 1
        self.count += 1
        self.min, self.max = min(self.min, x), max(self.max, x)

    def add_many(self, xs: np.ndarray) -> None:
        xs = np.asarray(xs, dtype=float)
        if xs.size == 0:
            return
        if xs.size <= FEW:  # a tick's handful: `add`'s bisection each, not a count over every bin
            counts, edges = self.counts, self._edges
            for x in xs.tolist():
                counts[bisect.bisect_right(edges, x)] += 1
        else:
            self.counts += np.bincount(np.searchsorted(self.edges, xs, side="right"), minlength=len(self.counts))
        self.count += xs.size
        self.min, self.max = min(self.min, float(xs.min())), max(self.max, float(xs.max()))

    def quantile(self, q: float) -> float | None:
        """The q-quantile to within a bin: the geometric middle of the bin it falls in,
        clipped to the exact [min, max]."""
        if self.count == 0:
            return None
        k = int(np.searchsorted(np.cumsum(self.counts), q * self.count, side="left"))
        if k == 0:
            value = self.min
        elif k >= len(self.edges):
            value = self.max
        else:
            value = math.sqrt(self.edges[k - 1] * self.edges[k])
        return float(min(max(value, self.min), self.max))
