"""A whole team's common GNSS offset, from the radio ranges across teams (no I/O).

A counterfeit that reaches every receiver of a team moves each of its fixes by one common
offset. The team's own ranges stay consistent with its fixes, so robot by robot the lie is
unobservable (:func:`groundstation.model.spoof_detection.detect_spoofing` blames the robots
of the *other* team, whose cross-team links all disagree); team by team it is observable: the
fixes of team A minus those of the others should explain the cross-team link qualities, and a
common offset of A is one 3-vector fitted to them by weighted least squares. Only the relative
offset is observable (a common offset of every robot changes no range); which team's fixes
moved is for the planner to tell from its own vehicles' motion (:mod:`groundstation.planner.defence`).
Indices are rows of the positions; ``Q[i, j]`` is how well ``i`` hears ``j`` (0: not heard).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from groundstation.model.links import LinkModel, pair_params
from groundstation.model.spoof_detection import K_SIGMA, _law_ranges, _link_quality

#: Fewer sloped cross-team links do not determine (and check) a 3-vector.
MIN_OFFSET_LINKS = 6
#: The fitted offset must remove at least this share of the cross-team links' weighted squared
#: disagreement beyond the noise: a common offset removes nearly all of it (measured: 96-100%
#: under a team's drag), one liar's links are a few of many (an offset fitted to them removes
#: about their share and adds disagreement elsewhere).
EXPLAINED_SHARE = 0.9


@dataclass(frozen=True)
class TeamOffset:
    """The common offset of team ``team``'s fixes relative to the other teams' fixes.

    ``offset_enu_m``: the fixes of ``team`` minus where the cross-team ranges put them (the
    other teams' fixes taken as they are), metres; ``spread_m`` its expected error,
    ``sqrt(trace(cov))`` of the weighted fit (inf: the links do not pin it down);
    ``threshold_m`` the offset above which it is a finding: ``k_sigma`` standard deviations
    of the fit along the offset's direction, ``1 / sqrt(u' (J' W J) u)``, plus the floor;
    ``links`` the sloped cross-team links fitted;
    ``misfit_before`` and ``misfit_after`` the weighted squared disagreement of those links
    (sum of ``w (d - r)^2``, ``w = 1 / sigma^2``) without and with the offset.
    """

    team: int
    offset_enu_m: tuple[float, float, float]
    spread_m: float
    threshold_m: float
    links: int
    misfit_before: float
    misfit_after: float

    @property
    def offset_m(self) -> float:
        """Length of the offset, metres."""
        return float(np.linalg.norm(self.offset_enu_m))

    @property
    def explained(self) -> float:
        """Share of the disagreement beyond the noise (a misfit of one per link expected) that
        the offset removes beyond what fitting 3 numbers to noise removes (3), in [0, 1]; 0
        when there was none beyond the noise."""
        excess = self.misfit_before - self.links
        if excess <= 0.0:
            return 0.0
        removed = self.misfit_before - self.misfit_after - 3.0
        return float(min(max(removed / excess, 0.0), 1.0))

    @property
    def significant(self) -> bool:
        """Enough links, an offset above the threshold, and one that explains the ranges."""
        return (self.links >= MIN_OFFSET_LINKS and self.offset_m > self.threshold_m
                and self.explained >= EXPLAINED_SHARE)


def _cross_ranges(positions_m: np.ndarray, quality: np.ndarray, team_index: np.ndarray,
                  links: LinkModel, noise: float, team: int, fix_noise_m: float,
                  k_sigma: float, usable: np.ndarray | None, ignore: Iterable[int],
                  slack_m: np.ndarray | None) -> tuple[np.ndarray, ...]:
    """Rows ``i`` (in ``team``), ``j`` (not), ranges (m) and weights of the sloped cross links."""
    x = np.asarray(positions_m, dtype=float)
    n = x.shape[0]
    t = np.asarray(team_index)
    mean_q, count = _link_quality(quality)
    if mean_q.shape != (n, n):
        raise ValueError(f"quality must be ({n}, {n}), got {mean_q.shape}")
    rho1, rho2, alpha = pair_params(t, links)
    sigma = np.where(count > 0, noise / np.sqrt(np.maximum(count, 1)), 0.0)
    pick = (t[:, None] == team) & (t[None, :] != team) & (count > 0)
    if usable is not None:
        u = np.asarray(usable, dtype=bool)
        pick &= u | u.T
    for k in ignore:
        pick[int(k), :] = pick[:, int(k)] = False
    i, j = np.nonzero(pick)
    q, s, r1, r2, a = (m[i, j] for m in (mean_q, sigma, rho1, rho2, alpha))
    if np.any(a <= 0.0):
        raise ValueError("a link law with alpha 0 is flat and has no inverse")
    # on the law's slope by k_sigma noise sigmas at both ends: a weaker link is heard only when
    # its noise lifted it (clipped at 0, an unheard reading is no reading), so its range is short
    on = (q + k_sigma * s < 1.0) & (q - k_sigma * s > np.exp(-a))
    i, j, q, s, r1, r2, a = (v[on] for v in (i, j, q, s, r1, r2, a))
    ranges = _law_ranges(q, r1, r2, a)
    sd = s * (r2 - r1) / (a * q)
    slack = np.zeros(i.size) if slack_m is None else np.maximum(
        np.asarray(slack_m, dtype=float), np.asarray(slack_m, dtype=float).T)[i, j]
    return i, j, ranges, 1.0 / (sd**2 + 2.0 * fix_noise_m**2 + slack**2 + 1e-12)


def _gauss_newton(base: np.ndarray, r: np.ndarray, w: np.ndarray, steps: int = 50) -> np.ndarray:
    """``argmin_o sum w (||base - o|| - r)^2`` from 0 by Gauss-Newton with step halving (3
    unknowns: a few milliseconds less than a general solver per scan)."""

    def misfit(o: np.ndarray) -> float:
        return float((w * (np.linalg.norm(base - o[None, :], axis=1) - r) ** 2).sum())

    o, cost = np.zeros(3), misfit(np.zeros(3))
    for _ in range(steps):
        d = base - o[None, :]
        dist = np.maximum(np.linalg.norm(d, axis=1), 1e-12)
        jac = -d / dist[:, None]  # d||base - o|| / do
        res = dist - r
        try:
            step = np.linalg.solve((jac * w[:, None]).T @ jac, -(jac * w[:, None]).T @ res)
        except np.linalg.LinAlgError:
            break
        for _ in range(30):  # halve until the misfit does not grow
            if (new := misfit(o + step)) <= cost:
                break
            step = step / 2.0
        else:
            break
        o, cost = o + step, new
        if float(np.linalg.norm(step)) < 1e-9:
            break
    return o


def mirrored(f: TeamOffset, team: int) -> TeamOffset:
    """The offset of the other team of a two-team network relative to ``f``'s team.

    The fit of either team uses the same cross-team links with the same weights, so it is
    the same fit the other way round.

    Parameters
    ----------
    f : TeamOffset
        The fit of one team of two.
    team : int
        Label of the other team.

    Returns
    -------
    TeamOffset
        ``team``'s offset, ``-f.offset_enu_m``, with ``f``'s spread, threshold, links and
        misfits.
    """
    e, n, u = f.offset_enu_m
    return TeamOffset(int(team), (-e, -n, -u), f.spread_m, f.threshold_m, f.links,
                      f.misfit_before, f.misfit_after)


def estimate_team_offset(
    positions_m: np.ndarray,
    quality: np.ndarray,
    team_index: np.ndarray,
    links: LinkModel,
    noise: float,
    team: int,
    fix_noise_m: float = 0.02,
    floor_m: float = 0.0,
    k_sigma: float = K_SIGMA,
    usable: np.ndarray | None = None,
    ignore: Iterable[int] = (),
    slack_m: np.ndarray | None = None,
) -> TeamOffset:
    """Least-squares common offset of team ``team``'s fixes relative to the other teams'.

    Minimises ``sum w_ij (||x_i - o - x_j|| - r_ij)^2`` over the 3-vector ``o``, for ``i`` in
    ``team`` and ``j`` not, over the heard cross-team links on the law's slope (as
    :func:`~groundstation.model.spoof_detection.detect_spoofing` takes them: the mean of both
    directions, a quality ``k_sigma`` noise sigmas below 1 and above the law's value at rho2,
    which :func:`~groundstation.model.spoof_detection.detect_spoofing` asks of the quality
    itself only),
    ``r_ij`` the law's range and ``w_ij = 1 / (sd_ij^2 + 2 fix_noise_m^2 + slack_ij^2)``,
    ``sd_ij`` the range's standard deviation from the quality noise and ``slack_ij`` how far
    the pair may have moved between its table and the fixes. The offset moves the team as a whole
    (no rotation: a counterfeit shifts every receiver's solution alike).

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
    team : int
        Label of the team whose offset is fitted.
    fix_noise_m : float
        GNSS noise per axis of the fixes, metres.
    floor_m : float
        Metres added to ``k_sigma`` spreads in the threshold (what the fit's noise model
        leaves out, e.g. motion between the tables and the fixes).
    k_sigma : float
        Width of the slope test and of the threshold, in standard deviations.
    usable : numpy.ndarray, optional
        (n, n) bool: pairs that may be used (either direction); default all.
    ignore : iterable of int
        Robots neither fitted nor used (e.g. flooded or individually spoofed ones).
    slack_m : numpy.ndarray, optional
        (n, n) metres each pair may have moved since its table (the wider of both
        directions is taken), default 0.

    Returns
    -------
    TeamOffset
        With ``links`` below :data:`MIN_OFFSET_LINKS` the offset is zero and the spread
        infinite (nothing to fit).
    """
    x = np.asarray(positions_m, dtype=float)
    i, j, r, w = _cross_ranges(x, quality, team_index, links, noise, team, fix_noise_m,
                               k_sigma, usable, ignore, slack_m)
    m = int(r.size)
    base = x[i] - x[j]
    before = float((w * (np.linalg.norm(base, axis=1) - r) ** 2).sum()) if m else 0.0
    if m < MIN_OFFSET_LINKS:
        return TeamOffset(int(team), (0.0, 0.0, 0.0), float("inf"), float("inf"), m, before,
                          before)
    o = _gauss_newton(base, r, w)
    d = base - o[None, :]
    after = float((w * (np.linalg.norm(d, axis=1) - r) ** 2).sum())
    u = d / np.maximum(np.linalg.norm(d, axis=1), 1e-12)[:, None]
    info = (u * w[:, None]).T @ u
    if np.linalg.cond(info) > 1e12:
        return TeamOffset(int(team), (float(o[0]), float(o[1]), float(o[2])), float("inf"),
                          float("inf"), m, before, after)
    spread = float(np.sqrt(np.trace(np.linalg.inv(info))))
    # the test is along the offset: a strip of robots ranges poorly along itself, and an
    # offset across it is measured by every link
    norm = float(np.linalg.norm(o))
    along = spread if norm == 0.0 else float(1.0 / np.sqrt((o / norm) @ info @ (o / norm)))
    return TeamOffset(int(team), (float(o[0]), float(o[1]), float(o[2])), spread,
                      k_sigma * along + float(floor_m), m, before, after)
