"""Positions from ranges to known anchors, many at once (pure numpy, no per-point solver call).

:func:`multilaterate_batch` minimises, for each of ``b`` points independently,
``F(x) = sum_k w_k (||x - a_k|| - r_k)^2 (+ pull^2 ||x - x0||^2 with fewer than 3 ranges)``
by Levenberg-Marquardt on all points together: one ``(b, 3, 3)`` solve per iteration, the
points that have converged leaving the batch. :class:`MultilaterationCache` keeps the answers
by their exact inputs, so a point whose anchors, ranges, start and weights did not change
since the last call is not solved again.

Inputs that are not finite, weights below 0 and coordinates or ranges beyond ``ABSURD_M`` (no
local ENU frame is that wide) never raise: such a point is refused, its answer is its start,
and it is counted (``BatchResult.refused``, ``MultilaterationCache.refused``).
"""

from __future__ import annotations

import logging
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

log = logging.getLogger(__name__)

#: Metres beyond which a coordinate or a range is refused: 10,000 km, the size of a hemisphere.
ABSURD_M = 1e7
REGULARISATION = 1e-6  # pull towards x0 of an under-determined point, share of the mean weight
#: A point has converged when an accepted step moves it less than this share of its scale
#: (``1 + max |x0| + max range``): with double precision the distances themselves are only known
#: to ~1e-16 of it, so smaller steps are rounding.
STEP_TOL = 1e-12
MAX_ITERATIONS = 100
_MU_MAX = 1e16  # damping over the Hessian's scale beyond which no step helps: at rounding
_COST_ULPS = 64.0  # a predicted reduction this many roundings of the cost is below its noise
_ON_ANCHOR_M = 1e-9  # a start this close to an anchor has no gradient there: nudged


@dataclass(frozen=True)
class BatchResult:
    """What :func:`multilaterate_batch` found: ``x_m`` (b, 3) the positions, ``refused`` (b,)
    the points whose inputs were non-finite or absurd (their start given back),
    ``iterations`` (b,) the Levenberg-Marquardt iterations each took and ``spread_m`` (b,)
    each position's expected error, ``sqrt(trace((J^T W J)^-1))`` of its weighted ranges at
    it (inf with fewer than 3 ranges, a condition number above ``MAX_CONDITION`` or refused
    inputs)."""

    x_m: np.ndarray
    refused: np.ndarray
    iterations: np.ndarray
    spread_m: np.ndarray


def _cost(x: np.ndarray, a: np.ndarray, r: np.ndarray, w: np.ndarray, x0: np.ndarray,
          pull2: np.ndarray) -> np.ndarray:
    d = np.linalg.norm(x[:, None, :] - a, axis=2)
    return (w * (d - r) ** 2).sum(axis=1) + pull2 * ((x - x0) ** 2).sum(axis=1)


def _model(x: np.ndarray, a: np.ndarray, r: np.ndarray, w: np.ndarray, x0: np.ndarray,
           pull2: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Cost (b,), half its gradient (b, 3), the Hessian used (b, 3, 3) and the gradient's
    rounding floor (b,). The Hessian is the exact one (half of it: the range residuals'
    curvature included) where it is positive definite, so Newton converges quadratically
    near the minimum, where Gauss-Newton alone is linear when the ranges disagree; else
    Gauss-Newton's ``J^T W J`` (the path scipy's trust region takes far from it)."""
    diff = x[:, None, :] - a
    d = np.linalg.norm(diff, axis=2)
    dd = np.maximum(d, 1e-300)
    u = diff / dd[:, :, None]
    res = d - r
    cost = (w * res**2).sum(axis=1) + pull2 * ((x - x0) ** 2).sum(axis=1)
    grad = np.einsum("bm,bmi->bi", w * res, u) + pull2[:, None] * (x - x0)
    c = w * res / dd  # the curvature of ||x - a||: (I - u u^T) / d
    ut = np.swapaxes(u, 1, 2)
    gn = ut @ (w[:, :, None] * u) + pull2[:, None, None] * np.eye(3)
    full = gn - ut @ (c[:, :, None] * u) + c.sum(axis=1)[:, None, None] * np.eye(3)
    hess = np.where(_positive_definite(full)[:, None, None], full, gn)
    floor = 4.0 * np.finfo(float).eps * (w * (d + np.abs(r))).sum(axis=1)
    return cost, grad, hess, floor


def _positive_definite(h: np.ndarray) -> np.ndarray:
    """Whether each symmetric (b, 3, 3) matrix is positive definite (its leading minors)."""
    m1 = h[:, 0, 0]
    m2 = m1 * h[:, 1, 1] - h[:, 0, 1] * h[:, 1, 0]
    return (m1 > 0) & (m2 > 0) & (np.linalg.det(h) > 0)


def multilaterate_batch(
    anchors_m: np.ndarray,
    ranges_m: np.ndarray,
    x0_m: np.ndarray,
    weights: np.ndarray | None = None,
    valid: np.ndarray | None = None,
) -> BatchResult:
    """Weighted least-squares positions of ``b`` points from ranges to known anchors.

    Each point ``p`` minimises ``sum_k w_pk (||x - a_pk|| - r_pk)^2`` over its valid
    anchors, from ``x0_p``. With fewer than 3 valid ranges the point is not determined;
    a pull ``REGULARISATION * mean(w_p)`` times ``||x - x0_p||^2`` is added so the answer is
    the point satisfying the ranges that lies closest to ``x0_p`` (``x0_p`` itself with no
    range or no positive weight). With 3 ranges in 3-D the local solution on ``x0``'s side
    of the anchors' plane is given. Levenberg-Marquardt on the exact gradient, and the exact
    Hessian where it is positive definite (Newton's quadratic convergence near the minimum;
    Gauss-Newton's elsewhere): a point stops once its gradient is at its rounding floor, an
    accepted step is below ``STEP_TOL`` of its scale, no step lowers its cost (at the
    minimum to rounding), or after ``MAX_ITERATIONS``.

    Parameters
    ----------
    anchors_m : numpy.ndarray
        (b, m, 3) anchor positions, metres (rows of a point beyond its anchors: any value,
        marked False in ``valid``).
    ranges_m : numpy.ndarray
        (b, m) measured distances to the anchors, metres.
    x0_m : numpy.ndarray
        (b, 3) starting points (e.g. the reported fixes), metres.
    weights : numpy.ndarray, optional
        (b, m) non-negative weights, typically ``1 / sigma^2``; default all 1.
    valid : numpy.ndarray, optional
        (b, m) which anchors each point has; default all.

    Returns
    -------
    BatchResult
        Positions (b, 3), metres; which points were refused (a non-finite or negative input,
        or one beyond ``ABSURD_M``: the start given back), the iterations taken and the
        expected errors.
    """
    a = np.asarray(anchors_m, dtype=float)
    b = a.shape[0] if a.ndim == 3 else 0
    a = a.reshape(b, -1, 3)
    m = a.shape[1]
    r = np.asarray(ranges_m, dtype=float).reshape(b, m)
    x0 = np.asarray(x0_m, dtype=float).reshape(b, 3)
    w = np.ones((b, m)) if weights is None else np.asarray(weights, dtype=float).reshape(b, m)
    ok = np.ones((b, m), dtype=bool) if valid is None else np.asarray(valid, bool).reshape(b, m)
    with np.errstate(invalid="ignore"):
        bad = ok & ~((np.abs(a) <= ABSURD_M).all(axis=2) & (np.abs(r) <= ABSURD_M)
                     & (w >= 0) & np.isfinite(w))
        refused = bad.any(axis=1) | ~(np.abs(x0) <= ABSURD_M).all(axis=1)
    x = x0.copy()
    iters = np.zeros(b, dtype=int)
    use = ok & ~refused[:, None]
    w = np.where(use, w, 0.0)
    count = ok.sum(axis=1)
    solve = ~refused & (w > 0).any(axis=1)
    if not solve.any():
        return BatchResult(x, refused, iters, np.full(b, np.inf))
    idx = np.flatnonzero(solve)
    a, r, w, x0s = np.where(use[idx, :, None], a[idx], 0.0), np.where(use[idx], r[idx], 0.0), \
        w[idx], x[idx]
    mean_w = w.sum(axis=1) / np.maximum(count[idx], 1)
    pull2 = np.where(count[idx] < 3, REGULARISATION * mean_w, 0.0)
    xs = x0s.copy()
    near = ((np.linalg.norm(xs[:, None, :] - a, axis=2) < _ON_ANCHOR_M) & (w > 0)).any(axis=1)
    xs[near] += 1e-6  # no gradient on an anchor
    scale = 1.0 + np.abs(xs).max(axis=1) + np.abs(r).max(axis=1)
    cost, grad, hess, floor = _model(xs, a, r, w, x0s, pull2)
    size = np.maximum(np.abs(np.einsum("bii->b", hess)) / 3.0, 1e-300)  # the Hessian's scale
    mu = 1e-3 * size
    nu = np.full(idx.size, 2.0)
    live = np.flatnonzero(np.linalg.norm(grad, axis=1) > floor)
    for _ in range(MAX_ITERATIONS):
        if live.size == 0:
            break
        iters[idx[live]] += 1
        g, hl = grad[live], hess[live]
        with np.errstate(all="ignore"):  # a singular damped Hessian: a non-finite step, refused
            step = -np.linalg.solve(hl + mu[live, None, None] * np.eye(3), g[:, :, None])[:, :, 0]
        trial = xs[live] + step
        new = _cost(trial, a[live], r[live], w[live], x0s[live], pull2[live])
        # the model's predicted reduction: not positive where H + mu I is not positive
        # definite, and the step is refused (more damping) however the cost moved
        pred = -(2.0 * (step * g).sum(axis=1) + np.einsum("bi,bij,bj->b", step, hl, step))
        # near the minimum the reduction is below the cost's rounding: there the quadratic
        # model is exact and its step is taken on the model's word
        tiny = pred <= _COST_ULPS * np.finfo(float).eps * cost[live]
        better = ((new < cost[live]) | tiny) & (pred > 0) & np.isfinite(new)
        rho = np.where(better, (cost[live] - new) / np.where(better, pred, 1.0), 0.0)
        small = np.linalg.norm(step, axis=1) <= STEP_TOL * scale[live]
        acc = live[better]
        if acc.size:
            xs[acc] = trial[better]
            cost[acc], grad[acc], hess[acc], floor[acc] = _model(
                xs[acc], a[acc], r[acc], w[acc], x0s[acc], pull2[acc])
            mu[acc] *= np.maximum(1.0 / 3.0, 1.0 - (2.0 * rho[better] - 1.0) ** 3)
            nu[acc] = 2.0
        rej = live[~better]
        mu[rej] *= nu[rej]
        nu[rej] *= 2.0
        flat = np.linalg.norm(grad[live], axis=1) <= floor[live]  # at the minimum to rounding
        done = flat | (better & small) | (~better & (small | (mu[live] > _MU_MAX * size[live])))
        live = live[~done]
    _same_side(xs, x0s, a, w)
    x[idx] = xs
    spread = np.full(b, np.inf)
    spread[idx] = _spreads_m(xs, a, w, count[idx])
    return BatchResult(x, refused, iters, spread)


def multilaterate(
    anchors_m: np.ndarray,
    ranges_m: np.ndarray,
    x0_m: np.ndarray,
    weights: np.ndarray | None = None,
) -> np.ndarray:
    """Weighted least-squares position from ranges to known anchors.

    Minimises ``sum_k w_k (||x - a_k|| - r_k)^2`` from ``x0_m`` (Levenberg-Marquardt,
    :func:`multilaterate_batch` of one point). With
    fewer than 3 ranges the point is not determined; a tiny pull towards ``x0_m`` (weight
    1e-6 of the mean range weight) is added so the answer is the point satisfying the
    ranges that lies closest to ``x0_m``: ``x0`` moved as little as possible, and ``x0``
    itself with no range at all. With 3 ranges in 3-D the local solution on ``x0``'s side
    of the anchors' plane is given. Non-finite, negative or absurd inputs (beyond
    ``ABSURD_M``) give ``x0`` back (logged), never an error.

    Parameters
    ----------
    anchors_m : numpy.ndarray
        (m, 3) anchor positions, metres.
    ranges_m : numpy.ndarray
        (m,) measured distances to the anchors, metres.
    x0_m : numpy.ndarray
        (3,) starting point (e.g. the reported fix), metres.
    weights : numpy.ndarray, optional
        (m,) non-negative weights, typically ``1 / sigma_k^2``; default all 1.

    Returns
    -------
    numpy.ndarray
        (3,) estimated position, metres.
    """
    a = np.asarray(anchors_m, dtype=float).reshape(-1, 3)
    r = np.asarray(ranges_m, dtype=float).reshape(-1)
    x0 = np.asarray(x0_m, dtype=float).reshape(3)
    if a.shape[0] != r.shape[0]:
        raise ValueError(f"{a.shape[0]} anchors but {r.shape[0]} ranges")
    w = np.ones_like(r) if weights is None else np.asarray(weights, dtype=float).reshape(-1)
    if w.shape != r.shape:
        raise ValueError(f"{w.size} weights for {r.size} ranges")
    res = multilaterate_batch(a[None], r[None], x0[None], w[None])
    if res.refused[0]:
        log.warning("multilateration refused: non-finite, negative or absurd inputs; "
                    "the start is given back")
    return res.x_m[0]


def _same_side(x: np.ndarray, x0: np.ndarray, a: np.ndarray, w: np.ndarray) -> None:
    """With exactly 3 ranges, reflect (in place) an answer that lies across the anchors'
    plane from its start: the mirror point has the same distances to all three, so the
    same cost, and the one on the start's side is the answer."""
    three = np.flatnonzero((w > 0).sum(axis=1) == 3)
    if three.size == 0:
        return
    pick = np.argsort(~(w[three] > 0), axis=1, kind="stable")[:, :3]  # the 3 used anchors
    p = np.take_along_axis(a[three], pick[:, :, None], axis=1)
    nrm = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    size = np.linalg.norm(nrm, axis=1)
    ok = size > 1e-12 * np.maximum(np.abs(p).max(axis=(1, 2)), 1.0) ** 2  # not collinear
    nrm = nrm / np.where(ok, size, 1.0)[:, None]
    side = ((x[three] - p[:, 0]) * nrm).sum(axis=1)
    side0 = ((x0[three] - p[:, 0]) * nrm).sum(axis=1)
    flip = ok & (side * side0 < 0)
    k = three[flip]
    x[k] -= 2.0 * side[flip, None] * nrm[flip]


#: A tuple of one point's inputs as :class:`MultilaterationCache` takes them: anchors (m, 3),
#: ranges (m,), start (3,) and weights (m,).
Problem = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


@dataclass
class MultilaterationCache:
    """Answers of :func:`multilaterate_batch` by their exact inputs (least recently used out
    beyond ``max_entries``), and counts of what it did: ``solved`` points, cache ``hits``,
    ``refused`` points (non-finite or absurd inputs)."""

    max_entries: int = 4096
    solved: int = 0
    hits: int = 0
    refused: int = 0
    _store: OrderedDict = field(default_factory=OrderedDict, repr=False)

    def solve(self, problems: Sequence[Problem]) -> list[tuple[np.ndarray, bool, float]]:
        """Each problem's ``(x (3,), refused, spread_m)`` (:class:`BatchResult`'s), the ones
        whose inputs are not in the cache solved in one :func:`multilaterate_batch`."""
        keys = [b"".join(np.ascontiguousarray(v, dtype=float).tobytes() for v in p)
                for p in problems]  # 5 m + 3 floats: the sizes are in the length
        out: list = [None] * len(problems)
        todo: dict[bytes, list[int]] = {}
        for k, key in enumerate(keys):
            hit = self._store.get(key)
            if hit is not None:
                self._store.move_to_end(key)
                out[k] = hit
                self.hits += 1
            else:
                todo.setdefault(key, []).append(k)
        if not todo:
            return out
        res = multilaterate_batch(*_pack([problems[ks[0]] for ks in todo.values()]))
        for p, (key, ks) in enumerate(todo.items()):
            ans = (res.x_m[p], bool(res.refused[p]), float(res.spread_m[p]))
            self._store[key] = ans
            for k in ks:
                out[k] = ans
            self.hits += len(ks) - 1
        self.solved += len(todo)
        self.refused += int(res.refused.sum())
        if res.refused.any():
            log.debug("multilateration refused %d of %d points (non-finite or absurd inputs)",
                      int(res.refused.sum()), len(todo))
        while len(self._store) > self.max_entries:
            self._store.popitem(last=False)
        return out


def _pack(problems: Sequence[Problem]) -> tuple[np.ndarray, ...]:
    """Points with different numbers of anchors as :func:`multilaterate_batch` takes them."""
    m = max((len(p[1]) for p in problems), default=0)
    b = len(problems)
    a, r, w = np.zeros((b, m, 3)), np.zeros((b, m)), np.zeros((b, m))
    x0, ok = np.zeros((b, 3)), np.zeros((b, m), dtype=bool)
    for k, (pa, pr, px, pw) in enumerate(problems):
        j = len(pr)
        a[k, :j], r[k, :j], w[k, :j], x0[k], ok[k, :j] = pa, pr, pw, px, True
    return a, r, x0, w, ok


#: A weighted ranges' information matrix worse conditioned than this pins no point down.
MAX_CONDITION = 1e12


def _spreads_m(x: np.ndarray, a: np.ndarray, w: np.ndarray, count: np.ndarray) -> np.ndarray:
    """``sqrt(trace((J^T W J)^-1))`` (b,) of points x (b, 3) with anchors a (b, m, 3) and
    weights w (b, m) (0 where not used); inf with fewer than 3 anchors or a condition number
    above ``MAX_CONDITION``."""
    out = np.full(x.shape[0], np.inf)
    d = x[:, None, :] - a
    u = d / np.maximum(np.linalg.norm(d, axis=2), 1e-12)[:, :, None]
    info = np.einsum("bm,bmi,bmj->bij", w, u, u)
    ok = (count >= 3) & np.isfinite(info).all(axis=(1, 2))
    if ok.any():
        lam = np.linalg.eigvalsh(info[ok])  # ascending; symmetric positive semi-definite
        good = (lam[:, 0] > 0) & (lam[:, -1] <= MAX_CONDITION * lam[:, 0])
        vals = np.full(lam.shape[0], np.inf)
        vals[good] = np.sqrt((1.0 / lam[good]).sum(axis=1))
        out[ok] = vals
    return out
