"""A robot held still (GPS-spoofed, frozen) must not stall its team: a mover keeps clear of
every robot of its own team, still or moving, so its steps are not rejected afterwards.

The reference is a small game written here from the paper's formulation, sharing nothing
with the planner but the mission: the link law, the linearised weights, ``V^T L V >=
alpha I`` on the complement of the all-ones vector, a step ball per mover, the UAV
altitude band, and the separation of every same-team pair with a mover linearised as
``||x_i - x_j||^2 + 2 (x_i - x_j)^T (dx_i - dx_j) >= d^2``; a step is taken when the true
lambda_2 does not fall and every true separation holds, else it is halved (4 times).
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest
from scipy.linalg import null_space

from groundstation.model.attacks import AttackKind
from groundstation.model.game import play
from groundstation.model.schedule import WORST, AttackSpec
from groundstation.study.generate import MissionShape, generate

#: The study mission the comparison is made on, and the persistent spoof's first update.
SEED, INDEX, SPOOF_FROM = 7, 3, 10
#: Our planner adds the EDM condition on Z and a 1e-5 displacement penalty, which the
#: reference lacks: both restrict or bend its steps a little, and an iterated game carries
#: the difference along. A game that plays the frozen team as before (steps rejected for
#: separation, the team kept) ended 31% below this reference; 3% is the bar.
GAME_TOLERANCE = 0.03


def law(d: np.ndarray, rho1: np.ndarray, rho2: np.ndarray, a: np.ndarray):
    """w and dw/dd of the paper's law, written out again."""
    inside = (d >= rho1) & (d <= rho2)
    e = np.exp(-a * (d - rho1) / (rho2 - rho1))
    w = np.where(d < rho1, 1.0, np.where(inside, e, 0.0))
    return w, np.where(inside, -a / (rho2 - rho1) * e, 0.0)


class Reference:
    """The game of a spec, played with the formulation of this module's docstring."""

    def __init__(self, spec) -> None:
        self.spec = spec
        self.team = spec.team_array
        same = self.team[:, None] == self.team[None, :]
        s, c = spec.links.same_team, spec.links.cross_team
        self.rho1 = np.where(same, s.rho1_m, c.rho1_m)
        self.rho2 = np.where(same, s.rho2_m, c.rho2_m)
        self.a = np.where(same, s.alpha, c.alpha)
        self.same = same

    def weights(self, x: np.ndarray):
        d = np.linalg.norm(x[:, None] - x[None], axis=2)
        w, slope = law(d, self.rho1, self.rho2, self.a)
        np.fill_diagonal(w, 0.0)
        return w, slope, d

    def lambda2(self, x: np.ndarray) -> float:
        w = self.weights(x)[0]
        return float(np.linalg.eigvalsh(np.diag(w.sum(1)) - w)[1])

    def separated(self, x: np.ndarray) -> bool:
        d = np.linalg.norm(x[:, None] - x[None], axis=2) + np.eye(len(x)) * 1e9
        need = np.array(self.spec.limits.min_separation_m)[self.team]
        return bool(np.all(d[self.same] >= np.broadcast_to(need[:, None], d.shape)[self.same]
                           - 1e-9))

    def respond(self, x: np.ndarray, movers: list[int], step: float) -> np.ndarray | None:
        n, lim = len(x), self.spec.limits
        w, slope, d = self.weights(x)
        col = {g: c for c, g in enumerate(movers)}
        D = cp.Variable((len(movers), 3))
        alpha = cp.Variable()

        def dx(i):
            return D[col[i]] if i in col else np.zeros(3)

        lap = np.diag(w.sum(1)) - w
        terms, cons = [], [cp.norm(D, 2, axis=1) <= step]
        for i in range(n):
            for j in range(i + 1, n):
                if i not in col and j not in col:
                    continue
                diff = x[i] - x[j]
                if slope[i, j] != 0.0:
                    dw = slope[i, j] * (diff / d[i, j]) @ (dx(i) - dx(j))
                    e = np.zeros((n, n))
                    e[i, i] = e[j, j] = 1.0
                    e[i, j] = e[j, i] = -1.0
                    terms.append(dw * e)
                if self.same[i, j]:
                    sep = lim.min_separation_m[self.team[i]]
                    cons.append(diff @ diff + 2 * diff @ (dx(i) - dx(j)) >= sep**2)
        for g, c in col.items():
            lo, hi = lim.altitude_m[self.team[g]]
            cons += [x[g, 2] + D[c, 2] >= lo, x[g, 2] + D[c, 2] <= hi]
        v = null_space(np.ones((1, n)))
        new = lap + sum(terms) if terms else lap
        cons.append(v.T @ new @ v - alpha * np.eye(n - 1) >> 0)
        cp.Problem(cp.Maximize(alpha), cons).solve(solver=cp.CLARABEL)
        if D.value is None:
            return None
        xn = x.copy()
        xn[movers] += D.value
        return xn

    def play(self, frozen_from: int, victim: int) -> float:
        x = self.spec.start_m.copy()
        for k in range(1, self.spec.updates + 1):
            t = self.spec.playing_team(k)
            if t is None:
                continue
            movers = [i for i in range(len(x)) if self.team[i] == t
                      and not (k >= frozen_from and i == victim)]
            before = self.lambda2(x)
            for attempt in range(5):
                xn = self.respond(x, movers, self.spec.limits.max_step_m * 0.5**attempt)
                if xn is not None and self.separated(xn) and self.lambda2(xn) >= before - 1e-12:
                    x = xn
                    break
        return self.lambda2(x)


@pytest.fixture(scope="module")
def spoofed():
    spec = generate(MissionShape(), SEED, INDEX)[1].game_spec().with_attacks(
        (AttackSpec(AttackKind.GPS, SPOOF_FROM, None, WORST),))
    return spec, play(spec, with_team_optimal=False)


def test_a_team_with_a_frozen_robot_plays_as_an_independent_game_does(spoofed):
    spec, ours = spoofed
    (victim,) = {a.target for a in ours.attacks}
    reference = Reference(spec).play(SPOOF_FROM, victim)
    assert ours.lambda2[-1] == pytest.approx(reference, rel=GAME_TOLERANCE), (
        ours.lambda2[-1], reference)


def test_no_step_is_refused_for_a_separation_the_solver_was_not_asked_to_keep(spoofed):
    spec, ours = spoofed
    for u in ours.updates:
        assert "apart" not in u.reason, (u.k, u.status, u.reason)
    # and what was accepted keeps every same-team pair apart, the frozen robot included
    ref = Reference(spec)
    assert all(ref.separated(u.positions_m) for u in ours.updates)
