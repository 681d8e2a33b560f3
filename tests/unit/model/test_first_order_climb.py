"""The first-order climb: against an independent ascent, its limits, the case-study game."""

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from groundstation.mission import parse_mission
from groundstation.model.eigen_cluster import bundle_step, cluster_gradients
from groundstation.model.faults import Faults
from groundstation.model.first_order import FirstOrderPlanner
from groundstation.model.game import play
from groundstation.model.sparse_graph import laplacian, lowest_eigenpairs, sparse_links
from groundstation.model.step_limits import StepLimits
from groundstation.model.vocab import UpdateStatus
from tests.unit.model.test_first_order import LIMITS, LINKS, SEP, hand_laplacian

ROOT = Path(__file__).resolve().parents[3]
CASE = parse_mission((ROOT / "missions" / "paper_case_study.toml").read_text()).game_spec()
GOLDEN = json.loads((ROOT / "tests" / "golden" / "case_study_attack_all.json").read_text())


def dense_lambda2(x, teams):
    """lambda_2 of the link law written out in test_first_order.py (numpy's dense spectrum)."""
    return np.linalg.eigvalsh(hand_laplacian(x, teams))[1]


def reference_ascent(x0, teams, movers, band, steps=300):
    """A few-line projected ascent: finite-difference gradient of the dense lambda_2, the
    step ball and band clipped, a step kept only if every mover keeps its separation from
    every robot of its team and lambda_2 rises (t x1.5, else x0.5)."""
    x, lam, t = x0.copy(), dense_lambda2(x0, teams), 0.1
    for _ in range(steps):
        g = np.zeros((len(movers), 3))
        for a, i in enumerate(movers):
            for k in range(3):
                y = x.copy()
                y[i, k] += 1e-6
                g[a, k] = (dense_lambda2(y, teams) - lam) / 1e-6
        y = x.copy()
        off = x[movers] + t * g - x0[movers]
        r = np.linalg.norm(off, axis=1)
        y[movers] = x0[movers] + off * np.minimum(1.0, 1.0 / np.maximum(r, 1e-300))[:, None]
        y[movers, 2] = np.clip(y[movers, 2], *band)
        apart = all(np.linalg.norm(y[i] - y[j]) >= SEP for i in movers
                    for j in np.flatnonzero(teams == teams[i]) if j != i)
        lam_y = dense_lambda2(y, teams)
        if apart and lam_y > lam:
            x, lam, t = y, lam_y, t * 1.5
        else:
            t *= 0.5
        if t < 1e-9:
            break
    return lam


@pytest.mark.parametrize("team,band", [(0, (2.0, 4.0)), (1, (0.0, 0.0))])
def test_climb_reaches_an_independent_ascent(team, band):
    x0, teams = CASE.start_m, CASE.team_array
    movers = np.flatnonzero(teams == team)
    want = reference_ascent(x0, teams, movers, band)
    r = FirstOrderPlanner(teams, LINKS, LIMITS, max_evals=40).best_response(x0, movers)
    got = dense_lambda2(r.positions_m, teams)
    assert r.lambda2_after == pytest.approx(got, rel=1e-9)
    # Measured here: 0.04536 against 0.04103 (UAVs), 0.03692 against 0.03661 (UGVs), i.e.
    # 10.6% and 0.9% above. Two local ascents on a non-smooth function: what moves between
    # CPUs is the rounding of each lambda_2 (~1e-12 relative, BLAS/eigensolver paths) and
    # through it, rarely, a near-tie accept decision late in either climb; the last five
    # accepted steps of this climb gain < 0.03% each, so such a flip moves the end by far
    # less than 1%. So the climb must end no more than 1% below the reference.
    assert got >= want * (1 - 0.01)


def test_cluster_step_raises_both_of_a_repeated_pair():
    """On a ring (lambda_2 = lambda_3) the bundle step's first-order model raises the
    smaller of the pair, which a single Fiedler vector's gradient need not."""
    n = 10
    ang = 2 * np.pi * np.arange(n) / n
    x = np.column_stack([2.2 * np.cos(ang), 2.2 * np.sin(ang), np.zeros(n)])
    teams = np.zeros(n, dtype=int)
    net = sparse_links(x, teams, LINKS)
    vals, vecs = lowest_eigenpairs(laplacian(net), 3)
    assert vals[2] - vals[1] < 1e-9 * vals[1]  # repeated (rounding-level gap)
    grads = cluster_gradients(x, net, vecs[:, 1:])
    d = bundle_step(grads, vals[1:] - vals[1], 0.01)
    block = np.diag(vals[1:]) + np.einsum("klmi,mi->kl", grads, d)
    # the model's smallest eigenvalue rises by a clear step (not rounding: the gradients
    # are O(1), d of order t |g|)
    assert np.linalg.eigvalsh(block)[0] > vals[1] + 1e-4


@st.composite
def crowded(draw):
    """Six robots per team on a 0.7 m lattice (just above the separation, so separations
    bind at once), jittered by up to 0.03 m, UAVs in their band above the UGVs."""
    jitter = np.array(draw(st.lists(st.floats(-0.03, 0.03), min_size=36, max_size=36)))
    k = np.arange(6)
    lattice = np.column_stack([0.7 * (k % 3), 0.7 * (k // 3), np.zeros(6)])
    x = np.vstack([lattice + [0.0, 0.0, 3.0], lattice + [0.35, 0.35, 0.0]])
    x += jitter.reshape(12, 3)
    x[6:, 2] = 0.0
    return x


TEAMS = np.repeat([0, 1], 6)


def min_team_gap(x, i, removed=()):
    same = [j for j in np.flatnonzero(TEAMS == TEAMS[i]) if j != i and j not in removed]
    return min(np.linalg.norm(x[same] - x[i], axis=1))


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(x=crowded(), team=st.sampled_from([0, 1]), frozen=st.sampled_from([(), (1, 2), (7, 9)]))
def test_every_answer_keeps_every_limit_against_still_robots(x, team, frozen, lambda2_of):
    assume(all(min_team_gap(x, i) >= SEP for i in range(12)))
    movers = np.flatnonzero(TEAMS == team)
    r = FirstOrderPlanner(TEAMS, LINKS, LIMITS).best_response(x, movers, Faults(frozen))
    xn = r.positions_m
    moved = np.linalg.norm(xn - x, axis=1)
    assert np.all(moved <= LIMITS.max_step_m * (1 + 1e-9))
    assert np.all((xn[:6, 2] >= 2.0 - 1e-12) & (xn[:6, 2] <= 4.0 + 1e-12))
    assert np.all(xn[6:, 2] == 0.0)
    for i in range(12):  # every robot against every robot of its team, moving or still
        assert min_team_gap(xn, i) >= SEP - 1e-9
    still = [i for i in range(12) if i not in movers or i in frozen]
    np.testing.assert_array_equal(xn[still], x[still])
    before, after = lambda2_of(x, TEAMS, LINKS), lambda2_of(xn, TEAMS, LINKS)
    assert after >= before - 1e-12 * max(before, 1.0)  # rounding of the two spectra
    if r.status in (UpdateStatus.MOVED, UpdateStatus.SHRUNK):
        assert after > before


def test_a_mover_pulled_onto_a_frozen_team_mate_stops_at_the_separation():
    """UAV 0 is drawn toward the UGVs; frozen UAV 1 sits on its way, 0.7 m off."""
    x = np.array([[0.0, 0.0, 3.0], [0.7, 0.0, 3.0], [-2.0, 0.0, 3.0],
                  [4.5, 0.0, 0.0], [5.5, 0.0, 0.0], [6.5, 0.0, 0.0]])
    teams = np.array([0, 0, 0, 1, 1, 1])
    r = FirstOrderPlanner(teams, LINKS, LIMITS).best_response(x, [0, 1, 2], Faults(frozen=[1]))
    xn = r.positions_m
    np.testing.assert_array_equal(xn[1], x[1])
    assert r.lambda2_after > r.lambda2_before
    for i, j in ((0, 1), (0, 2), (1, 2)):
        assert np.linalg.norm(xn[i] - xn[j]) >= SEP - 1e-9


def test_projection_keeps_a_mover_off_a_still_team_mate():
    """A target on top of a still robot of the mover's team (pairs with one robot still
    count): the mover ends at the separation from it, the still robot does not budge."""
    x = np.array([[0.0, 0.0, 3.0], [1.0, 0.0, 3.0], [0.5, 3.0, 0.0], [1.5, 3.0, 0.0]])
    teams = np.array([0, 0, 1, 1])
    lim = StepLimits.of(teams, LIMITS, np.arange(4), np.array([0]))
    target = x.copy()
    target[0] = [0.95, 0.0, 3.0]  # 0.05 m from still robot 1
    xn = lim.project(x, x, target, 1.0)
    np.testing.assert_array_equal(xn[1:], x[1:])
    assert np.linalg.norm(xn[0] - xn[1]) >= SEP - 1e-9
    assert np.linalg.norm(xn[0] - x[0]) <= 1.0 + 1e-9
    assert lim.violation(x, xn, 1.0) == ""
    assert lim.violation(x, target, 1.0).startswith("robots 0 and 1")


def test_case_study_game_within_one_percent_of_the_sdp_game():
    sdp_final = GOLDEN["runs"]["none"]["lambda2"][-1]  # the SDP game, tests/golden
    result = play(replace(CASE, method="first_order"), updates=20, with_team_optimal=False)
    # The first-order game's end moves across CPUs only through rounding (eigenvalues to
    # ~1e-12, near-tie accept decisions): measured 5.720 here against 5.699, 0.4% above;
    # 1% is the target itself.
    assert result.lambda2[-1] >= sdp_final * (1 - 0.01)
    assert np.all(np.diff(result.lambda2) >= -1e-12 * result.lambda2[1:])
