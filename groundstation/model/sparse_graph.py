"""Sparse links, Laplacian and lowest Laplacian eigenpairs: memory linear in the links.

Only pairs within the largest ``rho2`` can link (the law is 0 beyond), so the pairs
come from :class:`scipy.spatial.cKDTree` and the Laplacian is a ``scipy.sparse`` matrix.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.sparse.linalg import LinearOperator, eigsh, splu
from scipy.spatial import cKDTree

from groundstation.model.links import LinkModel, pair_law

#: Up to this many nodes the eigenpairs come from dense ``eigh`` (faster than ARPACK there:
#: measured on 2 shared cores with one BLAS thread, 4 eigenpairs at 200 nodes took 1.5 ms
#: dense against 2.6 ms ARPACK, even at 300, ARPACK ahead at 400).
DENSE_MAX_NODES = 250


@dataclass(frozen=True)
class SparseLinks:
    """The links of a network as pair lists (``i < j``, local node indices).

    ``distance_m``, ``weight`` and ``slope_per_m`` (``dw/dd``) per pair; pairs whose
    weight and slope are both 0 (beyond their law's rho2, or cut) are left out.
    """

    n: int
    i: np.ndarray
    j: np.ndarray
    distance_m: np.ndarray
    weight: np.ndarray
    slope_per_m: np.ndarray


def sparse_links(positions_m: np.ndarray, team_index: np.ndarray, links: LinkModel,
                 cut_links: Iterable[tuple[int, int]] = (),
                 candidates: np.ndarray | None = None) -> SparseLinks:
    """Weights and slopes of every pair within reach.

    Parameters
    ----------
    positions_m : numpy.ndarray
        (n, 3) positions of the nodes in the network.
    team_index : numpy.ndarray
        (n,) team label of each node (equal labels use ``links.same_team``).
    links : LinkModel
        Same-team and cross-team link laws.
    cut_links : iterable of (int, int)
        Pairs (node indices) forced to weight and slope 0.
    candidates : numpy.ndarray, optional
        (pairs, 2) node pairs ``i < j`` holding every pair within the laws' largest rho2
        (e.g. :func:`pairs_within` at positions no node has moved farther than ``e``
        from, with a reach larger by ``2 e``): filtered by distance instead of building
        a k-d tree.

    Returns
    -------
    SparseLinks
        The pairs with a non-zero weight or slope.
    """
    x = np.asarray(positions_m, dtype=float)
    t = np.asarray(team_index, dtype=int)
    n = len(x)
    reach = max(links.same_team.rho2_m, links.cross_team.rho2_m)
    if candidates is not None:
        # contiguous columns: gathers through strided index arrays are ~3x slower
        i, j = np.ascontiguousarray(candidates[:, 0]), np.ascontiguousarray(candidates[:, 1])
        d = np.linalg.norm(x[i] - x[j], axis=1)
        near = d <= reach
        i, j, d = i[near], j[near], d[near]
    else:
        pairs = pairs_within(x, reach)
        i, j = np.ascontiguousarray(pairs[:, 0]), np.ascontiguousarray(pairs[:, 1])
        d = np.linalg.norm(x[i] - x[j], axis=1)
    w, s = pair_law(d, t[i] == t[j], links)
    cut = np.array([(min(a, b), max(a, b)) for a, b in cut_links], dtype=int).reshape(-1, 2)
    if len(cut) and len(d):
        lo, hi = np.minimum(i, j), np.maximum(i, j)
        hit = np.isin(lo * n + hi, cut[:, 0] * n + cut[:, 1])
        w[hit], s[hit] = 0.0, 0.0
    live = (w != 0.0) | (s != 0.0)
    return SparseLinks(n, i[live], j[live], d[live], w[live], s[live])


def pairs_within(positions_m: np.ndarray, reach_m: float) -> np.ndarray:
    """(pairs, 2) node pairs ``i < j`` at most ``reach_m`` apart (one k-d tree)."""
    x = np.asarray(positions_m, dtype=float)
    if len(x) < 2:
        return np.zeros((0, 2), dtype=int)
    return cKDTree(x).query_pairs(reach_m, output_type="ndarray").astype(int)


def laplacian(net: SparseLinks) -> sp.csr_matrix:
    """Weighted Laplacian ``D - A`` (n, n) in CSR form."""
    n = net.n
    rows = np.concatenate([net.i, net.j, np.arange(n)])
    cols = np.concatenate([net.j, net.i, np.arange(n)])
    degree = np.bincount(net.i, net.weight, n) + np.bincount(net.j, net.weight, n)
    vals = np.concatenate([-net.weight, -net.weight, degree])
    return sp.csr_matrix((vals, (rows, cols)), shape=(n, n))


def dense_laplacian(net: SparseLinks) -> np.ndarray:
    """Weighted Laplacian ``D - A`` (n, n) as a dense array (for small networks)."""
    n = net.n
    flat = (np.bincount(net.i * n + net.j, net.weight, n * n)
            + np.bincount(net.j * n + net.i, net.weight, n * n))
    lap = -flat.reshape(n, n)
    lap[np.diag_indices(n)] = flat.reshape(n, n).sum(axis=1)
    return lap


def components(net: SparseLinks) -> np.ndarray:
    """Connected-component label (n,) of each node over the links of positive weight."""
    live = net.weight > 0
    adj = sp.csr_matrix((np.ones(int(live.sum())), (net.i[live], net.j[live])),
                        shape=(net.n, net.n))
    return connected_components(adj, directed=False)[1]


def lowest_eigenpairs(lap: sp.spmatrix | np.ndarray, k: int, v0: np.ndarray | None = None,
                      dense_max: int = DENSE_MAX_NODES) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` smallest eigenvalues (ascending) and unit eigenvectors of a Laplacian.

    Dense ``eigh`` up to ``dense_max`` nodes; above, ARPACK in shift-invert mode
    (``eigsh(sigma=-s)``, one sparse LU of ``L + s I`` with ``s`` a 1e-8 fraction of
    the largest degree, in a symmetric order without pivoting). Shift-invert was chosen
    over LOBPCG because the wanted eigenvalues are the smallest of a badly conditioned
    matrix (long strips have a tiny lambda_2 next to a much larger lambda_max):
    inverting maps them to the largest, well separated ones, so ARPACK converges in a
    few iterations without a preconditioner to tune, and clustered eigenvalues are
    resolved. ``v0`` (e.g. the previous call's Fiedler vector) warm-starts ARPACK.

    Parameters
    ----------
    lap : scipy.sparse.spmatrix or numpy.ndarray
        (n, n) symmetric Laplacian, n >= 2 (dense only up to ``dense_max`` nodes).
    k : int
        How many eigenpairs (clipped to n - 1 on the sparse path, to n on the dense one).
    v0 : numpy.ndarray, optional
        (n,) starting vector for ARPACK.
    dense_max : int
        Largest n solved densely.

    Returns
    -------
    values : numpy.ndarray
        (k,) eigenvalues, ascending.
    vectors : numpy.ndarray
        (n, k) unit eigenvectors, column per value.
    """
    n = lap.shape[0]
    if n <= dense_max:
        k = min(k, n)
        full = lap if isinstance(lap, np.ndarray) else lap.toarray()
        vals, vecs = scipy.linalg.eigh(full, subset_by_index=[0, k - 1])
        return vals, vecs
    k = min(k, n - 1)
    shift = 1e-8 * max(float(lap.diagonal().max()), 1e-300)
    start = None
    if v0 is not None and len(v0) == n and np.all(np.isfinite(v0)) and np.any(v0):
        start = v0 + 1.0 / np.sqrt(n)  # keep a component along the trivial eigenvector
    # L + s I is symmetric positive definite: a symmetric fill-reducing order and no
    # pivoting factor it in about half the time of SuperLU's defaults
    lu = splu((lap + shift * sp.identity(n, format="csr")).tocsc(), permc_spec="MMD_AT_PLUS_A",
              diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    inverse = LinearOperator((n, n), matvec=lu.solve, dtype=float)
    vals, vecs = eigsh(lap, k=k, sigma=-shift, which="LM", v0=start, OPinv=inverse)
    order = np.argsort(vals)
    return vals[order], vecs[:, order]


def algebraic_connectivity(net: SparseLinks, v0: np.ndarray | None = None) -> float:
    """lambda_2 of the network (clipped at 0; 0 when disconnected or n < 2)."""
    if net.n < 2 or components(net).max() > 0:
        return 0.0
    vals, _ = lowest_eigenpairs(laplacian(net), 2, v0)
    return max(float(vals[1]), 0.0)
