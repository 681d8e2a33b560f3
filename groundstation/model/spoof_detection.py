"""Attack detectors from telemetry alone: GNSS fixes, neighbour tables, C2 liveness.

A planner knows each robot's reported fix (spoofable), the quality ``Q[i, j]`` receiver
``i`` measures from transmitter ``j`` (0 = not heard; Gaussian noise of standard deviation
``noise``, clipped to [0, 1]) and whether its C2 still answers. Between rho1 and rho2 the
link law is invertible, so a heard link is a range. Indices are rows of the positions.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from groundstation.model.links import LinkModel, LinkParams, distance_matrix, pair_params
from groundstation.model.multilateration import MultilaterationCache
from groundstation.model.multilateration import multilaterate as multilaterate  # re-exported
from groundstation.model.silence_detection import _pairs

log = logging.getLogger(__name__)

K_SIGMA = 4.5  # half-width of a consistency interval in standard deviations (tail 7e-6)
MIN_SLOPED_LINKS = 3  # a robot with fewer heard sloped links is not judged for spoofing
MIN_DISAGREEING_LINKS = 2  # an honest neighbour of one liar disagrees on one link only
#: ... and of this share of its sloped links (rounded down) when it has many: a lie shows on
#: every link with a component along it (a third to all of them), while an honest robot with
#: 30-60 neighbours, as at 100 + 100, has a few whose fixes lag its table (measured: 2 of
#: 27-60 in attack-free drills); at 6 + 6 (at most 11 links) the share asks for 2 at most.
MIN_DISAGREEING_SHARE = 0.2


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


@dataclass(frozen=True)
class SpoofVerdict:
    """One robot whose GNSS fix disagrees with its radios.

    ``residual_m`` is the root-sum-square, over the robot's heard links, of how far
    the distance between the fixes lies outside the range interval of the link
    (0 for an agreeing link); ``threshold_m`` is what it was compared with;
    ``estimate_enu_m`` is its position multilaterated from the other robots' fixes;
    ``estimate_spread_m`` is its expected error, ``sqrt(trace((J^T W J)^-1))`` of the
    weighted ranges at the estimate (inf with fewer than 3 ranges: then the estimate is
    the fix moved as little as the ranges allow; inf too, and the estimate the fix, when
    its inputs were refused as non-finite or absurd); ``ranges`` are ``(neighbour,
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


@dataclass(frozen=True)
class Flagged:
    """A robot :func:`flag_spoofing` found, before :func:`locate` multilaterates it: its
    ``residual_m`` and ``threshold_m`` (as in :class:`SpoofVerdict`), its fix, and the
    ``neighbours`` of its sloped links with their fixes (``anchors_enu_m``, (m, 3)), law
    ranges (``ranges_m``, (m,)) and weights (``range_weights``, (m,), 1 / variance)."""

    index: int
    residual_m: float
    threshold_m: float
    fix_enu_m: np.ndarray
    neighbours: tuple[int, ...]
    anchors_enu_m: np.ndarray
    ranges_m: np.ndarray
    range_weights: np.ndarray
    disagreeing: tuple[int, ...]


def flag_spoofing(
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
) -> list[Flagged]:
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
    list of Flagged
        In the order flagged (largest residual first); :func:`locate` gives their
        verdicts (or call :func:`detect_spoofing` for both).
    """
    x = np.asarray(positions_m, dtype=float)
    n = x.shape[0]
    q_in = np.asarray(quality, dtype=float)
    mean_q, count = _link_quality(np.where(np.isfinite(q_in), q_in, 0.0))  # NaN: not heard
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

    active = np.isfinite(x).all(axis=1)  # a non-finite fix is neither judged nor used
    if not active.all():
        log.warning("spoof detection: %d non-finite fixes neither judged nor used",
                    int((~active).sum()))
    for k in ignore:
        active[int(k)] = False
    flagged: list[tuple[int, float, np.ndarray, tuple[int, ...]]] = []
    e2 = np.where(np.isnan(excess), 0.0, excess) ** 2  # NaN: a non-finite fix, inactive
    dis = e2 > 0
    # per robot, over the active others: sloped links, disagreeing links and squared
    # residuals, each kept as robots drop out (the sums as over the whole matrix)
    n_sloped = sloped[:, active].sum(axis=1)
    n_dis = dis[:, active].sum(axis=1)
    e2[:, ~active] = 0.0
    while True:
        rss = np.sqrt(e2.sum(axis=1))
        need = np.maximum(MIN_DISAGREEING_LINKS, np.floor(MIN_DISAGREEING_SHARE * n_sloped))
        ok = active & (n_sloped >= MIN_SLOPED_LINKS) & (n_dis >= need) & (rss > thr)
        if not ok.any():
            break
        i = int(np.argmax(np.where(ok, rss, -1.0)))
        flagged.append((i, float(rss[i]), np.nonzero(sloped[i] & active)[0],
                        tuple(np.nonzero(dis[i] & active)[0].tolist())))
        active[i] = False
        n_sloped -= sloped[:, i]
        n_dis -= dis[:, i]
        e2[:, i] = 0.0
    return [Flagged(index=i, residual_m=residual, threshold_m=thr, fix_enu_m=x[i].copy(),
                    neighbours=tuple(nb.tolist()), anchors_enu_m=x[nb],
                    ranges_m=rng[i, nb], range_weights=range_w[i, nb], disagreeing=disagreeing)
            for i, residual, nb, disagreeing in flagged]


def locate(flagged: Sequence[Sequence[Flagged]], cache: MultilaterationCache | None = None
           ) -> list[list[SpoofVerdict]]:
    """The verdicts of flagged robots, each multilaterated from its sloped links.

    Every robot of every list is solved in one batch
    (:func:`~groundstation.model.multilateration.multilaterate_batch`): the estimates do
    not steer who is flagged, so a log's steps can be flagged first and located together.

    Parameters
    ----------
    flagged : sequence of sequences of Flagged
        What :func:`flag_spoofing` returned, for one or more steps.
    cache : MultilaterationCache, optional
        Estimates kept by their exact inputs across calls; robots with the same inputs
        (here or at an earlier call) are solved once. Default: none kept (duplicates
        within the call are still solved once).

    Returns
    -------
    list of lists of SpoofVerdict
        One list per input list, in the same order.
    """
    flat = [f for step in flagged for f in step]
    found = (cache if cache is not None else MultilaterationCache()).solve(
        [(f.anchors_enu_m, f.ranges_m, f.fix_enu_m, f.range_weights) for f in flat])
    verdicts = iter([SpoofVerdict(
        index=f.index,
        residual_m=f.residual_m,
        threshold_m=f.threshold_m,
        estimate_enu_m=tuple(est.tolist()),
        estimate_spread_m=spread,
        ranges=tuple(zip(f.neighbours, f.ranges_m.tolist(), strict=True)),
        disagreeing=f.disagreeing,
    ) for f, (est, _, spread) in zip(flat, found, strict=True)])
    return [[next(verdicts) for _ in step] for step in flagged]


def detect_spoofing(positions_m: np.ndarray, quality: np.ndarray, team_index: np.ndarray,
                    links: LinkModel, noise: float, threshold_m: float | None = None,
                    ignore: Iterable[int] = (), fix_noise_m: float = 0.02,
                    k_sigma: float = K_SIGMA, slack_m: np.ndarray | None = None,
                    cache: MultilaterationCache | None = None) -> list[SpoofVerdict]:
    """Robots whose reported fix disagrees with the ranges their radios measure, each with
    its position multilaterated from the other robots' fixes: :func:`flag_spoofing`, then
    :func:`locate` (all of them in one batch; ``cache`` as there). Same parameters.

    Returns
    -------
    list of SpoofVerdict
        In the order flagged (largest residual first).
    """
    found = flag_spoofing(positions_m, quality, team_index, links, noise, threshold_m, ignore,
                          fix_noise_m, k_sigma, slack_m)
    return locate([found], cache)[0]
