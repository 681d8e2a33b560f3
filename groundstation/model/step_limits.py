"""The limits every iterate of a first-order best response keeps, in true geometry (pure).

A response starts from ``start`` (the positions when it was asked); each mover may end
anywhere in its ball of ``radius_m`` around its start, inside its team's altitude band,
and at least its team's minimum separation from EVERY other robot of its team still in
the network: movers, and robots of the team this response does not move (frozen ones
among them). Removed robots are out of the network and constrain nothing.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial import cKDTree

from groundstation.model.eigen_cluster import LinearRows
from groundstation.model.spec import Limits

__all__ = ["Hold", "NearRows", "SamePairs", "StepLimits"]

#: Push-apart sweeps of the separation projection before offending robots are put back.
PUSH_SWEEPS = 60


@dataclass(frozen=True)
class Hold:
    """Pairs (global indices ``a``, ``b``) a step should keep within ``within_m`` (pairs,)."""

    a: np.ndarray
    b: np.ndarray
    within_m: np.ndarray


@dataclass(frozen=True)
class SamePairs:
    """Same-team pairs (global indices ``a`` < ``b``, at least one a mover, sorted) closer
    than their separation ``sep_m`` plus ``slack_m`` at the positions ``origin_m`` (n, 3).

    Found once per response with a k-d tree: while every robot stays within ``e`` of its
    origin, every pair closer than ``sep + margin`` is among them if
    ``margin + 2 e <= slack_m``, so the limits only filter these by distance.
    """

    origin_m: np.ndarray
    a: np.ndarray
    b: np.ndarray
    sep_m: np.ndarray
    slack_m: float


@dataclass(frozen=True)
class NearRows:
    """The first-order rows around one iterate for a range of reaches (mover-local ``a``,
    ``b``, -1 for a robot that does not move): same-team pairs with their unit vectors,
    distances and separations, and the held pairs with theirs and their ``within_m``."""

    sep_a: np.ndarray
    sep_b: np.ndarray
    sep_unit: np.ndarray
    sep_dist_m: np.ndarray
    sep_m: np.ndarray
    hold_a: np.ndarray
    hold_b: np.ndarray
    hold_unit: np.ndarray
    hold_dist_m: np.ndarray
    within_m: np.ndarray

    def within(self, reach_m: float) -> LinearRows:
        """The rows a step of at most ``reach_m`` per mover can reach
        (:meth:`StepLimits.linear_rows`)."""
        s = self.sep_dist_m <= self.sep_m + 2.0 * reach_m
        h = self.hold_dist_m > self.within_m - 2.0 * reach_m
        return LinearRows(np.concatenate([self.sep_a[s], self.hold_a[h]]),
                          np.concatenate([self.sep_b[s], self.hold_b[h]]),
                          np.vstack([self.sep_unit[s], self.hold_unit[h]]),
                          np.concatenate([self.sep_m[s] * (1.0 + 2e-4) - self.sep_dist_m[s],
                                          self.hold_dist_m[h] - self.within_m[h]]))


@dataclass(frozen=True)
class StepLimits:
    """One response's limits: who moves, who is in the network, the bands.

    ``team_index`` (n,) of every robot, ``keep`` the global indices still in the network,
    ``move`` the movers (global indices, a subset of ``keep``), ``bands_m`` (movers, 2)
    their altitude bands; ``pairs`` the same-team pairs near the response's start
    (:meth:`near`), if found.
    """

    team_index: np.ndarray
    limits: Limits
    keep: np.ndarray
    move: np.ndarray
    bands_m: np.ndarray
    pairs: SamePairs | None = None

    @classmethod
    def of(cls, team_index: np.ndarray, limits: Limits, keep: np.ndarray,
           move: np.ndarray) -> StepLimits:
        """The limits for movers ``move`` among the robots ``keep``."""
        team_index = np.asarray(team_index, dtype=int)
        bands = np.array([limits.altitude_m[t] for t in team_index[move]],
                         dtype=float).reshape(-1, 2)
        return cls(team_index, limits, np.asarray(keep, dtype=int), np.asarray(move, dtype=int),
                   bands)

    def near(self, start: np.ndarray, slack_m: float) -> StepLimits:
        """These limits with the same-team pairs (at least one a mover) closer than their
        separation plus ``slack_m`` at ``start`` (n, 3) found once (:class:`SamePairs`).

        Later look-ups near ``start`` filter these pairs instead of building k-d trees; one
        farther from ``start`` than the slack allows builds them again (same pairs).
        """
        moving = np.zeros(len(start), dtype=bool)
        moving[self.move] = True
        a, b, sep = self._tree_pairs(start, moving, slack_m)
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        order = np.lexsort((hi, lo))
        origin = np.array(start, dtype=float)
        return replace(self, pairs=SamePairs(origin, lo[order], hi[order], sep[order],
                                             float(slack_m)))

    def close_pairs(self, xn: np.ndarray,
                    moving: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Same-team pairs (global indices) closer than their separation, at least one of
        the two flagged in ``moving`` (n,) bool; the other may be any robot of the team in
        the network, moving or not.

        Returns the pair columns ``a``, ``b`` and the team's separation per pair.
        """
        a, b, sep = self._pairs_within(xn, moving, 0.0)
        close = np.linalg.norm(xn[a] - xn[b], axis=1) < sep - 1e-9
        return a[close], b[close], sep[close]

    def project(self, start: np.ndarray, current: np.ndarray, target: np.ndarray,
                radius_m: float) -> np.ndarray:
        """``target`` (n, 3) made feasible: movers onto their ball of ``radius_m`` around
        ``start`` and their band, same-team pairs too close pushed apart (a still robot
        does not budge: its mover takes the whole push), and movers still too close put
        back where they are in ``current`` (a feasible iterate), until none is.
        """
        move, bands = self.move, self.bands_m
        mover = np.zeros(len(start), dtype=bool)
        mover[move] = True
        centre, lo, hi = start[move], bands[:, 0], bands[:, 1]

        def clip_movers(y: np.ndarray) -> np.ndarray:
            d = y - centre
            norms = np.linalg.norm(d, axis=1)
            scale = np.where(norms > radius_m, radius_m / np.maximum(norms, 1e-300), 1.0)
            y = centre + d * scale[:, None]
            y[:, 2] = np.clip(y[:, 2], lo, hi)
            return y

        xn = current.copy()
        ym = clip_movers(target[move])
        xn[move] = ym
        # every pair that can come closer than its separation: the movers stay in their
        # balls, so it is within sep + 2 radius_m with the movers at start (found once)
        n = len(xn)
        centres = current.copy()
        centres[move] = start[move]
        wa, wb, wsep = self._pairs_within(centres, mover, 2.0 * radius_m)
        both = mover[wa] & mover[wb]
        wsa = np.where(both, 0.5, np.where(mover[wa], 1.0, 0.0))
        wsb = np.where(both, 0.5, np.where(mover[wb], 1.0, 0.0))
        # the sweeps look at those within a margin, found again only when a mover has been
        # pushed farther than half of it since
        margin = 0.25 * float(max(self.limits.min_separation_m))

        def candidates() -> tuple:
            near = np.linalg.norm(xn[wa] - xn[wb], axis=1) <= wsep + margin
            return wa[near], wb[near], wsep[near], wsa[near], wsb[near], ym.copy()

        ca, cb, csep, sa, sb, anchor = candidates()
        axes = np.arange(3)
        for _ in range(PUSH_SWEEPS):
            if float(np.abs(ym - anchor).max(initial=0.0)) > margin / 2:
                ca, cb, csep, sa, sb, anchor = candidates()
            v = xn[ca] - xn[cb]
            d = np.linalg.norm(v, axis=1)
            hit = np.flatnonzero(d < csep - 1e-9)
            if not len(hit):
                break
            a, b, v, d = ca[hit], cb[hit], v[hit], d[hit]
            v = np.where(d[:, None] > 1e-12, v / np.maximum(d, 1e-12)[:, None], [1.0, 0.0, 0.0])
            gap = csep[hit] * (1.0 + 1e-4) - d
            # flat index 3 robot + axis: one scatter per end for the three axes
            push = (np.bincount((3 * a[:, None] + axes).ravel(),
                                ((gap * sa[hit])[:, None] * v).ravel(), 3 * n)
                    - np.bincount((3 * b[:, None] + axes).ravel(),
                                  ((gap * sb[hit])[:, None] * v).ravel(), 3 * n))
            ym = clip_movers(ym + push.reshape(n, 3)[move])
            xn[move] = ym
        moved = mover & np.any(xn != current, axis=1)
        while True:
            live = moved[wa] | moved[wb]
            a, b = wa[live], wb[live]
            close = np.linalg.norm(xn[a] - xn[b], axis=1) < wsep[live] - 1e-9
            if not np.any(close):
                return xn
            a, b = a[close], b[close]
            back = np.unique(np.concatenate([a[moved[a]], b[moved[b]]]))
            xn[back] = current[back]
            moved[back] = False

    def linear_rows(self, start: np.ndarray, current: np.ndarray, reach_m: float,
                    hold: Hold | None = None) -> LinearRows:
        """The limits to first order around ``current``, for a step of at most ``reach_m``
        per mover (rows that such a step cannot reach are left out).

        Separation: ``n_ab . (D_a - D_b) >= sep - d_ab`` (``n_ab`` the pair's unit vector):
        the distance is convex in the positions, so this first-order distance is a lower
        bound of the true one, and a step keeping the rows keeps the true separation.
        ``hold`` pairs: ``-n_ab . (D_a - D_b) >= d_ab - within`` (to first order no
        farther than ``within``). The step ball and the bands are not rows: the
        projection clips them exactly.
        """
        return self.rows_near(start, current, reach_m, hold).within(reach_m)

    def rows_near(self, start: np.ndarray, current: np.ndarray, reach_max_m: float,
                  hold: Hold | None = None) -> NearRows:
        """The rows of :meth:`linear_rows` for every reach up to ``reach_max_m`` at once
        (a line search's steps around one iterate): :meth:`NearRows.within` picks them."""
        move = self.move
        local = np.full(len(current), -1)
        local[move] = np.arange(len(move))
        mover = local >= 0
        pa, pb, sep = self._pairs_within(current, mover, 2.0 * reach_max_m)
        v = current[pa] - current[pb]
        dist = np.linalg.norm(v, axis=1)
        if hold is not None and len(hold.a):
            live = mover[hold.a] | mover[hold.b]
            ha, hb, within = hold.a[live], hold.b[live], hold.within_m[live]
        else:
            ha = hb = np.zeros(0, dtype=int)
            within = np.zeros(0)
        hv = current[ha] - current[hb]
        hd = np.linalg.norm(hv, axis=1)
        return NearRows(local[pa], local[pb], v / np.maximum(dist, 1e-12)[:, None], dist, sep,
                        local[ha], local[hb], -hv / np.maximum(hd, 1e-12)[:, None], hd, within)

    def _pairs_within(self, xn: np.ndarray, moving: np.ndarray,
                      margin: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Same-team pairs (at least one moving) closer than their separation + ``margin``:
        filtered from :attr:`pairs` where they are sure to hold them all, else from k-d
        trees."""
        c = self.pairs
        if c is not None and len(xn) == len(c.origin_m):
            keep = self.keep
            drift = float(np.sqrt(np.max(np.sum((xn[keep] - c.origin_m[keep]) ** 2, axis=1),
                                         initial=0.0)))
            mover = np.zeros(len(xn), dtype=bool)
            mover[self.move] = True
            if margin + 2.0 * drift <= c.slack_m and not np.any(moving & ~mover):
                hit = moving[c.a] | moving[c.b]
                a, b, sep = c.a[hit], c.b[hit], c.sep_m[hit]
                near = np.linalg.norm(xn[a] - xn[b], axis=1) <= sep + margin
                return a[near], b[near], sep[near]
        return self._tree_pairs(xn, moving, margin)

    def _tree_pairs(self, xn: np.ndarray, moving: np.ndarray,
                    margin: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`_pairs_within` from one k-d tree per team with a robot ``moving``."""
        out_a, out_b, out_s = [], [], []
        teams = self.team_index[self.keep]
        for t in np.unique(teams):
            sep = float(self.limits.min_separation_m[t])
            members = self.keep[teams == t]
            if sep <= 0 or len(members) < 2 or not np.any(moving[members]):
                continue
            pairs = cKDTree(xn[members]).query_pairs(sep + margin, output_type="ndarray")
            if not len(pairs):
                continue
            a, b = members[pairs[:, 0]], members[pairs[:, 1]]
            hit = moving[a] | moving[b]
            out_a.append(a[hit])
            out_b.append(b[hit])
            out_s.append(np.full(int(hit.sum()), sep))
        if not out_a:
            return np.zeros(0, dtype=int), np.zeros(0, dtype=int), np.zeros(0)
        return np.concatenate(out_a), np.concatenate(out_b), np.concatenate(out_s)

    def violation(self, start: np.ndarray, xn: np.ndarray, radius_m: float) -> str:
        """Empty if ``xn`` keeps every limit for the robots that moved from ``start``, else
        the first broken one."""
        move = self.move
        d = np.linalg.norm(xn[move] - start[move], axis=1)
        if np.any(d > radius_m * (1 + 1e-9)):
            k = int(np.argmax(d))
            return f"robot {move[k]} would move {d[k]:.3f} m"
        z = xn[move, 2]
        off = (d > 0) & ((z < self.bands_m[:, 0] - 1e-9) | (z > self.bands_m[:, 1] + 1e-9))
        if np.any(off):
            k = int(np.flatnonzero(off)[0])
            return f"robot {move[k]} would leave its altitude band ({z[k]:.3f} m)"
        moved = np.zeros(len(start), dtype=bool)
        moved[move[d > 0]] = True
        a, b, _ = self.close_pairs(xn, moved)
        if len(a):
            dd = float(np.linalg.norm(xn[a[0]] - xn[b[0]]))
            return f"robots {a[0]} and {b[0]} would be {dd:.3f} m apart"
        return ""
