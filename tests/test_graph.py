"""The graph module against the thesis's example (2.8) and hand-computed cases."""

from __future__ import annotations

import numpy as np
import pytest

from hocbf_swarm.geometry import graph


def test_thesis_five_robot_example_spectrum():
    edges = [(0, 1), (0, 2), (1, 2), (2, 3), (3, 4)]
    A = graph.adjacency(5, edges)
    np.testing.assert_array_equal(np.diag(graph.degree(A)), [2, 2, 3, 2, 1])
    np.testing.assert_allclose(graph.spectrum(A), [0, 0.5188, 2.3111, 3, 4.1701], atol=1e-4)
    assert graph.algebraic_connectivity(A) == pytest.approx(0.5188, abs=1e-4)
    assert graph.spectral_radius(A) == pytest.approx(4.1701, abs=1e-4)
    assert graph.is_connected(A)


def test_path_cycle_and_complete_graphs_have_their_known_spectra():
    n = 6
    path = graph.adjacency(n, [(i, i + 1) for i in range(n - 1)])
    np.testing.assert_allclose(graph.spectrum(path), 2 - 2 * np.cos(np.pi * np.arange(n) / n), atol=1e-12)
    cycle = graph.adjacency(n, graph.ring_edges(n))
    np.testing.assert_allclose(graph.spectrum(cycle), np.sort(2 - 2 * np.cos(2 * np.pi * np.arange(n) / n)),
                               atol=1e-12)
    complete = graph.adjacency(n, graph.complete_edges(n))
    np.testing.assert_allclose(graph.spectrum(complete), [0] + [n] * (n - 1), atol=1e-12)
    assert graph.diameter(path) == n - 1 and graph.diameter(cycle) == n // 2 and graph.diameter(complete) == 1


def test_a_disconnected_graph_has_lambda2_zero():
    A = graph.adjacency(4, [(0, 1), (2, 3)])
    assert graph.algebraic_connectivity(A) == pytest.approx(0.0, abs=1e-12)
    assert not graph.is_connected(A)
    assert np.isinf(graph.diameter(A))


def test_weighted_geodesics():
    A = graph.adjacency(3, [(0, 1), (1, 2), (0, 2)], weights=[1.0, 1.0, 5.0])
    assert graph.geodesics(A)[0, 2] == 2.0
    assert graph.diameter(A) == 2.0


def test_rigid_and_flexible_frameworks():
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    ring = graph.ring_edges(4)
    assert graph.rigidity_rank(square, ring) == 4  # a square can shear: 2n - 3 = 5 needed
    assert not graph.is_infinitesimally_rigid(square, ring)
    assert graph.is_infinitesimally_rigid(square, ring + [(0, 2)])  # one diagonal braces it
    triangle = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    assert graph.is_infinitesimally_rigid(triangle, graph.complete_edges(3))
    collinear = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    assert not graph.is_infinitesimally_rigid(collinear, graph.complete_edges(3))  # degenerate


def test_rigidity_matrix_rows_are_edge_length_gradients(rng):
    p = rng.normal(size=(5, 2))
    edges = graph.complete_edges(5)
    R = graph.rigidity_matrix(p, edges)
    dp = rng.normal(size=p.shape) * 1e-6
    lengths = lambda q: np.array([np.sum((q[i] - q[j]) ** 2) / 2 for i, j in edges])  # noqa: E731
    np.testing.assert_allclose(lengths(p + dp) - lengths(p), R @ dp.ravel(), atol=1e-10)


def test_bad_edges_are_named():
    with pytest.raises(ValueError, match=r"edge \(0, 5\)"):
        graph.adjacency(3, [(0, 5)])
