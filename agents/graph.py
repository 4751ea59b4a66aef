"""Graphs of robot teams (thesis §2.3 and §2.4.3), pure numpy/scipy.

Nodes are robots 0..n-1; an undirected graph is an edge list [(i, j), ...], optionally
weighted. The Laplacian L = D - A, its spectrum 0 = lambda_1 <= ... <= lambda_n, the
algebraic connectivity lambda_2 (> 0 iff connected, Theorem 2.1) and the spectral radius
lambda_n; geodesic distances and the diameter of weighted graphs; and the rigidity matrix
of a framework (graph + positions), whose rank 2n - 3 (3n - 6 in R^3) means infinitesimal
rigidity (§2.4.3). The thesis's five-robot example gives lambda = {0, 0.5188, 2.3111, 3,
4.1701}, (2.8); it is a test.
"""

from __future__ import annotations

from typing import Iterable, Sequence

import numpy as np
import numpy.typing as npt
from scipy.sparse.csgraph import shortest_path

Array = npt.NDArray[np.float64]
Edge = tuple[int, int]


def check_edges(n: int, edges: Iterable[Edge]) -> list[Edge]:
    out = []
    for i, j in edges:
        if not (0 <= i < n and 0 <= j < n) or i == j:
            raise ValueError(f"edge ({i}, {j}) must join two different nodes of 0..{n - 1}")
        out.append((int(i), int(j)))
    return out


def complete_edges(n: int) -> list[Edge]:
    return [(i, j) for i in range(n) for j in range(i + 1, n)]


def ring_edges(n: int) -> list[Edge]:
    return [(i, (i + 1) % n) for i in range(n)] if n > 2 else complete_edges(n)


def adjacency(n: int, edges: Iterable[Edge], weights: Sequence[float] | None = None) -> Array:
    """Symmetric adjacency matrix A (a_ij = weight of edge ij, 1 if unweighted)."""
    edges = check_edges(n, edges)
    w = np.ones(len(edges)) if weights is None else np.asarray(weights, dtype=float)
    if len(w) != len(edges):
        raise ValueError(f"{len(w)} weights for {len(edges)} edges")
    A = np.zeros((n, n))
    for (i, j), wij in zip(edges, w):
        A[i, j] = A[j, i] = wij
    return A


def degree(A: Array) -> Array:
    return np.diag(A.sum(axis=1))


def laplacian(A: Array) -> Array:
    """L = D - A (§2.3.2)."""
    return degree(A) - A


def spectrum(A: Array) -> Array:
    """Laplacian eigenvalues in ascending order."""
    return np.linalg.eigvalsh(laplacian(A))


def algebraic_connectivity(A: Array) -> float:
    """lambda_2, the Fiedler value; 0 for a single node."""
    lam = spectrum(A)
    return float(lam[1]) if len(lam) > 1 else 0.0


def spectral_radius(A: Array) -> float:
    return float(spectrum(A)[-1])


def is_connected(A: Array, tol: float = 1e-9) -> bool:
    """Theorem 2.1: connected iff lambda_2 > 0."""
    return len(A) == 1 or algebraic_connectivity(A) > tol


def geodesics(A: Array) -> Array:
    """Shortest-path lengths with edge weights as lengths (inf between components)."""
    return shortest_path(A, method="D", directed=False, unweighted=False)


def diameter(A: Array) -> float:
    return float(geodesics(A).max())


def rigidity_matrix(positions: Array, edges: Iterable[Edge]) -> Array:
    """R with one row per edge: (p_i - p_j)^T in i's columns, (p_j - p_i)^T in j's."""
    p = np.asarray(positions, dtype=float)
    n, d = p.shape
    edges = check_edges(n, edges)
    R = np.zeros((len(edges), n * d))
    for k, (i, j) in enumerate(edges):
        diff = p[i] - p[j]
        R[k, i * d:(i + 1) * d] = diff
        R[k, j * d:(j + 1) * d] = -diff
    return R


def rigidity_rank(positions: Array, edges: Iterable[Edge], tol: float = 1e-9) -> int:
    return int(np.linalg.matrix_rank(rigidity_matrix(positions, edges), tol=tol))


def is_infinitesimally_rigid(positions: Array, edges: Iterable[Edge]) -> bool:
    """rank R = 2n - 3 in R^2 (3n - 6 in R^3), for n >= d + 1 robots."""
    p = np.asarray(positions, dtype=float)
    n, d = p.shape
    if n <= d:  # small frameworks: a rigid simplex needs all its edges
        return len(check_edges(n, edges)) == n * (n - 1) // 2
    full = d * n - d * (d + 1) // 2
    return rigidity_rank(p, edges) == full
