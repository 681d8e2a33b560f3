"""Ascent steps for lambda_2 when the lowest eigenvalues cluster (pure, sparse).

lambda_2 is not differentiable where it is repeated, and where it is nearly repeated its
gradient is a poor guide: a step along the Fiedler vector's gradient alone raises lambda_2
until lambda_3 crosses it, and the rotation of a (nearly) repeated pair's eigenvectors can
undo what either eigenvalue's own gradient predicts. The first-order model that holds
there is the cluster's block ``diag(lambda) + [G_kl . D]`` of ``U^T L(x + D) U`` (``U``
the cluster's eigenvectors, :func:`cluster_gradients`), whose smallest eigenvalue is what
the SDP's LMI sees. :func:`bundle_step` maximises it minus ``|D|^2 / (2 t)`` (the
proximal bundle step), under linear rows (first-order separations, links kept inside
rho2): a simple, well separated lambda_2 gives its plain gradient, a cluster a step
that raises all of it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from groundstation.model.sparse_graph import SparseLinks

__all__ = ["LinearRows", "bundle_step", "cluster_gradients"]

#: Iterations of the accelerated projected gradient on the step's dual QP, and rounds
#: of growing its active rows.
DUAL_ITERATIONS = 15
ACTIVE_ROUNDS = 2
#: At most this many rows in the step's QP (the most violated ones).
MAX_ROWS = 300


@dataclass(frozen=True)
class LinearRows:
    """Linear constraints on a step ``D`` (movers, 3) of the movers.

    Row p: ``unit[p] . (D[a[p]] - D[b[p]]) >= need[p]`` with ``a``, ``b`` mover-local
    indices, -1 for a robot that does not move (its term is 0).
    """

    a: np.ndarray
    b: np.ndarray
    unit: np.ndarray
    need: np.ndarray


def cluster_gradients(positions_m: np.ndarray, net: SparseLinks,
                      vectors: np.ndarray) -> np.ndarray:
    """Gradients of ``u_k^T L(x) u_l`` with respect to the positions, every k, l.

    ``G_kl[i] = sum_j w'(d_ij) (u_ki - u_kj) (u_li - u_lj) (x_i - x_j) / d_ij``. The
    diagonal ones are the eigenvalues' gradients where they are simple; with the
    off-diagonal ones, ``diag(lambda) + [G_kl . D]`` is the cluster's block of
    ``U^T L(x + D) U`` to first order, whose smallest eigenvalue is lambda_2's
    first-order model even where the eigenvalues are (nearly) repeated.

    Parameters
    ----------
    positions_m : numpy.ndarray
        (n, 3) positions of the network's nodes (local indices of ``net``).
    net : SparseLinks
        The network's links at ``positions_m``.
    vectors : numpy.ndarray
        (n, K) orthonormal eigenvectors.

    Returns
    -------
    numpy.ndarray
        (K, K, n, 3), symmetric in the first two axes, eigenvalue units per metre.
    """
    x = np.asarray(positions_m, dtype=float)
    u = np.asarray(vectors, dtype=float)
    n, k = u.shape
    du = u[net.i] - u[net.j]  # (E, K)
    coef = net.slope_per_m / np.maximum(net.distance_m, 1e-12)  # (E,)
    diff = x[net.i] - x[net.j]  # (E, 3)
    out = np.zeros((k, k, n, 3))
    for p in range(k):
        for q in range(p, k):
            w = coef * du[:, p] * du[:, q]
            for axis in range(3):
                f = w * diff[:, axis]
                out[p, q, :, axis] = np.bincount(net.i, f, n) - np.bincount(net.j, f, n)
            out[q, p] = out[p, q]
    return out


def bundle_step(grads: np.ndarray, gaps: np.ndarray, t: float,
                rows: LinearRows | None = None, scale: np.ndarray | None = None,
                ball: tuple[np.ndarray, float] | None = None) -> np.ndarray:
    """The proximal bundle step on the cluster's first-order model, ``D`` (movers, 3).

    Maximises ``lambda_min(diag(gaps) + [G_kl . D]) - |D|^2 / (2 t)`` subject to
    ``rows``: a direction that raises every eigenvalue of the cluster, not only lambda_2's
    Rayleigh quotient (which a repeated eigenvalue's rotation undoes). Its dual is a QP in
    ``Y`` (K x K, positive semidefinite, trace 1) and one multiplier ``mu_p >= 0`` per row,
    ``min t/2 |G*(Y) + A^T mu|^2 + <diag(gaps), Y> - need . mu`` with
    ``D = t (G*(Y) + A^T mu)``, ``G*(Y) = sum_kl Y_kl G_kl``; solved by accelerated
    projected gradient (FISTA: eigenvalues of ``Y`` onto the simplex, ``mu`` clipped at 0).
    A well separated lambda_2 (large gaps against ``t |g|^2``) gives ``Y = e_1 e_1^T``,
    the plain gradient. Approximate when the iterations stop early: the caller checks the
    step in true geometry.

    Parameters
    ----------
    grads : numpy.ndarray
        (K, K, movers, 3) :func:`cluster_gradients` of the movers.
    gaps : numpy.ndarray
        (K,) eigenvalues above lambda_2 (first entry 0).
    t : float
        Step scale (m^2 per eigenvalue unit), > 0.
    rows : LinearRows, optional
        Constraints on ``D`` (e.g. first-order separations, links kept inside rho2).
    scale : numpy.ndarray, optional
        (movers,) metric: the proximal term is ``sum_i |D_i|^2 / (2 t scale_i^2)``, so
        mover i's step is ``scale_i^2`` times longer for the same pull (a diagonal
        preconditioner).
    ball : (numpy.ndarray, float), optional
        The movers' offsets (movers, 3) from their balls' centres and the radius: each
        step is clipped to its ball (before the rows are checked against it).

    Returns
    -------
    numpy.ndarray
        (movers, 3) step.
    """
    m = grads.shape[2]
    w = np.ones(m) if scale is None else np.asarray(scale, dtype=float)
    gaps = np.asarray(gaps, dtype=float)

    def clipped(d: np.ndarray) -> np.ndarray:
        if ball is None:
            return d
        offset, radius = ball
        y = offset + d
        r = np.linalg.norm(y, axis=1)
        return y * np.minimum(1.0, radius / np.maximum(r, 1e-300))[:, None] - offset

    # eigenvalues that lambda_2's own step cannot reach (a gap beyond the first-order
    # change of either, or of their coupling) leave the cluster: their weight in Y is 0
    plain = clipped(t * grads[0, 0] * (w**2)[:, None])
    change = np.abs(np.einsum("klmi,mi->kl", grads, plain))
    near = gaps <= change[0, 0] + np.diag(change) + 2.0 * change[0]
    near[0] = True
    k = int(near.sum())
    if k < len(gaps):
        order = np.flatnonzero(near)
        grads, gaps = grads[np.ix_(order, order)], gaps[order]
    # in the variable E = D / scale the metric is Euclidean
    flat = (grads * w[None, None, :, None]).reshape(k * k, m * 3)
    delta = np.diag(gaps)
    z = _dual(flat, None, delta.ravel(), t, k)
    d = clipped(t * (z @ flat).reshape(m, 3) * w[:, None])
    if rows is None or not len(rows.need):
        return d
    # active set: rows the free step breaks or nearly reaches, grown until it keeps them all
    active = np.zeros(len(rows.need), dtype=bool)
    for _ in range(ACTIVE_ROUNDS):
        short = rows.need - _apply(rows, d)
        span = max(float(np.linalg.norm(d, axis=1).max()), 1e-9)
        if not np.any(short[~active] > 1e-6 * span):
            break
        active |= short > -0.1 * span
        idx = np.flatnonzero(active)
        if len(idx) > MAX_ROWS:  # the most violated ones
            idx = idx[np.argsort(-short[idx])[:MAX_ROWS]]
        a, b = rows.a[idx], rows.b[idx]
        ia, ib = np.flatnonzero(a >= 0), np.flatnonzero(b >= 0)
        # A (rows, 3 movers) of the scaled variable: unit at a's columns, -unit at b's
        cols = np.concatenate([3 * a[ia][:, None] + np.arange(3), 3 * b[ib][:, None] + np.arange(3)])
        vals = np.concatenate([rows.unit[idx][ia] * w[a[ia], None],
                               -rows.unit[idx][ib] * w[b[ib], None]])
        rr = np.concatenate([np.repeat(ia, 3), np.repeat(ib, 3)])
        amat = sp.csr_matrix((vals.ravel(), (rr, cols.ravel())), shape=(len(idx), 3 * m))
        z = _dual(flat, amat, np.concatenate([delta.ravel(), -rows.need[idx]]), t, k)
        d = clipped(t * (z[:k * k] @ flat + amat.T @ z[k * k:]).reshape(m, 3) * w[:, None])
    return d


def _apply(rows: LinearRows, d: np.ndarray) -> np.ndarray:
    """``unit_p . (D_a - D_b)`` per row (a robot index -1 contributes 0)."""
    padded = np.vstack([d, np.zeros((1, 3))])  # index -1: the zero row
    return np.einsum("pi,pi->p", rows.unit, padded[rows.a] - padded[rows.b])


def _dual(flat: np.ndarray, amat: sp.csr_matrix | None, lin: np.ndarray, t: float,
          k: int) -> np.ndarray:
    """FISTA on the step's dual ``min t/2 z^T H z + lin . z`` over ``z = (vec Y, mu)``,
    ``Y`` in the spectraplex and ``mu >= 0``; ``H = B B^T`` with ``B = [G; A]``, formed
    once (K^2 + rows square), so each iteration is one small product."""
    kk = k * k
    if amat is None:
        hess = flat @ flat.T
    else:
        hess = np.empty((len(lin), len(lin)))
        hess[:kk, :kk] = flat @ flat.T
        fa = amat @ flat.T  # (rows, K^2)
        hess[kk:, :kk] = fa
        hess[:kk, kk:] = fa.T
        hess[kk:, kk:] = (amat @ amat.T).toarray()
    if k == 1 and amat is None:
        return np.ones(1)
    # Lipschitz constant of the gradient t H z: H's largest eigenvalue, bounded by its
    # largest absolute row sum (Gershgorin)
    lip = t * max(float(np.abs(hess).sum(axis=1).max()), 1e-300)
    z = np.zeros(len(lin))
    z[0] = 1.0  # Y = e_1 e_1^T: the Fiedler gradient
    z_prev, z_acc, theta = z.copy(), z.copy(), 1.0
    for _ in range(DUAL_ITERATIONS):
        z = z_acc - (t * (hess @ z_acc) + lin) / lip
        z[:kk] = _spectraplex(z[:kk].reshape(k, k)).ravel()
        z[kk:] = np.maximum(z[kk:], 0.0)
        theta_next = (1.0 + np.sqrt(1.0 + 4.0 * theta**2)) / 2.0
        z_acc = z + (theta - 1.0) / theta_next * (z - z_prev)
        if np.abs(z - z_prev).max() < 1e-8:
            break
        z_prev, theta = z, theta_next
    return z


def _spectraplex(y: np.ndarray) -> np.ndarray:
    """Projection of a symmetric matrix onto {Y >= 0, trace Y = 1}."""
    if y.shape == (1, 1):
        return np.ones((1, 1))
    if y.shape == (2, 2):  # closed form: eigenvalues mid +- r
        mid = (y[0, 0] + y[1, 1]) / 2.0
        r = float(np.hypot((y[0, 0] - y[1, 1]) / 2.0, (y[0, 1] + y[1, 0]) / 2.0))
        sym = (y + y.T) / 2.0
        if 2.0 * r >= 1.0:  # rank one: the top eigenvector's projector
            return (sym - (mid - r) * np.eye(2)) / (2.0 * r)
        return sym - (mid - 0.5) * np.eye(2)
    w, v = np.linalg.eigh((y + y.T) / 2.0)
    return (v * _simplex(w)) @ v.T


def _simplex(w: np.ndarray) -> np.ndarray:
    """Euclidean projection of a vector onto the probability simplex."""
    s = np.sort(w)[::-1]
    cum = np.cumsum(s) - 1.0
    idx = np.arange(1, len(w) + 1)
    r = idx[s - cum / idx > 0][-1]
    return np.maximum(w - cum[r - 1] / r, 0.0)
