"""Slow drift: a lie that grows too slowly for any one scan to see, caught by its
accumulated inconsistency with the radios (no I/O).

:func:`~groundstation.model.spoof_detection.flag_spoofing` judges each scan on its own, with
intervals ``K_SIGMA`` wide so that honest noise never crosses them: a fix dragged a few
centimetres per second stays inside them for most of a game. Here each link on the law's
slope gives a normalised squared residual ``z^2 = (d - r)^2 / var`` (``d`` the distance
between the fixes, ``r`` the law's range of the measured quality, ``var`` the range's
variance from the quality noise, both fixes' GNSS noise and the pair's slack, ``SLACK_SIGMAS``
of it),
whose mean over a robot's links is at most 1 for an honest robot (0.2 measured at rest: the
slack is a bound) and about ``1 + |lie|^2 cos^2 / var`` for a liar. A one-sided CUSUM per
robot (Page's test) adds ``mean z^2 - 1 - k`` at each fresh table (at most ``h / 3``: no one
table alarms) and raises an alarm once the sum reaches ``h``: a lie of 2 range sigmas is
caught after a few tables, whatever its speed, while honest noise, whose excess is below
``k``, drifts back to 0.

Two rules keep honest robots out:

- a robot already alarmed, and in each step the robot in the largest excess (then the next,
  as :func:`~groundstation.model.spoof_detection.flag_spoofing` peels its liars), lends no
  link to the others' means: one liar raises each honest neighbour's mean through one link
  only, and by less than its own;
- a scan in which more than a third of the judged robots are in excess, and more than one
  must be peeled to explain it, is no robot's lie (a whole team offset, a formation in
  motion, a radio law that does not fit; one large lie puts its neighbours in excess too,
  but peeling it alone explains them): it adds nothing, and the team-offset fit handles the
  first (:mod:`groundstation.model.team_offset`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from groundstation.model.links import LinkModel, distance_matrix, pair_params
from groundstation.model.spoof_detection import K_SIGMA, MIN_SLOPED_LINKS, _law_ranges, _link_quality

#: Excess of a robot's mean ``z^2`` over 1 ignored at each fresh table (the CUSUM's
#: reference): an honest robot's mean of m links is chi^2_m / m, above 2 with probability
#: 0.16 at m = 3 and 0.03 at m = 6.
DRIFT_K = 1.0
#: The CUSUM's threshold: at least 12 of excess (e.g. 3 fresh tables of a lie 1.6 range
#: sigmas off along its links) before an alarm.
DRIFT_H = 12.0
#: The CUSUM's ceiling: a lie that stops is forgotten after at most 3 fresh tables that
#: agree (a mean z^2 of at most 1 takes ``DRIFT_STEP_CAP`` off).
DRIFT_CAP = 24.0
#: The most one fresh table may add: no single scan (a fix late after a move, a table
#: racing its robot) raises an alarm by itself; it takes at least 3 tables.
DRIFT_STEP_CAP = DRIFT_H / 3.0
#: More than this share of the judged robots in excess at once is no one robot's lie.
CROWD_SHARE = 1.0 / 3.0
#: A pair's slack (the most it may have moved between its table and the fixes) counts as
#: this many standard deviations of range error: measured in calm case-study drills, the
#: mean z^2 of links with 0.2-1 m of slack exceeds that of links at rest by what 0.16 x slack
#: explains; at half the slack, moving robots are judged loosely, robots at rest sharply.
SLACK_SIGMAS = 2.0


def normalised_residuals(positions_m: np.ndarray, quality: np.ndarray, team_index: np.ndarray,
                         links: LinkModel, noise: float, fix_noise_m: float,
                         slack_m: np.ndarray | None = None, k_sigma: float = K_SIGMA
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per pair, the normalised squared residual of its link against the fixes.

    A pair counts where its mean heard quality (both directions, as
    :func:`~groundstation.model.spoof_detection.flag_spoofing`) lies ``k_sigma`` noise
    sigmas inside the law's slope at both ends: a fainter link is heard only when its noise
    lifted it, and a stronger one is clipped at 1, so their ranges are biased. A link at full
    quality within its noise still says "closer than the law's range at ``q - k_sigma``
    sigmas" (at most a little beyond rho1): it counts one-sided, ``z^2`` the squared excess
    of the fixes' distance beyond that over the fixes' variance and the slack, 0 within it,
    so a robot with few links on the slope (a thinly linked one) is judged by its strong
    links too.

    Parameters
    ----------
    positions_m : numpy.ndarray
        (n, 3) reported ENU fixes, metres.
    quality : numpy.ndarray
        (n, n) measured qualities, ``Q[i, j]`` heard by ``i`` from ``j``; 0 or NaN: not heard.
    team_index : numpy.ndarray
        (n,) team label of each robot.
    links : LinkModel
        Same-team and cross-team link laws.
    noise : float
        Standard deviation of one measured quality (> 0).
    fix_noise_m : float
        GNSS noise per axis of the fixes, metres.
    slack_m : numpy.ndarray, optional
        (n, n) metres each pair may have moved between its table and the fixes.
    k_sigma : float
        How far inside the slope a pair's quality must lie, in its noise sigmas.

    Returns
    -------
    z2, ranges_m, weights : numpy.ndarray
        Each (n, n), symmetric: ``z2`` NaN where a pair does not count; the law's ranges
        and ``1 / var`` of the links on the slope (0 elsewhere, full-quality links too).
    """
    x = np.asarray(positions_m, dtype=float)
    n = x.shape[0]
    q_in = np.asarray(quality, dtype=float)
    mean_q, count = _link_quality(np.where(np.isfinite(q_in), q_in, 0.0))
    rho1, rho2, alpha = pair_params(np.asarray(team_index), links)
    sigma = np.where(count > 0, noise / np.sqrt(np.maximum(count, 1)), 0.0)
    floor = np.exp(-alpha)  # the law's weight at rho2: the end of its slope
    finite = np.isfinite(x).all(axis=1)
    heard = (count > 0) & finite[:, None] & finite[None, :] & (mean_q - k_sigma * sigma > floor)
    np.fill_diagonal(heard, False)
    ok = heard & (mean_q + k_sigma * sigma < 1.0)  # on the slope: a range
    full = heard & ~ok  # at full quality within the noise: closer than the law's range there
    z2 = np.full((n, n), np.nan)
    rng = np.zeros((n, n))
    w = np.zeros((n, n))
    slack = np.zeros((n, n)) if slack_m is None else np.asarray(slack_m, dtype=float)
    pair = np.maximum(slack, slack.T)
    dist = distance_matrix(x)
    i, j = np.nonzero(ok)
    if i.size:
        q, s, r1, r2, a = (m[i, j] for m in (mean_q, sigma, rho1, rho2, alpha))
        r = _law_ranges(q, r1, r2, a)
        sd = s * (r2 - r1) / (a * q)  # the range's sigma through the law's slope at q
        var = sd**2 + 2.0 * fix_noise_m**2 + (pair[i, j] / SLACK_SIGMAS) ** 2
        z2[i, j] = (dist[i, j] - r) ** 2 / var
        rng[i, j], w[i, j] = r, 1.0 / var
    i, j = np.nonzero(full)
    if i.size:  # one-sided: only a fix pair farther apart than the range at q - k sigma
        q, s, r1, r2, a = (m[i, j] for m in (mean_q, sigma, rho1, rho2, alpha))
        most = _law_ranges(q - k_sigma * s, r1, r2, a)
        var = 2.0 * fix_noise_m**2 + (pair[i, j] / SLACK_SIGMAS) ** 2
        z2[i, j] = np.maximum(dist[i, j] - most, 0.0) ** 2 / var
    return z2, rng, w


@dataclass(frozen=True)
class DriftState:
    """What one CUSUM step found, per robot: ``mean_z2`` over its counted links (NaN:
    not judged), ``links`` how many, ``cusum`` the sum after the step; ``crowded`` True
    when the step added nothing because too many robots were in excess at once."""

    mean_z2: np.ndarray
    links: np.ndarray
    cusum: np.ndarray
    crowded: bool


class DriftCusum:
    """One-sided CUSUM of each robot's mean normalised residual (module docstring).

    Parameters
    ----------
    n : int
        Number of robots.
    k, h, cap : float
        Reference, threshold and ceiling of the sums.
    min_links : int
        A robot with fewer counted links is not judged.
    """

    def __init__(self, n: int, k: float = DRIFT_K, h: float = DRIFT_H, cap: float = DRIFT_CAP,
                 min_links: int = MIN_SLOPED_LINKS) -> None:
        if not (k > 0 and h > 0 and cap >= h):
            raise ValueError(f"drift CUSUM needs k > 0, h > 0 and cap >= h, got {k}, {h}, {cap}")
        self.k, self.h, self.cap, self.min_links = float(k), float(h), float(cap), int(min_links)
        self.sums = np.zeros(int(n))

    @property
    def alarmed(self) -> np.ndarray:
        """(n,) bool: robots whose sum has reached the threshold."""
        return self.sums >= self.h

    def step(self, z2: np.ndarray, fresh: np.ndarray, ignore: np.ndarray | None = None) -> DriftState:
        """Add one scan's evidence.

        ``z2`` (n, n) from :func:`normalised_residuals`; ``fresh`` (n,) robots whose table is
        new since their last step (only they add: a table seen twice is one measurement);
        ``ignore`` (n,) robots neither judged nor used (gone, no evidence).
        """
        n = self.sums.size
        use = np.ones(n, dtype=bool) if ignore is None else ~np.asarray(ignore, dtype=bool)
        alarmed = self.alarmed & use
        anchors = use & ~alarmed  # an alarmed robot lends no link to the others
        has = np.isfinite(z2) & anchors[None, :]
        z = np.where(has, z2, 0.0)
        total, count = z.sum(axis=1), has.sum(axis=1)  # per robot, over the anchors left
        mean = np.full(n, np.nan)
        links = np.zeros(n, dtype=int)
        ok = use & (count >= self.min_links)
        mean[ok], links[ok] = total[ok] / count[ok], count[ok]  # the alarmed: final here
        peeled = alarmed.copy()
        first = None  # robots in excess before any is peeled
        for _ in range(n):  # the worst robot in excess lends no link to the others either
            now = use & ~peeled & (count >= self.min_links)
            m = np.where(now, total / np.maximum(count, 1), -np.inf)
            over = now & (m - 1.0 > self.k)
            first = over if first is None else first
            if not over.any():
                break
            worst = int(np.argmax(np.where(over, m, -np.inf)))
            mean[worst], links[worst] = m[worst], count[worst]
            peeled[worst] = True
            total -= z[:, worst]  # its links leave every other robot's mean
            count -= has[:, worst]
        rest = use & ~peeled
        mean[rest] = np.where(count[rest] >= self.min_links,
                              total[rest] / np.maximum(count[rest], 1), np.nan)
        links[rest] = count[rest]
        judged = use & (links >= self.min_links) & np.isfinite(mean)
        crowded = bool(first.sum() > CROWD_SHARE * judged.sum()
                       and (peeled & ~self.alarmed).sum() >= 2)
        if not crowded:
            add = judged & np.asarray(fresh, dtype=bool)
            step = np.minimum(mean[add] - 1.0 - self.k, DRIFT_STEP_CAP)
            step[mean[add] <= 1.0] = -DRIFT_STEP_CAP  # no excess at all: agreeing, fast back
            self.sums[add] = np.clip(self.sums[add] + step, 0.0, self.cap)
        return DriftState(mean, links, self.sums.copy(), crowded)
