"""Graphs of robot teams (thesis §2.3 and §2.4.3), pure numpy/scipy.

Nodes are robots 0..n-1; an undirected graph is an edge list [(i, j), ...], optionally
weighted. The Laplacian L = D - A, its spectrum 0 = lambda_1 <= ... <= lambda_n, the
algebraic connectivity lambda_2 (> 0 iff connected, Theorem 2.1) and the spectral radius
lambda_n; geodesic distances and the diameter of weighted graphs; and the rigidity matrix
of a framework (graph + positions), whose rank 2n - 3 (3n - 6 in R^3) means infinitesimal
rigidity (§2.4.3). The thesis's five-robot example gives lambda = {0, 0.5188, 2.3111, 3,
4.1701}, (2.8); it is a test.

Directed graphs (§2.2, the leader-follower and hierarchical topologies): an arc (j, i) says
that information flows from j to i (i listens to j, "j -> i"). The directed adjacency has
a_ij = 1 when i listens to j, the in-degree Laplacian is L = D_in - A (zero row sums, so
L 1 = 0). Zero is a simple eigenvalue of L iff the graph has a rooted (out-)spanning tree,
i.e. some robot's information reaches every other; the roots are the robots that reach
everyone. A hierarchy is given by `parents` (each robot's supervisor, -1 for the root).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np
import numpy.typing as npt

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
    return np.asarray(np.linalg.eigvalsh(laplacian(A)), dtype=float)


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
    from scipy.sparse.csgraph import shortest_path  # here: scipy costs every process ~0.2 s to import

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


# -- directed graphs ---------------------------------------------------------------------------

def directed_adjacency(n: int, arcs: Iterable[Edge]) -> Array:
    """A with a_ij = 1 when the arc (j, i) exists: i listens to j."""
    A = np.zeros((n, n))
    for j, i in check_edges(n, arcs):
        A[i, j] = 1.0
    return A


def in_degree_laplacian(A: Array) -> Array:
    """L = D_in - A, D_in = diag(sum_j a_ij): robot i's row counts whom it listens to."""
    return np.diag(A.sum(axis=1)) - A


def directed_spectrum(A: Array) -> npt.NDArray[np.complex128]:
    """Eigenvalues of the in-degree Laplacian, by real part then imaginary part."""
    lam = np.asarray(np.linalg.eigvals(in_degree_laplacian(A)), dtype=complex)
    return lam[np.lexsort((lam.imag, lam.real))]


def reachable_from(A: Array, root: int) -> set[int]:
    """The robots that root's information reaches, root included (along the arcs)."""
    seen, frontier = {root}, [root]
    while frontier:
        j = frontier.pop()
        for i in np.nonzero(A[:, j])[0]:
            if int(i) not in seen:
                seen.add(int(i))
                frontier.append(int(i))
    return seen


def spanning_tree_roots(A: Array) -> list[int]:
    """The robots whose information reaches every robot (roots of a spanning tree)."""
    n = len(A)
    return [r for r in range(n) if len(reachable_from(A, r)) == n]


def has_rooted_spanning_tree(A: Array) -> bool:
    """Whether a leader can reach everyone: some root's information reaches all robots. For
    the in-degree Laplacian this is rank L = n - 1 (zero a simple eigenvalue)."""
    return len(A) <= 1 or bool(spanning_tree_roots(A))


def tree_arcs(parents: Sequence[int]) -> list[Edge]:
    """The arcs (supervisor, robot) of a hierarchy; parents[i] = -1 marks a root."""
    return [(int(p), i) for i, p in enumerate(parents) if p >= 0]


def tree_levels(parents: Sequence[int]) -> list[int]:
    """Each robot's level in the hierarchy: 0 for a root, its supervisor's + 1 otherwise.
    Raises ValueError on an unknown supervisor or a cycle."""
    n = len(parents)
    for i, p in enumerate(parents):
        if not -1 <= p < n or p == i:
            raise ValueError(f"robot {i}: supervisor {p} must be -1 (a root) or another robot of 0..{n - 1}")
    levels: list[int | None] = [None] * n
    for i in range(n):
        path: list[int] = []
        j = i
        while j >= 0 and levels[j] is None:
            if j in path:
                raise ValueError(f"the supervisors form a cycle: {' -> '.join(map(str, path[path.index(j):] + [j]))}")
            path.append(j)
            j = parents[j]
        known = levels[j] if j >= 0 else None
        base = -1 if known is None else known
        for k in reversed(path):
            base += 1
            levels[k] = base
    return [int(v) for v in levels if v is not None]
