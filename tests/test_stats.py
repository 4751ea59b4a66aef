"""Streaming statistics against numpy on the same samples."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hocbf_swarm.protocol import stats
from hocbf_swarm.protocol.stats import LogHistogram, Running, Tally


@given(st.lists(st.floats(-1e6, 1e6, allow_nan=False), min_size=1, max_size=200))
def test_a_tally_matches_numpy(xs):
    r = Tally()
    for x in xs:
        r.add(x)
    a = np.asarray(xs)
    assert r.count == a.size and r.max == a.max() and r.total == sum(xs)  # the same additions, in order
    assert r.mean == pytest.approx(a.mean(), rel=1e-9, abs=1e-6)


@given(st.lists(st.floats(-1e6, 1e6, allow_nan=False), min_size=1, max_size=200))
def test_running_matches_numpy(xs):
    r = Running()
    for x in xs:
        r.add(x)
    a = np.asarray(xs)
    assert r.count == a.size and r.min == a.min() and r.max == a.max()
    assert r.mean == pytest.approx(a.mean(), rel=1e-9, abs=1e-6)
    assert r.std == pytest.approx(a.std(), rel=1e-6, abs=1e-3)


def test_an_empty_tally_has_no_mean():
    r = Tally()
    assert r.mean is None and r.count == 0


@settings(max_examples=50)
@given(st.lists(st.floats(1e-5, 10.0), min_size=1, max_size=500), st.floats(0.0, 1.0))
def test_histogram_quantile_within_one_bin(xs, q):
    h = LogHistogram(1e-6, 100.0)
    h.add_many(np.asarray(xs))
    got = h.quantile(q)
    a = np.sort(np.asarray(xs))
    # The true q-quantile (lower) and its neighbour bracket the answer within one bin (3.7 %).
    k = max(int(np.ceil(q * a.size)) - 1, 0)
    assert a[0] <= got <= a[-1]
    assert got == pytest.approx(a[k], rel=0.04)


def test_histogram_rejects_bad_range():
    with pytest.raises(ValueError, match="0 < lo < hi"):
        LogHistogram(1.0, 0.5)


def test_adding_one_value_at_a_time_bins_as_adding_them_all_at_once(monkeypatch):
    """`add` bisects a list of the edges, `add_many` searches the array: the same bins, at the
    edges themselves, beyond both ends, and for inf and nan."""
    rng = np.random.default_rng(7)
    one, many = LogHistogram(1e-5, 1e3), LogHistogram(1e-5, 1e3)
    xs = np.concatenate([10 ** rng.uniform(-7, 5, 20000), one.edges, np.nextafter(one.edges, 0),
                         [0.0, -1.0, np.inf, -np.inf, np.nan]])
    for x in xs:
        one.add(float(x))
    many.add_many(xs)
    assert np.array_equal(one.counts, many.counts) and one.count == many.count == len(xs)
    few, counted = LogHistogram(1e-5, 1e3), LogHistogram(1e-5, 1e3)  # add_many's two paths, 7 at a time
    for k in range(0, len(xs), 7):
        few.add_many(xs[k:k + 7])
        monkeypatch.setattr(stats, "FEW", 0)
        counted.add_many(xs[k:k + 7])
        monkeypatch.undo()
    assert np.array_equal(few.counts, one.counts) and np.array_equal(counted.counts, one.counts)
    assert few.count == counted.count == one.count and (few.min, few.max) == (counted.min, counted.max)
