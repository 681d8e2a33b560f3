"""A first-order best response that scales: projected ascent on lambda_2, sparse throughout.

The SDP of :mod:`groundstation.model.planning` is exact for the linearised problem but
its cost grows like n^4 (25+25 robots: ~10 s, 50+50: out of memory). This planner
takes one supergradient step on lambda_2 instead, projects it onto the same limits
and keeps the SDP path's true-lambda_2 acceptance, so its :class:`Response` means
the same thing. Cost: one k-d tree, one sparse Laplacian and a few sparse
eigensolves per attempt (memory linear in the number of links).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import numpy as np
from scipy.spatial import cKDTree

from groundstation.model import planning as _planning
from groundstation.model.faults import NO_FAULTS, Faults
from groundstation.model.graph import DISCONNECTED
from groundstation.model.links import LinkModel
from groundstation.model.planning import Response
from groundstation.model.sparse_graph import (
    SparseLinks,
    components,
    laplacian,
    lowest_eigenpairs,
    sparse_links,
)
from groundstation.model.spec import Limits
from groundstation.model.vocab import UpdateStatus

__all__ = ["FirstOrderPlanner"]

#: Push-apart sweeps of the separation projection before offending robots are reverted.
_PUSH_SWEEPS = 60


class FirstOrderPlanner:
    """Best responses by projected supergradient ascent on the true lambda_2.

    Direction: for robot i, ``g_i = sum_j w'(d_ij) (u_i - u_j)^2 (x_i - x_j) / d_ij`` with
    u the unit Fiedler vector. When the lowest non-trivial eigenvalues cluster (within
    ``cluster_gap`` relative to lambda_2, at most ``cluster_max`` of them) the squared
    differences are averaged over the cluster's eigenvectors: the gradient of the
    cluster's mean eigenvalue, which is smooth while the cluster stays apart from the
    rest of the spectrum (lambda_2 alone is not). Chosen over a max-min QP over the
    cluster's gradients because it needs no solver and the true-lambda_2 acceptance
    below already rejects a step that lowers the cluster's minimum.

    Step: each mover moves ``step`` metres along its own supergradient (the maximiser
    of the linearised lambda_2 over the movers' step balls, as the SDP's trust region
    is; scaling all by the largest gradient instead reached 4.1 rather than 5.6 on the
    case study in 20 updates), then the step is projected: each mover's
    displacement onto its ball of ``step``, its altitude onto its team's band, and
    same-team pairs closer than the minimum separation (found with a k-d tree) are
    pushed apart; movers still too close are put back. Accepted if true lambda_2 does
    not drop, else ``step`` is halved up to ``retries`` times, else positions are kept.

    Disconnected network ("connecting"): each mover heads for its nearest robot of
    another component (stopping at that pair's rho1), accepted if no component splits.

    Parameters
    ----------
    team_index, links, limits, retries
        As :class:`~groundstation.model.planning.Planner`'s (a rejected step is halved
        ``retries`` times before positions are kept).
    clock : callable, optional
        Seconds for ``solve_ms`` / ``solver_ms`` (injected; default: the SDP planner's).
    cluster_gap : float
        Relative gap under which eigenvalues count as one cluster with lambda_2.
    cluster_max : int
        Largest cluster considered.
    """

    def __init__(self, team_index: np.ndarray, links: LinkModel, limits: Limits,
                 retries: int = 4, clock: Callable[[], float] | None = None,
                 cluster_gap: float = 1e-3, cluster_max: int = 3) -> None:
        self.team_index = np.asarray(team_index, dtype=int)
        self.links = links
        self.limits = limits
        self.retries = retries
        self.clock = clock if clock is not None else _planning.time.perf_counter
        self.cluster_gap = cluster_gap
        self.cluster_max = cluster_max
        self._warm: np.ndarray | None = None
        self._solver_s = 0.0

    def best_response(self, positions_m: np.ndarray, movers: Iterable[int],
                      faults: Faults = NO_FAULTS) -> Response:
        """Move ``movers`` (global indices) to raise lambda_2, others fixed.

        Same contract as :meth:`groundstation.model.planning.Planner.best_response`;
        ``sdp_alpha`` is NaN and ``solver_ms`` the eigensolver's time.
        """
        t_start = self.clock()
        self._solver_s = 0.0
        x = np.array(positions_m, dtype=float)
        n = len(x)
        gone, still = set(faults.removed), set(faults.frozen)
        keep = np.array([i for i in range(n) if i not in gone], dtype=int)
        local = np.full(n, -1)
        local[keep] = np.arange(len(keep))
        cut = [(int(local[i]), int(local[j])) for i, j in faults.cut_links
               if local[int(i)] >= 0 and local[int(j)] >= 0]
        move = np.array(sorted({int(m) for m in movers} - gone - still), dtype=int)
        teams = self.team_index[keep]
        net = sparse_links(x[keep], teams, self.links, cut)
        labels = components(net) if len(keep) else np.zeros(0, dtype=int)
        n_comp = int(labels.max()) + 1 if len(keep) else 0
        values = vectors = None
        lam0 = 0.0
        if n_comp == 1 and len(keep) >= 2:
            values, vectors = self._eigen(net, self.cluster_max + 1)
            lam0 = max(float(values[1]), 0.0)

        def done(status: UpdateStatus, reason: str, xn: np.ndarray, lam: float,
                 attempts: int) -> Response:
            ms = (self.clock() - t_start) * 1e3
            return Response(xn, status, reason, lam0, lam, float("nan"), ms,
                            self._solver_s * 1e3, attempts)

        if len(move) == 0 or len(keep) < 2:
            return done(UpdateStatus.FROZEN, "no robot of this player can move", x, lam0, 0)
        connecting = n_comp > 1 or lam0 < DISCONNECTED
        ml = local[move]
        if connecting:
            unit, reach = self._bridge(x[keep], labels, ml, teams)
        else:
            unit, reach = self._ascent(x[keep], net, values, vectors, ml, teams)
        bands = np.array([self.limits.altitude_m[t] for t in self.team_index[move]], dtype=float)
        if not np.any(unit):
            return done(UpdateStatus.KEPT, "zero first-order gradient", x, lam0, 1)
        reason = ""
        for attempt in range(self.retries + 1):
            step = self.limits.max_step_m * 0.5**attempt
            disp = unit * np.minimum(reach, step)[:, None]
            xn = self._project(x, move, disp, step, bands, keep)
            bad = self._violation(x, xn, move, keep)
            if not bad and not np.any(xn[move] != x[move]):
                bad = "the limits leave no move"
            if bad:
                reason = bad
                continue
            new = sparse_links(xn[keep], teams, self.links, cut)
            if connecting:
                new_comp = int(components(new).max()) + 1
                if new_comp > n_comp:
                    reason = f"a component would split ({n_comp} -> {new_comp} components)"
                    continue
                lam = 0.0 if new_comp > 1 else self._lambda2(new)
            else:
                lam = self._lambda2(new)
                if lam < lam0 - 1e-12:
                    reason = f"true lambda2 would drop ({lam0:.6g} -> {lam:.6g})"
                    continue
            label = UpdateStatus.CONNECTING if connecting else (
                UpdateStatus.MOVED if attempt == 0 else UpdateStatus.SHRUNK)
            return done(label, "", xn, lam, attempt + 1)
        return done(UpdateStatus.KEPT, reason, x, lam0, self.retries + 1)

    # -- eigen ---------------------------------------------------------------------------

    def _eigen(self, net: SparseLinks, k: int) -> tuple[np.ndarray, np.ndarray]:
        t0 = self.clock()
        values, vectors = lowest_eigenpairs(laplacian(net), k, self._warm)
        self._solver_s += self.clock() - t0
        self._warm = vectors[:, 1].copy()
        return values, vectors

    def _lambda2(self, net: SparseLinks) -> float:
        if int(components(net).max()) > 0:
            return 0.0
        values, _ = self._eigen(net, 2)
        return max(float(values[1]), 0.0)

    # -- directions ----------------------------------------------------------------------

    def _ascent(self, xk: np.ndarray, net: SparseLinks, values: np.ndarray,
                vectors: np.ndarray, ml: np.ndarray,
                teams: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Unit supergradient direction of each mover (movers, 3), and its reach (movers,)."""
        lam = values[1]
        top = 1 + int(np.sum(values[1:] <= lam + self.cluster_gap * max(lam, DISCONNECTED)))
        u = vectors[:, 1:top]
        du2 = np.mean((u[net.i] - u[net.j]) ** 2, axis=1)
        diff = xk[net.i] - xk[net.j]
        coef = net.slope_per_m * du2 / np.maximum(net.distance_m, 1e-12)
        contrib = coef[:, None] * diff
        g = np.zeros_like(xk)
        np.add.at(g, net.i, contrib)
        np.add.at(g, net.j, -contrib)
        gm = g[ml]
        bands = np.array([self.limits.altitude_m[t] for t in teams[ml]], dtype=float)
        z = xk[ml, 2]
        out_low = (z <= bands[:, 0] + 1e-12) & (gm[:, 2] < 0)
        out_high = (z >= bands[:, 1] - 1e-12) & (gm[:, 2] > 0)
        gm[out_low | out_high, 2] = 0.0
        norms = np.linalg.norm(gm, axis=1)
        top_norm = float(norms.max())
        if top_norm <= 0.0 or not np.isfinite(top_norm):
            return np.zeros_like(gm), np.zeros(len(ml))
        live = norms > 1e-6 * top_norm
        unit = np.zeros_like(gm)
        unit[live] = gm[live] / norms[live, None]
        return unit, np.full(len(ml), np.inf)

    def _bridge(self, xk: np.ndarray, labels: np.ndarray, ml: np.ndarray,
                teams: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Unit directions toward each mover's nearest robot of another component."""
        tree = cKDTree(xk)
        k = min(len(xk), 32)
        _, idx = tree.query(xk[ml], k=k)
        idx = np.asarray(idx).reshape(len(ml), k)
        unit, reach = np.zeros((len(ml), 3)), np.zeros(len(ml))
        same_p, cross_p = self.links.same_team, self.links.cross_team
        for a, i in enumerate(ml):
            other = idx[a][labels[idx[a]] != labels[i]]
            if len(other):
                j = int(other[0])
            else:
                cand = np.flatnonzero(labels != labels[i])
                j = int(cand[np.argmin(np.linalg.norm(xk[cand] - xk[i], axis=1))])
            v = xk[j] - xk[i]
            low, high = self.limits.altitude_m[teams[i]]
            if low == high:
                v[2] = 0.0  # a team held at one altitude closes gaps horizontally
            d = float(np.linalg.norm(v))
            if d > 0:
                rho1 = same_p.rho1_m if teams[i] == teams[j] else cross_p.rho1_m
                unit[a], reach[a] = v / d, max(d - rho1, 0.0)
        return unit, reach

    # -- projection and checks -----------------------------------------------------------

    def _close_pairs(self, xn: np.ndarray, keep: np.ndarray,
                     moving: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Same-team pairs (global indices) closer than their separation, at least one moving.

        Returns the pair columns ``a``, ``b`` and the team's separation per pair.
        """
        out_a, out_b, out_s = [], [], []
        teams = self.team_index[keep]
        for t in np.unique(teams):
            sep = float(self.limits.min_separation_m[t])
            members = keep[teams == t]
            if sep <= 0 or len(members) < 2:
                continue
            pairs = cKDTree(xn[members]).query_pairs(sep, output_type="ndarray")
            if not len(pairs):
                continue
            a, b = members[pairs[:, 0]], members[pairs[:, 1]]
            d = np.linalg.norm(xn[a] - xn[b], axis=1)
            hit = (d < sep - 1e-9) & (moving[a] | moving[b])
            out_a.append(a[hit])
            out_b.append(b[hit])
            out_s.append(np.full(int(hit.sum()), sep))
        if not out_a:
            return np.zeros(0, dtype=int), np.zeros(0, dtype=int), np.zeros(0)
        return np.concatenate(out_a), np.concatenate(out_b), np.concatenate(out_s)

    def _project(self, x: np.ndarray, move: np.ndarray, disp: np.ndarray, step: float,
                 bands: np.ndarray, keep: np.ndarray) -> np.ndarray:
        """Apply the displacements, then project onto step balls, bands and separations."""
        mover = np.zeros(len(x), dtype=bool)
        mover[move] = True

        def clip(xn: np.ndarray) -> None:
            d = xn[move] - x[move]
            norms = np.linalg.norm(d, axis=1)
            scale = np.where(norms > step, step / np.maximum(norms, 1e-300), 1.0)
            xn[move] = x[move] + d * scale[:, None]
            xn[move, 2] = np.clip(xn[move, 2], bands[:, 0], bands[:, 1])

        xn = x.copy()
        xn[move] = x[move] + disp
        clip(xn)
        for _ in range(_PUSH_SWEEPS):
            a, b, sep = self._close_pairs(xn, keep, mover)
            if not len(a):
                return xn
            v = xn[a] - xn[b]
            d = np.linalg.norm(v, axis=1)
            v = np.where(d[:, None] > 1e-12, v / np.maximum(d, 1e-12)[:, None], [1.0, 0.0, 0.0])
            gap = sep * (1.0 + 1e-4) - d
            both = mover[a] & mover[b]
            share_a = np.where(both, 0.5, np.where(mover[a], 1.0, 0.0))
            share_b = np.where(both, 0.5, np.where(mover[b], 1.0, 0.0))
            push = np.zeros_like(xn)
            np.add.at(push, a, (gap * share_a)[:, None] * v)
            np.add.at(push, b, -(gap * share_b)[:, None] * v)
            xn[move] += push[move]
            clip(xn)
        moved = mover & np.any(xn != x, axis=1)
        while True:
            a, b, _ = self._close_pairs(xn, keep, moved)
            if not len(a):
                return xn
            back = np.unique(np.concatenate([a[moved[a]], b[moved[b]]]))
            xn[back] = x[back]
            moved[back] = False

    def _violation(self, x: np.ndarray, xn: np.ndarray, move: np.ndarray,
                   keep: np.ndarray) -> str:
        """Empty if every limit holds in the true geometry for the robots that moved."""
        d = np.linalg.norm(xn[move] - x[move], axis=1)
        if np.any(d > self.limits.max_step_m * (1 + 1e-9)):
            k = int(np.argmax(d))
            return f"robot {move[k]} would move {d[k]:.3f} m"
        moved = np.zeros(len(x), dtype=bool)
        moved[move[d > 0]] = True
        a, b, _ = self._close_pairs(xn, keep, moved)
        if len(a):
            dd = float(np.linalg.norm(xn[a[0]] - xn[b[0]]))
            return f"robots {a[0]} and {b[0]} would be {dd:.3f} m apart"
        return ""
