"""A first-order best response that scales: projected ascent on lambda_2, sparse throughout.

The SDP of :mod:`groundstation.model.planning` is exact for the linearised problem but
its cost grows like n^4 (25+25 robots: ~10 s, 50+50: out of memory). This planner
climbs the true lambda_2 instead: projected (bundle) supergradient steps with a
backtracking line search, each iterate inside the response's limits, each accepted
only if the true lambda_2 rises, so its :class:`Response` means what the SDP path's
does. Pairs are found once per response (k-d trees at the start: the same-team pairs
of the limits, the candidate links) and filtered by distance after; per inner step one
sparse Laplacian and at most one eigensolve (dense up to
:data:`~groundstation.model.sparse_graph.DENSE_MAX_NODES` nodes, none for a trial whose
Ritz bound already puts lambda_2 below the current value); memory linear in the links.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable

import numpy as np
from scipy.spatial import cKDTree

from groundstation.model import planning as _planning
from groundstation.model.blas import one_blas_thread
from groundstation.model.eigen_cluster import bundle_step, cluster_gradients
from groundstation.model.faults import NO_FAULTS, Faults
from groundstation.model.graph import DISCONNECTED
from groundstation.model.links import LinkModel
from groundstation.model.planning import Response
from groundstation.model.sparse_graph import (
    DENSE_MAX_NODES,
    SparseLinks,
    components,
    dense_laplacian,
    laplacian,
    lowest_eigenpairs,
    pairs_within,
    sparse_links,
)
from groundstation.model.spec import Limits
from groundstation.model.step_limits import Hold, StepLimits
from groundstation.model.vocab import UpdateStatus

__all__ = ["FirstOrderPlanner"]

log = logging.getLogger(__name__)

#: The inner budget by default: true-lambda_2 evaluations per response up to SMALL_NODES
#: robots in the network, and above (measured on 2 shared cores: 100+100 robots under
#: 100 ms, 1000+1000 under 1 s, benchmarks/scale.py).
SMALL_NODES = 500
SMALL_EVALS = 12
LARGE_EVALS = 8
#: A trial whose Ritz bound on lambda_2 (the current cluster's eigenvectors at the trial's
#: links) is below the current lambda_2 by more than this fraction is rejected without an
#: eigensolve (its true lambda_2 is below the bound; the margin covers rounding).
RITZ_MARGIN = 1e-9
#: Same-team pairs are found once per response, within their separation plus this many
#: step bounds at the start: the linear rows look 2 x 2 steps beyond the separation from
#: iterates up to one step (and rounding) from the start, so every look-up filters them.
PAIR_SLACK_STEPS = 6.5


class FirstOrderPlanner:
    """Best responses by projected supergradient ascent on the true lambda_2.

    Each response climbs from the start ``x0`` for up to ``max_evals`` true-lambda_2
    evaluations (one sparse eigensolve each):

    * Direction: the proximal bundle step
      (:func:`~groundstation.model.eigen_cluster.bundle_step`) on the first-order model
      of the ``cluster`` lowest non-trivial eigenvalues, cross terms included: the
      Fiedler gradient where lambda_2 is well separated, a direction raising the whole
      cluster where the eigenvalues are close or repeated (lambda_2 alone is not
      differentiable there). Subject, to first order, to every same-team separation and
      to keeping each link inside its law's rho2 (beyond it the weight drops to 0 at once,
      which the gradient cannot see). Each mover's step is scaled by its gradient's
      weakness (a diagonal preconditioner: steepest ascent in the movers' own step balls,
      so the ends of a strip move as its middle does), and the outward parts of the
      gradients of movers on their band's edge or ball's rim are removed.
    * Step: the scale ``t`` starts where the steepest mover would move ``max_step_m``;
      the trial is projected (:class:`~groundstation.model.step_limits.StepLimits`: the
      ball of ``max_step_m`` around ``x0``, the bands, the separation from every
      same-team robot, moving or still) and accepted if the true lambda_2 rises; then
      ``t`` grows by ``grow``, else it shrinks by ``shrink`` (backtracking).
    * Stop: the evaluations are spent, or the step moves no robot ``min_move_m``.

    So every iterate, and the answer, keeps the limits, and the answer's true lambda_2
    is never below the start's.

    Disconnected network ("connecting"): each mover heads for its nearest robot of
    another component (stopping at that pair's rho1), accepted if no component splits,
    the step halved up to ``retries`` times.

    Parameters
    ----------
    team_index, links, limits, retries
        As :class:`~groundstation.model.planning.Planner`'s.
    clock : callable, optional
        Seconds for ``solve_ms`` / ``solver_ms`` (injected; default: the SDP planner's).
    cluster : int
        Eigenvalues above the trivial one in the bundle (lambda_2 ... lambda_{cluster+1}).
    max_evals : int, optional
        True-lambda_2 evaluations per response (the inner budget; default
        :data:`SMALL_EVALS` up to :data:`SMALL_NODES` robots, :data:`LARGE_EVALS` above).
        A count, not a time, so that a game's outcome depends on its inputs alone.
    wall_budget_s : float, optional
        Seconds after which a response stops climbing and returns the best accepted iterate
        (an anytime bound for a planner on a clock: a plan after its slot is no plan; a
        drill's outcome depends on timing anyway). None (default): the count alone.
    grow, shrink : float
        Factors of ``t`` after an accepted and a rejected trial.
    min_move_m : float
        A trial moving no robot this far ends the ascent.
    precondition_max : float
        Largest factor by which the preconditioner lengthens a mover's step.
    """

    def __init__(self, team_index: np.ndarray, links: LinkModel, limits: Limits,
                 retries: int = 4, clock: Callable[[], float] | None = None,
                 cluster: int = 3, max_evals: int | None = None, grow: float = 2.0,
                 shrink: float = 0.3, min_move_m: float = 1e-3,
                 precondition_max: float = 1e6, wall_budget_s: float | None = None) -> None:
        self.team_index = np.asarray(team_index, dtype=int)
        self.links = links
        self.limits = limits
        self.retries = retries
        self.clock = clock if clock is not None else _planning.time.perf_counter
        self.cluster = cluster
        self.max_evals = max_evals
        self.grow = grow
        self.shrink = shrink
        self.min_move_m = min_move_m
        self.precondition_max = precondition_max
        self.wall_budget_s = wall_budget_s
        self._until = float("inf")  # clock() time at which the current response stops climbing
        self._warm: np.ndarray | None = None
        self._solver_s = 0.0

    def best_response(self, positions_m: np.ndarray, movers: Iterable[int],
                      faults: Faults = NO_FAULTS) -> Response:
        """Move ``movers`` (global indices) to raise lambda_2, others fixed.

        Same contract as :meth:`groundstation.model.planning.Planner.best_response`;
        ``sdp_alpha`` is NaN, ``solver_ms`` the eigensolver's time and ``attempts`` the
        true-lambda_2 evaluations made.
        """
        # the eigensolves call BLAS on small blocks (ARPACK's Ritz vectors, dense eigh up
        # to DENSE_MAX_NODES): with the cores shared, a second BLAS thread spins and made
        # a 2000-node eigensolve 3x slower (70 ms against 23 ms)
        with one_blas_thread():
            return self._respond(positions_m, movers, faults)

    def _respond(self, positions_m: np.ndarray, movers: Iterable[int],
                 faults: Faults) -> Response:
        t_start = self.clock()
        self._until = t_start + self.wall_budget_s if self.wall_budget_s else float("inf")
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
            values, vectors = self._eigen(net)
            lam0 = max(float(values[1]), 0.0)

        def done(status: UpdateStatus, reason: str, xn: np.ndarray, lam: float,
                 attempts: int) -> Response:
            ms = (self.clock() - t_start) * 1e3
            return Response(xn, status, reason, lam0, lam, float("nan"), ms,
                            self._solver_s * 1e3, attempts)

        if len(move) == 0 or len(keep) < 2:
            return done(UpdateStatus.FROZEN, "no robot of this player can move", x, lam0, 0)
        # same-team pairs found once: every iterate stays within max_step_m of x, and the
        # linear rows look up to 2 x 2 max_step_m beyond the separation
        lim = StepLimits.of(self.team_index, self.limits, keep, move).near(
            x, PAIR_SLACK_STEPS * self.limits.max_step_m)
        if n_comp > 1 or lam0 < DISCONNECTED:
            return self._connect(x, lim, labels, n_comp, teams, cut, local, done)
        xn, lam, evals, first_ok, reason = self._climb(x, lim, teams, cut, local[move],
                                                       net, values, vectors, lam0)
        if evals == 0 or lam <= lam0:
            return done(UpdateStatus.KEPT, reason or "zero first-order gradient", x, lam0, evals)
        label = UpdateStatus.MOVED if first_ok else UpdateStatus.SHRUNK
        return done(label, "", xn, lam, evals)

    # -- the ascent ----------------------------------------------------------------------

    def _climb(self, x0: np.ndarray, lim: StepLimits, teams: np.ndarray, cut: list,
               ml: np.ndarray, net: SparseLinks, values: np.ndarray, vectors: np.ndarray,
               lam0: float) -> tuple[np.ndarray, float, int, bool, str]:
        """Line-searched bundle ascent from ``x0``; (positions, lambda_2, evaluations, first
        trial accepted, last rejection)."""
        keep, move = lim.keep, lim.move
        radius = self.limits.max_step_m
        cur, lam = x0.copy(), lam0
        t: float | None = None
        evals, first_ok, reason, tries = 0, False, "", 0
        budget = self.max_evals if self.max_evals is not None else (
            SMALL_EVALS if len(keep) <= SMALL_NODES else LARGE_EVALS)
        # every pair that can link at an iterate, found once: the movers stay within
        # radius of x0, the others do not move
        reach = max(self.links.same_team.rho2_m, self.links.cross_team.rho2_m)
        candidates = pairs_within(x0[keep], reach + 2.0 * radius)
        while evals < budget and tries < 2 * budget and self.clock() < self._until:
            grads = cluster_gradients(cur[keep], net, vectors[:, 1:])[:, :, ml]
            self._tangent(grads, cur[move] - x0[move], cur[move, 2], lim.bands_m, radius)
            gaps = values[1:] - values[1]
            top = float(np.linalg.norm(grads[0, 0], axis=1).max())
            if not np.isfinite(top) or top <= 0.0:
                return cur, lam, evals, first_ok, reason or "zero first-order gradient"
            # steepest ascent in the movers' own step balls rather than in one Euclidean
            # ball: a mover's step scaled up by its gradient's weakness (up to
            # precondition_max), so the ends of a strip move as its middle does
            weak = np.linalg.norm(grads[0, 0], axis=1) / top
            scale = np.clip(1.0 / np.sqrt(np.maximum(weak, 1e-300)), 1.0,
                            np.sqrt(self.precondition_max))
            if t is None:
                t = radius / top
            near = lim.rows_near(x0, cur, 2.0 * radius, self._hold(net, keep, teams))
            moved_on = False
            while evals < budget and tries < 2 * budget and self.clock() < self._until:
                tries += 1
                free = t * float((np.linalg.norm(grads, axis=3).max(axis=(0, 1))
                                  * scale**2).max())
                if free < self.min_move_m:
                    return cur, lam, evals, first_ok, reason
                rows = near.within(min(free, 2.0 * radius))
                d = bundle_step(grads, gaps, t, rows, scale, (cur[move] - x0[move], radius))
                target = cur.copy()
                target[move] += d
                trial = lim.project(x0, cur, target, radius)
                step = float(np.linalg.norm(trial[move] - cur[move], axis=1).max())
                bad = lim.violation(x0, trial, radius)
                if step < self.min_move_m or bad:
                    reason = bad or "the limits leave no move"
                    t *= self.shrink
                    continue
                evals += 1
                new = sparse_links(trial[keep], teams, self.links, cut, candidates)
                bound = self._ritz_bound(new, vectors[:, 1:])
                if bound < lam * (1.0 - RITZ_MARGIN):  # lambda_2 <= bound: no eigensolve
                    reason = f"true lambda2 would drop ({lam:.6g} -> at most {bound:.6g})"
                    t *= self.shrink
                    continue
                vals, vecs = self._eigen(new)  # split: lambda_2 ~ 0, below lam
                lam_t = max(float(vals[1]), 0.0)
                if lam_t > lam:
                    first_ok = first_ok or evals == 1
                    cur, lam, net, values, vectors = trial, lam_t, new, vals, vecs
                    t *= self.grow
                    moved_on = True
                    break
                reason = f"true lambda2 would drop ({lam:.6g} -> {lam_t:.6g})"
                t *= self.shrink
            if not moved_on:
                break
        log.debug("first-order climb: %d evaluations, lambda2 %.6g -> %.6g", evals, lam0, lam)
        if evals == 0 and self.clock() >= self._until:
            reason = f"its time budget ({self.wall_budget_s:.3g} s) ran out before a trial"
        return cur, lam, evals, first_ok, reason

    def _hold(self, net: SparseLinks, keep: np.ndarray, teams: np.ndarray) -> Hold:
        """Every link, to be kept inside its law's rho2: beyond it the weight drops to 0 at
        once, which the gradient cannot see, and a lost link never raises lambda_2."""
        same = teams[net.i] == teams[net.j]
        rho2 = np.where(same, self.links.same_team.rho2_m, self.links.cross_team.rho2_m)
        return Hold(keep[net.i], keep[net.j], rho2 * (1.0 - 1e-3))

    @staticmethod
    def _tangent(grads: np.ndarray, offset: np.ndarray, z: np.ndarray, bands: np.ndarray,
                 radius: float) -> None:
        """Remove, in place, the gradients' components that an active band or step ball
        blocks: all vertical ones of a mover held at one altitude, and the outward part of
        each eigenvalue's gradient for a mover on its band's edge or its ball's rim."""
        low = z <= bands[:, 0] + 1e-12
        high = z >= bands[:, 1] - 1e-12
        grads[:, :, low & high, 2] = 0.0
        r = np.linalg.norm(offset, axis=1)
        rim = r >= radius * (1 - 1e-9)
        unit = offset[rim] / np.maximum(r[rim], 1e-300)[:, None]
        for j in range(grads.shape[0]):
            g = grads[j, j]
            gz = g[:, 2]
            gz[(low & (gz < 0)) | (high & (gz > 0))] = 0.0
            if np.any(rim):
                out = np.einsum("mi,mi->m", g[rim], unit)
                g[rim] -= np.maximum(out, 0.0)[:, None] * unit

    # -- eigen ---------------------------------------------------------------------------

    def _eigen(self, net: SparseLinks) -> tuple[np.ndarray, np.ndarray]:
        t0 = self.clock()
        lap = dense_laplacian(net) if net.n <= DENSE_MAX_NODES else laplacian(net)
        values, vectors = lowest_eigenpairs(lap, self.cluster + 1, self._warm)
        self._solver_s += self.clock() - t0
        self._warm = vectors[:, 1].copy()
        return values, vectors

    @staticmethod
    def _ritz_bound(net: SparseLinks, basis: np.ndarray) -> float:
        """An upper bound of lambda_2 of ``net``: the smallest eigenvalue of ``U^T L U``
        for ``basis`` ``U`` (n, K) orthonormal and orthogonal to the ones (Courant-Fischer:
        lambda_2 is the least Rayleigh quotient over vectors orthogonal to the ones)."""
        du = basis[net.i] - basis[net.j]
        block = (du * net.weight[:, None]).T @ du
        return float(np.linalg.eigvalsh(block)[0])

    def _lambda2(self, net: SparseLinks) -> float:
        if int(components(net).max()) > 0:
            return 0.0
        return max(float(self._eigen(net)[0][1]), 0.0)

    # -- a disconnected network ----------------------------------------------------------

    def _connect(self, x: np.ndarray, lim: StepLimits, labels: np.ndarray, n_comp: int,
                 teams: np.ndarray, cut: list, local: np.ndarray, done: Callable) -> Response:
        keep, move = lim.keep, lim.move
        unit, reach = self._bridge(x[keep], labels, local[move], teams)
        if not np.any(unit):
            return done(UpdateStatus.KEPT, "zero first-order gradient", x, 0.0, 1)
        reason = ""
        for attempt in range(self.retries + 1):
            step = self.limits.max_step_m * 0.5**attempt
            target = x.copy()
            target[move] += unit * np.minimum(reach, step)[:, None]
            xn = lim.project(x, x, target, step)
            bad = lim.violation(x, xn, step)
            if not bad and not np.any(xn[move] != x[move]):
                bad = "the limits leave no move"
            if bad:
                reason = bad
                continue
            new = sparse_links(xn[keep], teams, self.links, cut)
            new_comp = int(components(new).max()) + 1
            if new_comp > n_comp:
                reason = f"a component would split ({n_comp} -> {new_comp} components)"
                continue
            lam = 0.0 if new_comp > 1 else self._lambda2(new)
            return done(UpdateStatus.CONNECTING, "", xn, lam, attempt + 1)
        return done(UpdateStatus.KEPT, reason, x, 0.0, self.retries + 1)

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
