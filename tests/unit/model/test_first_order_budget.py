"""The first-order response on a clock: a wall budget stops the climb at its best accepted
iterate (a plan within its slot), and without one the evaluation count alone decides."""

import numpy as np

from groundstation.model.first_order import FirstOrderPlanner
from groundstation.model.vocab import UpdateStatus
from tests.unit.model.test_first_order import LIMITS, LINKS, TEAMS, hand_laplacian

#: Three UAVs over three UGVs, weakly linked: every response can climb.
X = np.array([[0.0, 0.0, 3.0], [2.0, 0.6, 3.4], [4.0, 0.0, 2.6],
              [1.0, 3.5, 0.0], [3.0, 4.2, 0.0], [5.0, 3.5, 0.0]])


class Ticks:
    """A clock that advances ``dt`` seconds at every reading."""

    def __init__(self, dt: float) -> None:
        self.t, self.dt = 0.0, dt

    def __call__(self) -> float:
        self.t += self.dt
        return self.t


def lam2(x: np.ndarray) -> float:
    return float(np.linalg.eigvalsh(hand_laplacian(x, TEAMS))[1])


def test_without_a_budget_the_count_decides_and_a_budget_never_reached_changes_nothing():
    free = FirstOrderPlanner(TEAMS, LINKS, LIMITS).best_response(X, [0, 1, 2])
    roomy = FirstOrderPlanner(TEAMS, LINKS, LIMITS, wall_budget_s=1e6).best_response(X, [0, 1, 2])
    assert free.status in (UpdateStatus.MOVED, UpdateStatus.SHRUNK) and free.attempts > 1
    np.testing.assert_array_equal(free.positions_m, roomy.positions_m)
    assert free.attempts == roomy.attempts
    assert lam2(free.positions_m) > lam2(X)  # the hand-written law agrees it climbed


def test_a_spent_budget_returns_the_best_accepted_iterate_or_keeps_the_start():
    # every clock reading is 1 s later: the budget of 0.5 s is gone before the first trial
    late = FirstOrderPlanner(TEAMS, LINKS, LIMITS, clock=Ticks(1.0), wall_budget_s=0.5)
    r = late.best_response(X, [0, 1, 2])
    assert r.status is UpdateStatus.KEPT and r.attempts == 0
    assert "time budget (0.5 s) ran out" in r.reason
    np.testing.assert_array_equal(r.positions_m, X)
    # a budget of a few readings: fewer evaluations than without, and never worse than the start
    short = FirstOrderPlanner(TEAMS, LINKS, LIMITS, clock=Ticks(1.0), wall_budget_s=12.0)
    full = FirstOrderPlanner(TEAMS, LINKS, LIMITS, clock=Ticks(1.0))
    rs, rf = short.best_response(X, [0, 1, 2]), full.best_response(X, [0, 1, 2])
    assert 0 < rs.attempts < rf.attempts, (rs.attempts, rf.attempts)
    assert lam2(X) < lam2(rs.positions_m) <= lam2(rf.positions_m) + 1e-12
