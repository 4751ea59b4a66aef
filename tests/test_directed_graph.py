"""Directed graphs (geometry/graph.py): spectra and trees known by hand."""

from __future__ import annotations

import numpy as np
import pytest

from hocbf_swarm.geometry import graph as g


def test_a_chain_has_laplacian_spectrum_0_1_1_and_only_its_head_reaches_everyone():
    A = g.directed_adjacency(3, [(0, 1), (1, 2)])  # 0 -> 1 -> 2
    np.testing.assert_array_equal(g.in_degree_laplacian(A), [[0, 0, 0], [-1, 1, 0], [0, -1, 1]])
    np.testing.assert_allclose(g.directed_spectrum(A), [0, 1, 1], atol=1e-12)
    assert g.spanning_tree_roots(A) == [0]
    assert g.reachable_from(A, 1) == {1, 2}


def test_a_directed_cycle_has_the_roots_of_unity_shifted_by_one():
    n = 3
    A = g.directed_adjacency(n, [(i, (i + 1) % n) for i in range(n)])
    expected = 1 - np.exp(2j * np.pi * np.arange(n) / n)  # 0, 1.5 -+ i sqrt(3)/2
    np.testing.assert_allclose(g.directed_spectrum(A), sorted(expected, key=lambda z: (z.real, z.imag)),
                               atol=1e-12)
    assert g.spanning_tree_roots(A) == [0, 1, 2]  # everyone reaches everyone


def test_a_leader_with_followers_is_a_star_with_spectrum_0_and_ones():
    A = g.directed_adjacency(4, [(0, 1), (0, 2), (0, 3)])
    np.testing.assert_allclose(g.directed_spectrum(A), [0, 1, 1, 1], atol=1e-12)
    assert g.has_rooted_spanning_tree(A) and g.spanning_tree_roots(A) == [0]
    # Undirected thinking would call the star connected from anywhere; here a follower
    # reaches no one.
    assert g.reachable_from(A, 2) == {2}


def test_two_sources_leave_no_spanning_tree_and_zero_twice():
    A = g.directed_adjacency(3, [(0, 2), (1, 2)])  # 0 -> 2 <- 1
    assert not g.has_rooted_spanning_tree(A)
    lam = g.directed_spectrum(A)
    assert int(np.sum(np.abs(lam) < 1e-12)) == 2  # rank L = n - 2
    assert np.linalg.matrix_rank(g.in_degree_laplacian(A)) == 1


def test_rank_n_minus_1_exactly_when_a_spanning_tree_exists(rng):
    for _ in range(200):
        n = int(rng.integers(2, 7))
        arcs = [(j, i) for i in range(n) for j in range(n) if i != j and rng.random() < 0.3]
        A = g.directed_adjacency(n, arcs)
        rank = np.linalg.matrix_rank(g.in_degree_laplacian(A))
        assert (rank == n - 1) == g.has_rooted_spanning_tree(A), arcs


def test_levels_of_a_one_two_four_hierarchy():
    parents = [-1, 0, 0, 1, 1, 2, 2]
    assert g.tree_levels(parents) == [0, 1, 1, 2, 2, 2, 2]
    A = g.directed_adjacency(7, g.tree_arcs(parents))
    assert g.spanning_tree_roots(A) == [0]
    np.testing.assert_allclose(g.directed_spectrum(A), [0, 1, 1, 1, 1, 1, 1], atol=1e-12)


@pytest.mark.parametrize("parents, message", [
    ([-1, 2, 1], "cycle"), ([-1, 5], "supervisor 5"), ([1, -1, 2], "robot 2: supervisor 2"),
])
def test_a_bad_hierarchy_is_refused_with_the_robot_named(parents, message):
    with pytest.raises(ValueError, match=message):
        g.tree_levels(parents)
