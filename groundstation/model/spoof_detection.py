"""Attack detectors from telemetry alone: GNSS fixes, neighbour tables, C2 liveness.

A planner knows each robot's reported fix (spoofable), the quality ``Q[i, j]`` receiver
``i`` measures from transmitter ``j`` (0 = not heard; Gaussian noise of standard deviation
``noise``, clipped to [0, 1]) and whether its C2 still answers. Between rho1 and rho2 the
link law is invertible, so a heard link is a range. Indices are rows of the positions.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares  # at import: never a stall mid-game

from groundstation.model.links import LinkModel, LinkParams, distance_matrix, pair_params
from groundstation.model.silence_detection import _pairs

K_SIGMA = 4.5  # half-width of a consistency interval in standard deviations (tail 7e-6)
MIN_SLOPED_LINKS = 3  # a robot with fewer heard sloped links is not judged for spoofing
MIN_DISAGREEING_LINKS = 2  # an honest neighbour of one liar disagrees on one link only
#: ... and of this share of its sloped links (rounded down) when it has many: a lie shows on
#: every link with a component along it (a third to all of them), while an honest robot with
#: 30-60 neighbours, as at 100 + 100, has a few whose fixes lag its table (measured: 2 of
#: 27-60 in attack-free drills); at 6 + 6 (at most 11 links) the share asks for 2 at most.
MIN_DISAGREEING_SHARE = 0.2
_REGULARISATION = 1e-6  # pull towards x0 of an under-determined multilateration


def law_range(quality: float, params: LinkParams) -> float:
    """Distance the link law gives for a link quality (its inverse, clipped).

    Parameters
    ----------
    quality : float
        Measured link quality; values at or above 1 give ``rho1_m``, values at or
        below ``exp(-alpha)`` (the law's value at rho2) give ``rho2_m``.
    params : LinkParams
        The link law; ``alpha`` must be positive (a flat law has no inverse).

    Returns
    -------
    float
        ``rho1 - (rho2 - rho1) ln(q) / alpha`` clipped to [rho1_m, rho2_m], metres.
    """
    if params.alpha <= 0.0:
        raise ValueError("a link law with alpha 0 is flat and has no inverse")
    q = float(quality)
    if q >= 1.0 or q <= 0.0:
        return float(params.rho1_m if q >= 1.0 else params.rho2_m)
    span = params.rho2_m - params.rho1_m
    d = params.rho1_m - span * np.log(q) / params.alpha
    return float(min(max(d, params.rho1_m), params.rho2_m))


def _law_ranges(quality: np.ndarray, rho1: np.ndarray, rho2: np.ndarray,
                alpha: np.ndarray) -> np.ndarray:
    """:func:`law_range` elementwise over arrays of qualities and per-link laws."""
    q = np.asarray(quality, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        d = rho1 - (rho2 - rho1) * np.log(np.where(q > 0.0, q, 1.0)) / alpha
    d = np.minimum(np.maximum(d, rho1), rho2)
    return np.where(q >= 1.0, rho1, np.where(q <= 0.0, rho2, d))


def range_interval(
    quality: float, params: LinkParams, noise: float, k: float = K_SIGMA
) -> tuple[float, float]:
    """Distances consistent with a measured quality within ``+- k * noise``.

    Parameters
    ----------
    quality : float
        Measured quality of a heard link, in (0, 1].
    params : LinkParams
        The link law.
    noise : float
        Standard deviation of the measured quality (absolute).
    k : float
        Half-width of the quality interval in standard deviations.

    Returns
    -------
    tuple of float
        ``(lo_m, hi_m)``: ``lo_m = law_range(q + k noise)``, or 0 when ``q + k noise``
        reaches 1 (a full-quality link only says "closer than rho1 + slack");
        ``hi_m = law_range(q - k noise)``, which is ``rho2_m`` when ``q - k noise``
        falls below the law's value at rho2 (a heard link is never beyond rho2).
    """
    q = float(quality)
    half = k * float(noise)
    lo = 0.0 if q + half >= 1.0 else law_range(q + half, params)
    hi = law_range(q - half, params)
    return lo, hi


def multilaterate(
    anchors_m: np.ndarray,
    ranges_m: np.ndarray,
    x0_m: np.ndarray,
    weights: np.ndarray | None = None,
) -> np.ndarray:
    """Weighted least-squares position from ranges to known anchors.

    Minimises ``sum_k w_k (||x - a_k|| - r_k)^2`` from ``x0_m`` (trust-region
    least squares). With fewer than 3 ranges the point is not determined; a tiny
    pull towards ``x0_m`` (weight 1e-6 of the mean range weight) is added so the
    answer is the point satisfying the ranges that lies closest to ``x0_m``: ``x0``
    moved as little as possible, and ``x0`` itself with no range at all. With 3
    ranges in 3-D the local solution on ``x0``'s side of the anchors' plane is given.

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
    if w.shape != r.shape or np.any(w < 0):
        raise ValueError("weights must be (m,) and non-negative")
    if r.size == 0 or not np.any(w > 0):
        return x0.copy()
    sw = np.sqrt(w)
    pull = np.sqrt(_REGULARISATION * float(w.mean())) if r.size < 3 else 0.0

    def residuals(x: np.ndarray) -> np.ndarray:
        res = sw * (np.linalg.norm(x[None, :] - a, axis=1) - r)
        return np.concatenate([res, pull * (x - x0)]) if pull else res

    start = x0.copy()
    if np.any(np.linalg.norm(a - x0[None, :], axis=1) < 1e-9):  # no gradient on an anchor
        start = start + 1e-6
    sol = least_squares(residuals, start, method="trf", x_scale=1.0, xtol=1e-14, ftol=1e-14,
                        gtol=1e-14, max_nfev=200)
    return sol.x


@dataclass(frozen=True)
class SpoofVerdict:
    """One robot whose GNSS fix disagrees with its radios.

    ``residual_m`` is the root-sum-square, over the robot's heard links, of how far
    the distance between the fixes lies outside the range interval of the link
    (0 for an agreeing link); ``threshold_m`` is what it was compared with;
    ``estimate_enu_m`` is its position multilaterated from the other robots' fixes;
    ``estimate_spread_m`` is its expected error, ``sqrt(trace((J^T W J)^-1))`` of the
    weighted ranges at the estimate (inf with fewer than 3 ranges: then the estimate is
    the fix moved as little as the ranges allow); ``ranges`` are ``(neighbour,
    range_m)`` of the sloped links used for it; ``disagreeing`` the neighbours whose
    link contradicts the fix.
    """

    index: int
    residual_m: float
    threshold_m: float
    estimate_enu_m: tuple[float, float, float]
    estimate_spread_m: float
    ranges: tuple[tuple[int, float], ...]
    disagreeing: tuple[int, ...]


def default_threshold_m(links: LinkModel, noise: float, fix_noise_m: float) -> float:
    """Default residual threshold of :func:`detect_spoofing`, metres.

    ``noise * max(span / alpha) + sqrt(2) * fix_noise_m``: one standard deviation of
    the range a quality error gives at the law's flattest slope at rho1 (``|dw/dd| =
    alpha / span`` there), over both laws, plus that of the distance between two
    fixes with ``fix_noise_m`` per axis. It is applied on top of the ``k_sigma``
    intervals, so honest data stays far below it.
    """
    spans = [p.rho2_m - p.rho1_m for p in (links.same_team, links.cross_team)]
    alphas = [max(p.alpha, 1e-12) for p in (links.same_team, links.cross_team)]
    return float(noise * max(s / a for s, a in zip(spans, alphas, strict=True))
                 + np.sqrt(2.0) * fix_noise_m)


def _spread_m(anchors_m: np.ndarray, weights: np.ndarray, x_m: np.ndarray) -> float:
    """Expected error of a multilaterated point: ``sqrt(trace((J^T W J)^-1))``."""
    if anchors_m.shape[0] < 3:
        return float("inf")
    d = x_m[None, :] - anchors_m
    u = d / np.maximum(np.linalg.norm(d, axis=1), 1e-12)[:, None]
    info = (u * weights[:, None]).T @ u
    if np.linalg.cond(info) > 1e12:
        return float("inf")
    return float(np.sqrt(np.trace(np.linalg.inv(info))))


def _link_quality(quality: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean heard quality of each pair over both directions (n, n) and how many heard it."""
    q = np.asarray(quality, dtype=float)
    heard = q > 0.0
    count = heard.astype(int) + heard.T.astype(int)
    total = np.where(heard, q, 0.0) + np.where(heard.T, q.T, 0.0)
    mean = np.divide(total, count, out=np.zeros_like(total), where=count > 0)
    np.fill_diagonal(mean, 0.0)
    np.fill_diagonal(count, 0)
    return mean, count


def detect_spoofing(
    positions_m: np.ndarray,
    quality: np.ndarray,
    team_index: np.ndarray,
    links: LinkModel,
    noise: float,
    threshold_m: float | None = None,
    ignore: Iterable[int] = (),
    fix_noise_m: float = 0.02,
    k_sigma: float = K_SIGMA,
    slack_m: np.ndarray | None = None,
) -> list[SpoofVerdict]:
    """Robots whose reported fix disagrees with the ranges their radios measure.

    Each heard link (the mean of ``Q[i, j]`` and ``Q[j, i]`` where both are heard,
    noise ``noise / sqrt(count)``) gives a range interval (:func:`range_interval`,
    ``k_sigma`` wide) widened by ``k_sigma * sqrt(2) * fix_noise_m``; a link
    disagrees by how far the distance between the two fixes lies outside it. A
    robot's residual is the root-sum-square of its links' disagreements. Robots with
    fewer than ``MIN_SLOPED_LINKS`` heard links below full quality are not judged.
    The judged robot with the largest residual above the threshold and at least
    ``max(MIN_DISAGREEING_LINKS, floor(MIN_DISAGREEING_SHARE * sloped links))`` disagreeing
    links is flagged, its links are dropped,
    and the rest is checked again: one liar makes each honest neighbour disagree on
    one link only, so it does not flag them. Unheard links are no evidence here
    (jamming and flooding silence links; see :func:`detect_jamming`).

    Parameters
    ----------
    positions_m : numpy.ndarray
        (n, 3) reported ENU fixes, metres.
    quality : numpy.ndarray
        (n, n) measured qualities, ``Q[i, j]`` heard by ``i`` from ``j``, 0 = not heard.
    team_index : numpy.ndarray
        (n,) team label of each robot.
    links : LinkModel
        Same-team and cross-team link laws.
    noise : float
        Standard deviation of a measured quality.
    threshold_m : float, optional
        Residual above which a robot is flagged; default :func:`default_threshold_m`.
    ignore : iterable of int
        Robots neither judged nor used (e.g. flooded ones).
    fix_noise_m : float
        GNSS noise per axis of the fixes (``teams.gnss_noise_m``).
    k_sigma : float
        Half-width of the quality and fix intervals in standard deviations.
    slack_m : numpy.ndarray, optional
        (n, n) metres by which each pair's interval is widened on top: how far the two
        may have moved between the fixes and the table they are compared with.

    Returns
    -------
    list of SpoofVerdict
        In the order flagged (largest residual first).
    """
    x = np.asarray(positions_m, dtype=float)
    n = x.shape[0]
    mean_q, count = _link_quality(quality)
    if mean_q.shape != (n, n):
        raise ValueError(f"quality must be ({n}, {n}), got {mean_q.shape}")
    thr = default_threshold_m(links, noise, fix_noise_m) if threshold_m is None else float(threshold_m)
    rho1, rho2, alpha = pair_params(np.asarray(team_index), links)
    dist = distance_matrix(x)
    slack = k_sigma * np.sqrt(2.0) * fix_noise_m + _pairs(slack_m, n)
    sigma = np.where(count > 0, noise / np.sqrt(np.maximum(count, 1)), 0.0)

    excess = np.zeros((n, n))
    sloped = np.zeros((n, n), dtype=bool)
    rng = np.zeros((n, n))
    range_w = np.zeros((n, n))
    iu, ju = np.nonzero(np.triu(count > 0, 1))  # every heard link at once (as range_interval)
    q, s, r1, r2, a = (m[iu, ju] for m in (mean_q, sigma, rho1, rho2, alpha))
    if np.any(a <= 0.0):
        raise ValueError("a link law with alpha 0 is flat and has no inverse")
    half = k_sigma * s
    lo = np.where(q + half >= 1.0, 0.0, _law_ranges(q + half, r1, r2, a))
    hi = _law_ranges(q - half, r1, r2, a)
    d, sl = dist[iu, ju], slack[iu, ju]
    e = np.maximum(np.maximum(lo - sl - d, d - hi - sl), 0.0)
    excess[iu, ju] = excess[ju, iu] = e
    on = (lo > 0.0) & (q > np.exp(-a))  # on the law's slope
    io, jo = iu[on], ju[on]
    sloped[io, jo] = sloped[jo, io] = True
    rng[io, jo] = rng[jo, io] = _law_ranges(q[on], r1[on], r2[on], a[on])
    sd = s[on] * (r2[on] - r1[on]) / (a[on] * q[on])
    range_w[io, jo] = range_w[jo, io] = 1.0 / (sd**2 + 2.0 * fix_noise_m**2 + 1e-12)

    active = np.ones(n, dtype=bool)
    for k in ignore:
        active[int(k)] = False
    verdicts: list[SpoofVerdict] = []
    while True:
        use = active[:, None] & active[None, :]
        n_sloped = (sloped & use).sum(axis=1)
        disagree = (excess > 0) & use
        rss = np.sqrt(np.where(use, excess**2, 0.0).sum(axis=1))
        need = np.maximum(MIN_DISAGREEING_LINKS, np.floor(MIN_DISAGREEING_SHARE * n_sloped))
        ok = active & (n_sloped >= MIN_SLOPED_LINKS) & (disagree.sum(axis=1) >= need)
        ok &= rss > thr
        if not ok.any():
            return verdicts
        i = int(np.argmax(np.where(ok, rss, -1.0)))
        nb = np.nonzero(sloped[i] & use[i])[0]
        est = multilaterate(x[nb], rng[i, nb], x[i], range_w[i, nb])
        spread = _spread_m(x[nb], range_w[i, nb], est)
        verdicts.append(SpoofVerdict(
            index=i,
            residual_m=float(rss[i]),
            threshold_m=thr,
            estimate_enu_m=(float(est[0]), float(est[1]), float(est[2])),
            estimate_spread_m=spread,
            ranges=tuple((int(j), float(rng[i, j])) for j in nb),
            disagreeing=tuple(int(j) for j in np.nonzero(disagree[i])[0]),
        ))
        active[i] = False
