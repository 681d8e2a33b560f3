"""Weighted Laplacian of the two-layer network, lambda_2 and the Fiedler vector."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from groundstation.model.blas import one_blas_thread

#: lambda_2 below this counts as disconnected (relative gains are measured against it at least).
DISCONNECTED = 1e-9


def laplacian(adjacency: np.ndarray) -> np.ndarray:
    """Weighted Laplacian ``L = D - A`` of a symmetric adjacency (n, n)."""
    a = np.asarray(adjacency, dtype=float)
    a = a - np.diag(np.diag(a))
    return np.diag(a.sum(axis=1)) - a


def block_laplacian(a1: np.ndarray, a2: np.ndarray, b12: np.ndarray) -> np.ndarray:
    """The paper's block form (eq. `L`) of the two-layer Laplacian.

    Parameters
    ----------
    a1 : numpy.ndarray
        (n1, n1) adjacency inside layer 1.
    a2 : numpy.ndarray
        (n2, n2) adjacency inside layer 2.
    b12 : numpy.ndarray
        (n1, n2) cross-layer adjacency.

    Returns
    -------
    numpy.ndarray
        (n1 + n2, n1 + n2) matrix ``[[L1 + D1, -B12], [-B12^T, L2 + D2]]``.
    """
    b = np.asarray(b12, dtype=float)
    top = np.hstack([laplacian(a1) + np.diag(b.sum(axis=1)), -b])
    bottom = np.hstack([-b.T, laplacian(a2) + np.diag(b.sum(axis=0))])
    return np.vstack([top, bottom])


def fiedler(lap: np.ndarray) -> tuple[float, np.ndarray]:
    """Algebraic connectivity and a unit Fiedler vector of a Laplacian.

    Parameters
    ----------
    lap : numpy.ndarray
        (n, n) symmetric Laplacian, n >= 2.

    Returns
    -------
    lambda2 : float
        Second-smallest eigenvalue, clipped at 0 (it is 0 iff the graph is disconnected).
    u : numpy.ndarray
        (n,) unit eigenvector of ``lambda2``, orthogonal to the all-ones vector.
    """
    n = lap.shape[0]
    if n < 2:
        return 0.0, np.zeros(n)
    with one_blas_thread():  # a second thread only spins at these sizes (blas.py)
        vals, vecs = np.linalg.eigh(np.asarray(lap, dtype=float))
    return max(float(vals[1]), 0.0), vecs[:, 1]


def apply_faults(
    adjacency: np.ndarray,
    cut_links: Iterable[tuple[int, int]] = (),
    removed: Iterable[int] = (),
) -> tuple[np.ndarray, np.ndarray]:
    """Cut links and remove nodes.

    Parameters
    ----------
    adjacency : numpy.ndarray
        (n, n) weighted adjacency.
    cut_links : iterable of (int, int)
        Links whose weight is forced to 0 (jamming).
    removed : iterable of int
        Nodes taken out of the network (DoS): they and their links disappear.

    Returns
    -------
    adjacency : numpy.ndarray
        (m, m) adjacency of the remaining m = n - len(removed) nodes.
    keep : numpy.ndarray
        (m,) original indices of the remaining nodes, in order.
    """
    a = np.array(adjacency, dtype=float, copy=True)
    for i, j in cut_links:
        a[i, j] = a[j, i] = 0.0
    gone = set(int(r) for r in removed)
    keep = np.array([i for i in range(a.shape[0]) if i not in gone], dtype=int)
    return a[np.ix_(keep, keep)], keep


def lambda2(
    adjacency: np.ndarray,
    cut_links: Iterable[tuple[int, int]] = (),
    removed: Iterable[int] = (),
) -> float:
    """Algebraic connectivity of a network, after cutting links and removing nodes.

    The one place lambda_2 is computed: from positions, compose it with
    :func:`groundstation.model.links.weight_matrix` (or use ``GameSpec.lambda2``).

    Parameters
    ----------
    adjacency : numpy.ndarray
        (n, n) symmetric weighted adjacency.
    cut_links : iterable of (int, int)
        Links whose weight is forced to 0 (jamming, links nobody hears).
    removed : iterable of int
        Nodes taken out (DoS, lost): their rows and columns go away, so the value is
        lambda_2 of the remaining nodes, not 0.

    Returns
    -------
    float
        Second-smallest Laplacian eigenvalue of what remains, clipped at 0; 0 when
        fewer than two nodes remain.
    """
    a, _ = apply_faults(adjacency, cut_links, removed)
    return fiedler(laplacian(a))[0]
