"""Best response: DPP, compiled once, limits hold in true geometry, lambda_2 never drops."""

import cvxpy as cp
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from groundstation.model.faults import Faults
from groundstation.model.links import LinkModel, LinkParams, weights_and_slopes
from groundstation.model.planning import Limits, Planner, team_optimal
from groundstation.model.sdp import BestResponseSdp, Topology
from groundstation.model.vocab import UpdateStatus

LINKS = LinkModel(LinkParams(1.0, 3.0, 5.0), LinkParams(1.5, 5.0, 4.0))
LIMITS = Limits((0.6325, 0.6325), ((2.0, 4.0), (0.0, 0.0)), 1.0)
TEAMS = np.array([0, 0, 0, 1, 1, 1])
START = np.array([[0.0, 0.0, 3.0], [1.8, 0.4, 3.2], [3.6, 0.0, 2.8],
                  [0.8, 3.0, 0.0], [2.6, 3.4, 0.0], [4.4, 3.0, 0.0]])


def planner(**kw):
    return Planner(TEAMS, LINKS, LIMITS, **kw)


def test_problem_is_dpp_and_built_once_per_topology():
    p = planner()
    x = START.copy()
    for _ in range(3):
        x = p.best_response(x, [0, 1, 2]).positions_m
    assert p.compiled == 1
    sdp = next(iter(p._cache.values()))
    assert sdp.is_dpp()
    p.best_response(x, [3, 4, 5])
    p.best_response(x, [3, 4, 5], Faults(frozen=[4]))
    assert p.compiled == 3


def test_solver_is_clarabel():
    topo = Topology(4, (0, 1), ((0, 1),), (0.4,))
    sdp = BestResponseSdp(topo)
    assert sdp.is_dpp()
    x = np.array([[0, 0, 3.0], [1.5, 0, 3.0], [0, 2, 0.0], [1.5, 2, 0.0]])
    w, s = weights_and_slopes(x, np.array([0, 0, 1, 1]), LINKS)
    status, d, alpha, solver_s = sdp.solve(x, w, s, np.ones(2), -np.ones(2), np.ones(2))
    assert status == cp.OPTIMAL and d.shape == (2, 3) and solver_s > 0
    assert type(sdp.problem._solver_cache[cp.CLARABEL]).__name__ == "DefaultSolver"
    assert sdp.iterations > 0
    # the answer is what cvxpy's own first solve of the same problem gives, bit for bit (the
    # same data to the same solver; a solver updated in place answers within its tolerance)
    again = BestResponseSdp(topo)
    again.solve(x, w, s, np.ones(2), -np.ones(2), np.ones(2))  # sets the Parameters
    again.forget()
    again.problem.solve(solver=cp.CLARABEL)
    np.testing.assert_array_equal(d, again.D.value)
    assert alpha == again.alpha.value and again.problem.solver_stats.solver_name == cp.CLARABEL


def test_a_parameter_value_that_is_not_finite_is_refused():
    topo = Topology(4, (0, 1), ((0, 1),), (0.4,))
    sdp = BestResponseSdp(topo)
    x = np.array([[0, 0, 3.0], [1.5, 0, 3.0], [0, 2, 0.0], [np.nan, 2, 0.0]])
    w, s = weights_and_slopes(np.nan_to_num(x), np.array([0, 0, 1, 1]), LINKS)
    status, d, alpha, _ = sdp.solve(x, w, s, np.ones(2), -np.ones(2), np.ones(2))
    assert status.startswith("invalid input") and "not finite" in status and d is None
    status, d, _, _ = sdp.solve(np.nan_to_num(x), w, s, -np.ones(2), -np.ones(2), np.ones(2))
    assert "non-negative" in status and d is None
    assert sdp.solve(np.nan_to_num(x), w, s, np.ones(2), -np.ones(2), np.ones(2))[0] == cp.OPTIMAL


def test_best_response_improves_the_true_lambda2(lambda2_of):
    r = planner().best_response(START, [0, 1, 2])
    assert r.status in (UpdateStatus.MOVED, UpdateStatus.SHRUNK)
    assert r.lambda2_before == pytest.approx(lambda2_of(START, TEAMS, LINKS), rel=1e-9)
    assert r.lambda2_after > r.lambda2_before
    assert r.lambda2_after == pytest.approx(lambda2_of(r.positions_m, TEAMS, LINKS), rel=1e-9)
    np.testing.assert_array_equal(r.positions_m[3:], START[3:])  # the other team is fixed


@st.composite
def configurations(draw):
    xy = draw(st.lists(st.tuples(st.floats(-3, 3), st.floats(-3, 3)), min_size=6, max_size=6))
    z = draw(st.lists(st.floats(2.0, 4.0), min_size=3, max_size=3))
    x = np.array([[a, b, 0.0] for a, b in xy])
    x[:3, 2] = z
    return x


def separated(x):
    for team in (0, 1):
        idx = np.flatnonzero(TEAMS == team)
        for a in idx:
            for b in idx:
                if a < b and np.linalg.norm(x[a] - x[b]) < 0.6325:
                    return False
    return True


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(configurations(), st.sampled_from([0, 1]))
def test_best_response_never_violates_separation_step_or_altitude(x, team):
    assume(separated(x))
    movers = np.flatnonzero(TEAMS == team)
    r = PLANNER.best_response(x, movers)
    xn = r.positions_m
    moved = np.linalg.norm(xn - x, axis=1).max()
    if r.status in (UpdateStatus.MOVED, UpdateStatus.SHRUNK, UpdateStatus.CONNECTING):
        assert moved > 0 and r.lambda2_after >= r.lambda2_before - 1e-12
    else:  # kept: nothing moved, and the planner says why
        assert r.status is UpdateStatus.KEPT and r.reason and moved == 0
    assert separated(xn)
    assert np.all(np.linalg.norm(xn - x, axis=1) <= LIMITS.max_step_m + 1e-9)
    assert np.all((xn[:3, 2] >= 2.0 - 1e-12) & (xn[:3, 2] <= 4.0 + 1e-12))
    assert np.all(xn[3:, 2] == 0.0)
    assert r.lambda2_after >= r.lambda2_before - 1e-12
    others = np.flatnonzero(TEAMS != team)
    np.testing.assert_array_equal(xn[others], x[others])


PLANNER = Planner(TEAMS, LINKS, LIMITS)


def sdp_case(x, team, separation_m=0.6325):
    """The planner's SDP for ``team`` at ``x``, called directly (no post-check, no retry)."""
    movers = tuple(int(i) for i in np.flatnonzero(TEAMS == team))
    pairs = tuple((a, b) for k, a in enumerate(movers) for b in movers[k + 1:])
    sdp = BestResponseSdp(Topology(6, movers, pairs, (separation_m**2,) * len(pairs)))
    w, s = weights_and_slopes(x, TEAMS, LINKS)
    lo, hi = LIMITS.altitude_m[team]
    step = LIMITS.max_step_m
    return sdp, movers, sdp.solve(x, w, s, np.full(len(movers), step), lo - x[list(movers), 2],
                                  hi - x[list(movers), 2])


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(configurations(), st.sampled_from([0, 1]))
def test_sdp_solution_keeps_true_separation_step_and_altitude(x, team):
    assume(separated(x))
    _, movers, (status, disp, _, _) = sdp_case(x, team)
    assume(disp is not None)
    xn = x.copy()
    xn[list(movers)] += disp
    for k, a in enumerate(movers):  # the linearised Z bound implies the TRUE separation
        for b in movers[k + 1:]:
            assert np.linalg.norm(xn[a] - xn[b]) >= 0.6325 - 1e-5
    assert np.all(np.linalg.norm(disp, axis=1) <= LIMITS.max_step_m + 1e-5)
    lo, hi = LIMITS.altitude_m[team]
    assert np.all((xn[list(movers), 2] >= lo - 1e-5) & (xn[list(movers), 2] <= hi + 1e-5))


def test_sdp_separation_holds_where_the_law_pulls_robots_together():
    # same-team law: full weight below 1 m, so two UAVs 1.6 m apart gain by closing in;
    # without a separation bound the SDP brings them to about 1.3 m (checked by hand)
    x = START.copy()
    x[1] = x[0] + np.array([1.6, 0.0, 0.0])
    _, movers, (status, disp, _, _) = sdp_case(x, 0, separation_m=1.5)
    assert status == cp.OPTIMAL
    xn = x.copy()
    xn[list(movers)] += disp
    gaps = [np.linalg.norm(xn[a] - xn[b]) for a, b in ((0, 1), (0, 2), (1, 2))]
    assert min(gaps) >= 1.5 - 1e-5
    assert min(gaps) < 1.55  # the bound is what stopped them


def test_frozen_robot_stays_and_removed_robot_is_out(lambda2_of):
    p = planner()
    r = p.best_response(START, [0, 1, 2], Faults(frozen=[1]))
    np.testing.assert_array_equal(r.positions_m[1], START[1])
    r = p.best_response(START, [0, 1, 2], Faults(removed=[4]))
    np.testing.assert_array_equal(r.positions_m[4], START[4])
    assert r.lambda2_before == pytest.approx(lambda2_of(START, TEAMS, LINKS, removed=[4]), rel=1e-9)


def test_everyone_frozen_is_reported():
    r = planner().best_response(START, [0, 1, 2], Faults(frozen=[0, 1, 2]))
    assert r.status is UpdateStatus.FROZEN
    np.testing.assert_array_equal(r.positions_m, START)


def test_cut_link_counts_as_zero(lambda2_of):
    r = planner().best_response(START, [0, 1, 2], Faults(cut_links=[(0, 1)]))
    cut = lambda2_of(START, TEAMS, LINKS, cut_links=[(0, 1)])
    assert cut < lambda2_of(START, TEAMS, LINKS)
    assert r.lambda2_before == pytest.approx(cut, rel=1e-9)
    assert r.lambda2_after == pytest.approx(
        lambda2_of(r.positions_m, TEAMS, LINKS, cut_links=[(0, 1)]), rel=1e-9)


def test_disconnected_start_plays_and_connects(lambda2_of):
    far = START.copy()
    far[3:, 0] += 9.0   # UGVs 9 m east: no cross-team link at all
    assert lambda2_of(far, TEAMS, LINKS) == pytest.approx(0.0, abs=1e-12)
    p = planner()
    x = far
    statuses = []
    for k in range(10):
        r = p.best_response(x, np.flatnonzero(TEAMS == k % 2))
        statuses.append(r.status)
        x = r.positions_m
    assert statuses[0] is UpdateStatus.CONNECTING
    assert lambda2_of(x, TEAMS, LINKS) > 0.05


def test_solver_failure_keeps_positions(monkeypatch):
    p = planner()
    p.best_response(START, [0, 1, 2])
    sdp = next(iter(p._cache.values()))

    def broken(*a, **k):
        raise cp.error.SolverError("numerical trouble")

    monkeypatch.setattr(sdp, "_solve_compiled", broken)
    r = p.best_response(START, [0, 1, 2])
    assert r.status is UpdateStatus.KEPT and "solver_error" in r.reason
    np.testing.assert_array_equal(r.positions_m, START)


def test_team_optimal_moves_everyone_and_beats_one_team_alone(lambda2_of):
    p = planner()
    x_opt, lam_opt = team_optimal(p, START, 1e-4)
    one = p.best_response(START, [0, 1, 2])
    assert lam_opt > one.lambda2_after
    assert lam_opt == pytest.approx(lambda2_of(x_opt, TEAMS, LINKS), rel=1e-9)
    assert np.all(np.linalg.norm(x_opt - START, axis=1)[[0, 3]] > 0)  # both teams moved


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(configurations(), st.sampled_from([0, 1]))
def test_subspace_lmi_best_response_keeps_every_limit(x, team):
    assume(separated(x))
    r = SUBSPACE.best_response(x, np.flatnonzero(TEAMS == team))
    assert separated(r.positions_m)
    assert np.all(np.linalg.norm(r.positions_m - x, axis=1) <= LIMITS.max_step_m + 1e-9)
    assert r.lambda2_after >= r.lambda2_before - 1e-12


SUBSPACE = Planner(TEAMS, LINKS, LIMITS, subspace=2)


def test_subspace_lmi_is_dpp_small_and_still_improves():
    p = Planner(TEAMS, LINKS, LIMITS, subspace=2)
    r = p.best_response(START, [0, 1, 2])
    sdp = next(iter(p._cache.values()))
    assert sdp.is_dpp() and sdp.k == 2
    assert sdp.base.shape == (2, 2)
    assert r.status in (UpdateStatus.MOVED, UpdateStatus.SHRUNK) and r.lambda2_after > r.lambda2_before
    full = planner().best_response(START, [0, 1, 2])
    assert r.lambda2_after >= 0.8 * full.lambda2_after
