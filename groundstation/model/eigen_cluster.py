"""Ascent directions for lambda_2 when the lowest eigenvalues cluster (pure, sparse).

lambda_2 is not differentiable where it is repeated, and where it is nearly repeated its
gradient is a poor guide: a step along the Fiedler vector's gradient alone raises lambda_2
until lambda_3 crosses it, then lambda_3 (now the lowest) is what the step lowered. The
standard remedy for the minimum of a few smooth functions (here the eigenvalues
``lambda_2 <= ... <= lambda_{K+1}``) is the proximal bundle step: maximise the smallest
linear model ``lambda_k + g_k . d`` minus ``|d|^2 / (2 t)``. Its dual is a QP over the
simplex of K weights, solved here exactly by enumerating the supports (K <= 5, so at most
31 tiny linear systems). Eigenvalues far above lambda_2 get weight 0 unless the step is
long enough to reach them; a simple, well separated lambda_2 gives the plain gradient.
"""

from __future__ import annotations

from itertools import combinations

import numpy as np

from groundstation.model.sparse_graph import SparseLinks

__all__ = ["bundle_direction", "eigen_gradients"]


def eigen_gradients(positions_m: np.ndarray, net: SparseLinks, vectors: np.ndarray) -> np.ndarray:
    """Gradients of the Rayleigh quotients ``u_k^T L(x) u_k`` with respect to the positions.

    For eigenvector ``u`` (unit), ``dlambda/dx_i = sum_j w'(d_ij) (u_i - u_j)^2 (x_i - x_j)
    / d_ij``: the eigenvalue's gradient where it is simple.

    Parameters
    ----------
    positions_m : numpy.ndarray
        (n, 3) positions of the network's nodes (local indices of ``net``).
    net : SparseLinks
        The network's links at ``positions_m``.
    vectors : numpy.ndarray
        (n, K) unit eigenvectors.

    Returns
    -------
    numpy.ndarray
        (K, n, 3) gradient of each eigenvalue, 1/m in eigenvalue units.
    """
    x = np.asarray(positions_m, dtype=float)
    u = np.asarray(vectors, dtype=float)
    n, k = u.shape
    du2 = (u[net.i] - u[net.j]) ** 2  # (E, K)
    coef = net.slope_per_m / np.maximum(net.distance_m, 1e-12)  # (E,)
    diff = x[net.i] - x[net.j]  # (E, 3)
    out = np.zeros((k, n, 3))
    for c in range(k):
        w = coef * du2[:, c]
        for axis in range(3):
            f = w * diff[:, axis]
            out[c, :, axis] = np.bincount(net.i, f, n) - np.bincount(net.j, f, n)
    return out


def bundle_direction(gaps: np.ndarray, gram: np.ndarray, t: float) -> np.ndarray:
    """Weights ``c`` (K,) of the proximal bundle step ``d = t sum_k c_k g_k``.

    ``c`` minimises ``t/2 c^T G c + c . gaps`` over the simplex (``G`` the Gram matrix of
    the gradients ``g_k``, ``gaps`` the eigenvalues' distances above lambda_2): the dual of
    maximising ``min_k (gaps_k + g_k . d) - |d|^2 / (2 t)``. With one eigenvalue, or gaps
    large against ``t |g|^2``, ``c = e_1`` (the Fiedler gradient); with a tight cluster
    it is the least-norm point of the gradients' hull, a direction raising all of them.

    Parameters
    ----------
    gaps : numpy.ndarray
        (K,) ``lambda_{k+1} - lambda_2`` (>= 0, first entry 0).
    gram : numpy.ndarray
        (K, K) ``g_k . g_l``.
    t : float
        Step scale (m^2 per eigenvalue unit), > 0.

    Returns
    -------
    numpy.ndarray
        (K,) non-negative weights summing to 1.
    """
    gaps = np.asarray(gaps, dtype=float)
    k = len(gaps)
    q = t * np.asarray(gram, dtype=float)
    best, best_c = np.inf, np.eye(k)[0]
    for size in range(1, k + 1):
        for support in combinations(range(k), size):
            s = list(support)
            c = _simplex_face(q[np.ix_(s, s)], gaps[s])
            if c is None or np.any(c < -1e-12):
                continue
            full = np.zeros(k)
            full[s] = np.maximum(c, 0.0)
            full /= full.sum()
            value = 0.5 * full @ q @ full + full @ gaps
            if value < best:
                best, best_c = value, full
    return best_c


def _simplex_face(q: np.ndarray, b: np.ndarray) -> np.ndarray | None:
    """Minimiser of ``c^T q c / 2 + b . c`` on ``sum c = 1`` (None if not unique)."""
    m = len(b)
    if m == 1:
        return np.ones(1)
    kkt = np.zeros((m + 1, m + 1))
    kkt[:m, :m] = q
    kkt[:m, m] = kkt[m, :m] = 1.0
    rhs = np.concatenate([-b, [1.0]])
    try:
        sol = np.linalg.solve(kkt, rhs)
    except np.linalg.LinAlgError:
        return None
    if not np.all(np.isfinite(sol)):
        return None
    return sol[:m]
