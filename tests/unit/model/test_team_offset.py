"""A whole team's common GNSS offset, fitted on the cross-team radio ranges.

The reference is written out here without the code under test: a two-layer formation (UAVs
2.5 m above UGVs in two rows: ranges to one straight row would not tell a shift across it
from a turn about it), the link law and the neighbour tables of detection_truth.py, fixes with GNSS noise per
axis, and the counterfeit's offset added to every fix of the UAV team.
"""

import math

import numpy as np
import pytest
from detection_truth import CROSS, GNSS_M, LINKS, NOISE, TEAMS, neighbour_tables, true_weights

from groundstation.model.spoof_detection import detect_spoofing
from groundstation.model.team_offset import estimate_team_offset

UAV = [[2.0 * i, 0.6 * (i % 2), 2.5] for i in range(6)]
UGV = [[2.0 * i + 1.0, 2.0 * (i % 2) - 0.4, 0.0] for i in range(6)]
TRUTH = np.array(UAV + UGV)
SEEDS = range(20)


def tables(x, rng):
    w = true_weights(x, TEAMS)
    return w, neighbour_tables(w, rng)


def fixes(rng, offset=(0.0, 0.0, 0.0), liar=None, lie=(0.0, 0.0, 0.0)):
    x = TRUTH + rng.normal(0.0, GNSS_M, TRUTH.shape)
    x[TEAMS == 0] += offset
    if liar is not None:
        x[liar] += lie
    return x


def fit(x, q, team=0):
    return estimate_team_offset(x, q, TEAMS, LINKS, NOISE, team, fix_noise_m=GNSS_M)


def tolerance_m(w):
    """4.5 standard deviations per axis of a least-squares 3-vector from the strong cross
    links: the weakest such link's range error (quality noise NOISE / sqrt(2) for the mean of
    two tables, through the law's slope alpha q / span there, plus two fixes' GNSS noise)
    shrinks with the square root of links per unknown."""
    cross = (TEAMS[:, None] != TEAMS[None, :]) & (w > 4.5 * NOISE + math.exp(-CROSS.alpha))
    cross &= w < 1.0 - 4.5 * NOISE
    m = int(np.triu(cross).sum())
    q_min = float(w[cross].min())
    span = CROSS.rho2_m - CROSS.rho1_m
    sd = math.hypot(NOISE / math.sqrt(2) * span / (CROSS.alpha * q_min), math.sqrt(2) * GNSS_M)
    return 4.5 * sd * math.sqrt(3.0 / m), m


@pytest.mark.parametrize("offset", [(0.8, 0.2, 0.0), (-0.3, 0.5, 0.1), (2.0, -1.0, 0.0)])
def test_a_common_offset_of_a_team_is_recovered_within_the_noise(offset):
    rng = np.random.default_rng(1)
    w, _ = tables(TRUTH, rng)
    tol, links = tolerance_m(w)
    assert links >= 10 and tol < 0.25, (links, tol)  # the reference is a fair test
    for seed in SEEDS:
        rng = np.random.default_rng(seed)
        _, q = tables(TRUTH, rng)
        f = fit(fixes(rng, offset), q)
        assert np.allclose(f.offset_enu_m, offset, atol=tol), (seed, f)
        assert f.significant, (seed, f)
        # and the other team's, relative to the first: the same offset, the other way
        g = fit(fixes(rng, offset), q, team=1)
        assert np.allclose(g.offset_enu_m, -np.array(offset), atol=tol), (seed, g)


def test_no_offset_no_finding():
    for seed in SEEDS:
        rng = np.random.default_rng(seed)
        _, q = tables(TRUTH, rng)
        f = fit(fixes(rng), q)
        assert not f.significant, (seed, f)
        assert f.offset_m < f.threshold_m, (seed, f)


def test_one_liar_is_found_by_the_per_robot_detector_and_is_no_team_offset():
    lie = (1.5, 0.0, 0.0)
    for seed in SEEDS:
        rng = np.random.default_rng(seed)
        _, q = tables(TRUTH, rng)
        x = fixes(rng, liar=2, lie=lie)
        assert not fit(x, q).significant, seed
        assert not fit(x, q, team=1).significant, seed
        verdicts = detect_spoofing(x, q, TEAMS, LINKS, NOISE, fix_noise_m=GNSS_M)
        assert [v.index for v in verdicts] == [2], (seed, verdicts)


def test_a_team_offset_blames_the_honest_team_robot_by_robot():
    # why the fit is needed: the per-robot detector, on the raw fixes, flags robots of the
    # honest team too (their cross links all disagree); once the UAV fixes are shifted back
    # by the fitted offset it flags no one
    offset = np.array([1.5, 0.5, 0.0])
    blamed = 0
    for seed in SEEDS:
        rng = np.random.default_rng(seed)
        _, q = tables(TRUTH, rng)
        x = fixes(rng, offset)
        blamed += any(TEAMS[v.index] == 1 for v in
                      detect_spoofing(x, q, TEAMS, LINKS, NOISE, fix_noise_m=GNSS_M))
        x[TEAMS == 0] -= fit(x, q).offset_enu_m
        assert detect_spoofing(x, q, TEAMS, LINKS, NOISE, fix_noise_m=GNSS_M) == [], seed
    assert blamed > 0


def test_too_few_links_fit_nothing():
    rng = np.random.default_rng(0)
    far = TRUTH.copy()
    far[TEAMS == 1] += (0.0, 10.0, 0.0)  # beyond rho2 of every cross link
    _, q = tables(far, rng)
    f = fit(far, q)
    assert f.links == 0 and f.offset_enu_m == (0.0, 0.0, 0.0) and not f.significant
