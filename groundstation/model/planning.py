"""One team's best response (the SDP with real-vehicle limits and a true-lambda_2 check)."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from groundstation.model.faults import NO_FAULTS, Faults
from groundstation.model.graph import DISCONNECTED, lambda2
from groundstation.model.links import LinkModel, pair_params, weight_matrix, weights_and_slopes
from groundstation.model.sdp import BestResponseSdp, Topology
from groundstation.model.spec import Limits
from groundstation.model.vocab import UpdateStatus

__all__ = ["DISCONNECTED", "Limits", "Planner", "Response", "team_optimal"]


@dataclass(frozen=True)
class Response:
    """Outcome of one best response.

    ``status``: "moved" (first solve accepted), "shrunk" (accepted after
    shrinking the step), "connecting" (the network is disconnected and the
    robots closed the gaps), "kept" (no acceptable step: positions unchanged,
    ``reason`` says why) or "frozen" (nobody may move).
    """

    positions_m: np.ndarray
    status: UpdateStatus
    reason: str
    lambda2_before: float
    lambda2_after: float
    sdp_alpha: float
    solve_ms: float
    solver_ms: float
    attempts: int


class Planner:
    """Best responses for any subset of robots, with one compiled SDP per topology.

    Parameters
    ----------
    team_index : numpy.ndarray
        (n,) team label of every robot of the mission.
    links : LinkModel
        Same-team and cross-team link laws.
    limits : Limits
        Separation, altitude bands and step bound.
    retries : int
        How many times a rejected step is halved and re-solved before keeping positions.
    edm : bool or str
        The SDP's EDM condition: "full" (True), "reduced" or "off" (False), see
        :class:`~groundstation.model.sdp.BestResponseSdp`.
    subspace : int
        0: the paper's full LMI; k > 0: the LMI on the k lowest eigenvectors only
        (see :class:`~groundstation.model.sdp.BestResponseSdp`).
    clock : callable
        Seconds for measuring ``solve_ms`` (injected; a duration, never a decision input).
    """

    #: Its answer depends on its inputs alone (no warm start, no state between calls), so a
    #: game may reuse the answer to a question asked before (:func:`~.game.play`).
    deterministic = True

    def __init__(self, team_index: np.ndarray, links: LinkModel, limits: Limits,
                 retries: int = 4, edm: bool | str = True,
                 clock: Callable[[], float] = time.perf_counter, subspace: int = 0) -> None:
        self.subspace = subspace
        self.clock = clock
        self.team_index = np.asarray(team_index, dtype=int)
        self.links = links
        self.limits = limits
        self.retries = retries
        self.edm = edm
        self._cache: dict[tuple, BestResponseSdp] = {}

    @property
    def compiled(self) -> int:
        """Number of distinct SDPs built so far."""
        return len(self._cache)

    def fresh(self) -> None:
        """Forget what the solver carried from earlier games (the compiled SDPs stay).

        cvxpy updates the Clarabel solver of the last solve with the new data, and its
        result depends, at the 1e-4 level, on what that solver solved before; a game
        starts from a fresh solver so that its outcome depends on its inputs alone, not
        on the games played before it by the same process (a study worker's earlier
        missions, simulate's earlier runs).
        """
        for sdp in self._cache.values():
            sdp.forget()

    def _sdp(self, keep: np.ndarray, movers: np.ndarray) -> BestResponseSdp:
        key = (tuple(keep), tuple(movers))
        if key not in self._cache:
            local = {int(g): i for i, g in enumerate(keep)}
            moving = tuple(local[int(g)] for g in movers)
            # every same-team pair with at least one mover: a mover must keep clear of a
            # still robot of its team (frozen, held) as of another mover
            team = self.team_index[keep]
            still = set(range(len(keep))) - set(moving)
            sep, sep2 = [], []
            for a, i in enumerate(moving):
                for j in (*moving[a + 1:], *sorted(still)):
                    if team[i] == team[j]:
                        sep.append((min(i, j), max(i, j)))
                        sep2.append(self.limits.min_separation_m[team[i]] ** 2)
            topo = Topology(len(keep), moving, tuple(sep), tuple(sep2))
            self._cache[key] = BestResponseSdp(topo, edm=self.edm, subspace=self.subspace)
        return self._cache[key]

    def best_response(self, positions_m: np.ndarray, movers: Iterable[int],
                      faults: Faults = NO_FAULTS) -> Response:
        """Move ``movers`` (global indices) to maximise lambda_2, others fixed.

        Parameters
        ----------
        positions_m : numpy.ndarray
            (n, 3) current positions of all robots.
        movers : iterable of int
            Robots this player controls.
        faults : Faults
            What is done to the network: ``frozen`` robots cannot move (GPS-spoofed) and
            stay in it; ``cut_links`` have weight 0 (jammed, or not heard); ``removed``
            robots are out of it (DoS, lost) and neither move nor link.

        Returns
        -------
        Response
            New positions (n, 3), the true lambda_2 before and after, timings.
        """
        t_start = self.clock()
        x = np.array(positions_m, dtype=float)
        gone, still = set(faults.removed), set(faults.frozen)
        cut = list(faults.cut_links)
        keep = np.array([i for i in range(len(x)) if i not in gone], dtype=int)
        move = np.array(sorted(int(m) for m in movers if int(m) not in gone | still), dtype=int)
        w_all, s_all = weights_and_slopes(x, self.team_index, self.links)
        for i, j in cut:
            w_all[i, j] = w_all[j, i] = s_all[i, j] = s_all[j, i] = 0.0
        w, s = w_all[np.ix_(keep, keep)], s_all[np.ix_(keep, keep)]
        lam0 = lambda2(w)

        def done(status: UpdateStatus, reason: str, xn: np.ndarray, lam: float, alpha: float,
                 solver_s: float, attempts: int) -> Response:
            ms = (self.clock() - t_start) * 1e3
            return Response(xn, status, reason, lam0, lam, alpha, ms, solver_s * 1e3, attempts)

        if len(move) == 0 or len(keep) < 2:
            return done(UpdateStatus.FROZEN, "no robot of this player can move", x, lam0,
                        float("nan"), 0.0, 0)
        connecting = lam0 < DISCONNECTED
        if connecting:
            s = self._bridge_slopes(w, s, x[keep], keep, cut)
        sdp = self._sdp(keep, move)
        bands = np.array([self.limits.altitude_m[t] for t in self.team_index[move]])
        solver_total, reason, alpha = 0.0, "", float("nan")
        for attempt in range(self.retries + 1):
            step = self.limits.max_step_m * 0.5**attempt
            status, disp, alpha, solver_s = sdp.solve(
                x[keep], w, s, np.full(len(move), step),
                bands[:, 0] - x[move, 2], bands[:, 1] - x[move, 2])
            solver_total += solver_s
            if disp is None:
                reason = f"solver status {status}"
                continue
            xn = self._project(x, move, disp, step, bands)
            bad = self._violation(xn, move, keep)
            if bad:
                reason = bad
                continue
            lam = lambda2(weight_matrix(xn, self.team_index, self.links), cut, gone)
            if lam < lam0 - 1e-12:
                reason = f"true lambda2 would drop ({lam0:.6g} -> {lam:.6g})"
                continue
            label = UpdateStatus.CONNECTING if connecting else (
                UpdateStatus.MOVED if attempt == 0 else UpdateStatus.SHRUNK)
            return done(label, "", xn, lam, alpha, solver_total, attempt + 1)
        return done(UpdateStatus.KEPT, reason, x, lam0, alpha, solver_total, self.retries + 1)

    def _bridge_slopes(self, w: np.ndarray, s: np.ndarray, x: np.ndarray, keep: np.ndarray,
                       cut: list[tuple[int, int]]) -> np.ndarray:
        """Attraction between components of a disconnected network.

        Beyond rho2 the link law is flat (slope 0), so the linearised SDP sees no
        gain in closing a gap. Pairs in different components get the law's
        steepest slope, ``-alpha / (rho2 - rho1)``, as if their link were about to
        form; cut (jammed) pairs stay cut.
        """
        n = len(keep)
        comp = _components(w > 0)
        rho1, rho2, alpha = pair_params(self.team_index[keep], self.links)
        bridge = comp[:, None] != comp[None, :]
        out = np.where(bridge, -alpha / (rho2 - rho1), s)
        local = {int(g): i for i, g in enumerate(keep)}
        for i, j in cut:
            if i in local and j in local:
                out[local[i], local[j]] = out[local[j], local[i]] = 0.0
        out[np.arange(n), np.arange(n)] = 0.0
        return out

    def _project(self, x: np.ndarray, move: np.ndarray, disp: np.ndarray, step: float,
                 bands: np.ndarray) -> np.ndarray:
        """Apply displacements, removing the solver's tolerance overshoot of bounds."""
        norms = np.linalg.norm(disp, axis=1)
        scale = np.where(norms > step, step / np.maximum(norms, 1e-300), 1.0)
        xn = x.copy()
        xn[move] = x[move] + disp * scale[:, None]
        xn[move, 2] = np.clip(xn[move, 2], bands[:, 0], bands[:, 1])
        return xn

    def _violation(self, xn: np.ndarray, move: np.ndarray, keep: np.ndarray) -> str:
        """Empty if true separations hold for every moved robot, else the reason."""
        teams = self.team_index
        for i in move:
            same = [j for j in keep if j != i and teams[j] == teams[i]]
            if not same:
                continue
            d = np.linalg.norm(xn[same] - xn[i], axis=1)
            k = int(np.argmin(d))
            if d[k] < self.limits.min_separation_m[teams[i]] - 1e-9:
                return f"robots {i} and {same[k]} would be {d[k]:.3f} m apart"
        return ""


def _components(adjacent: np.ndarray) -> np.ndarray:
    """Connected-component label of each node of a boolean adjacency (n, n)."""
    n = adjacent.shape[0]
    label = -np.ones(n, dtype=int)
    current = 0
    for start in range(n):
        if label[start] >= 0:
            continue
        stack = [start]
        label[start] = current
        while stack:
            i = stack.pop()
            for j in np.flatnonzero(adjacent[i]):
                if label[j] < 0:
                    label[j] = current
                    stack.append(j)
        current += 1
    return label


def team_optimal(planner: Planner, positions_m: np.ndarray, tolerance: float,
                 max_rounds: int = 60, removed: Iterable[int] = ()) -> tuple[np.ndarray, float]:
    """The centralized benchmark: every robot moves at once, iterated to a fixed point.

    Returns
    -------
    positions : numpy.ndarray
        (n, 3) final positions.
    lambda2 : float
        Their true lambda_2 (a local optimum of the non-convex problem).
    """
    x = np.array(positions_m, dtype=float)
    gone = list(removed)
    everyone = [i for i in range(len(x)) if i not in set(gone)]
    lam = lambda2(weight_matrix(x, planner.team_index, planner.links), removed=gone)
    for _ in range(max_rounds):
        r = planner.best_response(x, everyone, Faults(removed=gone))
        x = r.positions_m
        gain = (r.lambda2_after - lam) / max(lam, DISCONNECTED)
        lam = r.lambda2_after
        if r.status is UpdateStatus.KEPT or (r.status is not UpdateStatus.CONNECTING
                                             and gain <= tolerance):
            break
    return x, lam
