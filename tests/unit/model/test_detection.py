"""Attack detectors from telemetry: range inversion, multilateration, spoofing verdicts
(jamming and flooding: test_silence_detection.py).

Truth is written out without the code under test (detection_truth.py: the link law by
hand, neighbour tables drawn as ``clip(w + N(0, noise), 0, 1)`` with links beyond rho2
unheard, as the simulators measure them), fixes with GNSS noise per axis.
"""

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from detection_truth import (
    CROSS,
    EXAMPLES,
    GNSS_M,
    LINKS,
    NOISE,
    SAME,
    TEAMS,
    connected,
    field,
    law,
    neighbour_tables,
    true_weights,
)
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from groundstation.model.links import LinkParams, weight
from groundstation.model.spoof_detection import detect_spoofing, law_range, multilaterate, range_interval

# --- range inversion ---------------------------------------------------------------


@pytest.mark.parametrize("p", [SAME, CROSS])
def test_law_range_inverts_the_law_over_its_sloped_part(p):
    for d in np.linspace(p.rho1_m + 1e-3, p.rho2_m - 1e-3, 40):
        assert law_range(float(weight(d, p)), p) == pytest.approx(d, abs=1e-9)


def test_law_range_at_the_ends_of_the_band():
    assert law_range(1.0, SAME) == 1.0
    assert law_range(1.3, SAME) == 1.0
    assert law_range(0.0, SAME) == 3.0
    assert law_range(math.exp(-5.0) / 2, SAME) == 3.0  # below the law's value at rho2
    with pytest.raises(ValueError, match="alpha"):
        law_range(0.5, LinkParams(1.0, 3.0, 0.0))


def test_range_interval_brackets_the_distance_at_quality_plus_minus_k_noise():
    d = 2.0
    q = law(d, SAME)  # exp(-2.5) = 0.082
    lo, hi = range_interval(q, SAME, 0.01, k=3.0)
    assert lo < d < hi
    assert law(lo, SAME) == pytest.approx(q + 0.03)
    assert law(hi, SAME) == pytest.approx(q - 0.03)


def test_a_full_quality_link_only_bounds_the_distance_from_above():
    lo, hi = range_interval(0.99, SAME, NOISE, k=3.0)
    assert lo == 0.0
    assert law(hi, SAME) == pytest.approx(0.99 - 0.06)
    _, hi_weak = range_interval(0.05, SAME, NOISE, k=3.0)
    assert hi_weak == SAME.rho2_m  # q - 3 noise < exp(-alpha): heard, so not beyond rho2


def test_noisy_qualities_fall_inside_their_interval():
    rng = np.random.default_rng(7)
    d = rng.uniform(1.5, 4.5, 4000)
    q = np.clip([law(x, CROSS) for x in d] + rng.normal(0, NOISE, d.size), 1e-9, 1.0)
    intervals = [range_interval(v, CROSS, NOISE) for v in q]
    # 4.5 sigma: P(outside) = 7e-6 per draw, 0.03 expected in 4000
    assert all(lo <= x <= hi for x, (lo, hi) in zip(d, intervals, strict=True))


# --- multilateration -----------------------------------------------------------------

ANCHORS = np.array([[0, 0, 0], [4, 0, 0], [0, 4, 0], [0, 0, 3], [4, 4, 2.5]], dtype=float)


def test_multilateration_from_exact_ranges_recovers_the_point():
    truth = np.array([1.3, 2.1, 1.7])
    r = np.linalg.norm(ANCHORS - truth, axis=1)
    est = multilaterate(ANCHORS, r, truth + [0.8, -0.6, 0.5])
    np.testing.assert_allclose(est, truth, atol=1e-6)


def test_multilateration_error_from_noisy_ranges_is_the_cramer_rao_spread():
    truth = np.array([1.3, 2.1, 1.7])
    sigma = 0.02
    u = (truth - ANCHORS) / np.linalg.norm(truth - ANCHORS, axis=1)[:, None]
    crlb = sigma**2 * np.linalg.inv(u.T @ u)  # covariance of an efficient estimator
    rng = np.random.default_rng(3)
    r0 = np.linalg.norm(ANCHORS - truth, axis=1)
    err = np.array([multilaterate(ANCHORS, r0 + rng.normal(0, sigma, 5), truth + 0.5) - truth
                    for _ in range(300)])
    rms = math.sqrt(float((err**2).sum(axis=1).mean()))
    bound = math.sqrt(float(np.trace(crlb)))
    assert 0.8 * bound < rms < 1.2 * bound  # 300 draws: the sample RMS is within ~5% of it
    assert np.linalg.norm(err, axis=1).max() < 5 * bound


def test_weights_let_precise_ranges_dominate():
    truth = np.array([1.0, 1.0, 1.0])
    r = np.linalg.norm(ANCHORS - truth, axis=1)
    r[0] += 0.5  # one bad range, weighted down a million times
    est = multilaterate(ANCHORS, r, truth, weights=np.array([1e-6, 1, 1, 1, 1]))
    np.testing.assert_allclose(est, truth, atol=1e-3)


def test_too_few_ranges_move_the_start_as_little_as_possible():
    x0 = np.array([3.0, 4.0, 0.0])
    np.testing.assert_array_equal(multilaterate(np.zeros((0, 3)), np.zeros(0), x0), x0)
    one = multilaterate(np.zeros((1, 3)), np.array([2.0]), x0)
    np.testing.assert_allclose(one, [1.2, 1.6, 0.0], atol=1e-4)  # the sphere's nearest point
    # two spheres about (0,0,0) and (4,0,0), both radius 2.5: circle x = 2, radius 1.5
    two = multilaterate(ANCHORS[:2], np.array([2.5, 2.5]), np.array([2.0, 0.0, 3.0]))
    np.testing.assert_allclose(two, [2.0, 0.0, 1.5], atol=1e-4)


# --- spoofing ------------------------------------------------------------------------


def observe(x, w, rng, liar=None, shift=None):
    q = neighbour_tables(w, rng)
    fixes = x + rng.normal(0.0, GNSS_M, x.shape)
    if liar is not None:
        fixes[liar] = fixes[liar] + shift
    return fixes, q


@settings(max_examples=EXAMPLES, deadline=None, database=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_no_verdict_on_honest_networks(seed):
    x, w, rng = field(seed)
    assume(connected(w))
    fixes, q = observe(x, w, rng)
    assert detect_spoofing(fixes, q, TEAMS, LINKS, NOISE, fix_noise_m=GNSS_M) == []


@settings(max_examples=EXAMPLES, deadline=None, database=None,
          suppress_health_check=[HealthCheck.filter_too_much])
@given(seed=st.integers(0, 2**32 - 1), rank=st.integers(0, 5),
       shift_m=st.floats(0.5, 1.5), theta=st.floats(0, 2 * math.pi), z=st.floats(-1, 1))
def test_one_liar_is_flagged_and_none_of_its_neighbours(seed, rank, shift_m, theta, z):
    x, w, rng = field(seed)
    assume(connected(w))
    sloped = ((w > 0.1) & (w < 0.85)).sum(axis=1)
    liar = int(np.argsort(-sloped, kind="stable")[rank])  # among the 6 best-connected robots
    s = math.sqrt(1 - z * z)
    shift = shift_m * np.array([s * math.cos(theta), s * math.sin(theta), z])
    # detectable, derived without the detector: >= 3 links well on the slope, and the lie
    # changes the quality the law predicts for >= 2 heard links by 10 sigma of what a
    # measured quality carries (its noise, and the fix noise of both ends over the law's
    # slope). In quality space a lie toward a near-full link is no evidence: both
    # distances give quality 1 (the law saturates inside rho1). Only links of quality
    # above 0.1 (5 noise sigma) count as heard: a weaker one is often measured as 0.
    told = x.copy()
    told[liar] += shift
    p = [SAME if TEAMS[liar] == TEAMS[j] else CROSS for j in range(12)]
    changed = np.array([abs(law(math.dist(told[liar], x[j]), p[j]) - w[liar, j]) for j in range(12)])
    slope = np.array([pj.alpha * w[liar, j] / (pj.rho2_m - pj.rho1_m) for j, pj in enumerate(p)])
    sigma_q = np.sqrt(NOISE**2 + 2 * (slope * GNSS_M) ** 2)
    assume(sloped[liar] >= 3)
    assume(((w[liar] > 0.1) & (w[liar] < 1) & (changed >= 10 * sigma_q)).sum() >= 2)
    fixes, q = observe(x, w, rng, liar, shift)
    flagged = [v.index for v in detect_spoofing(fixes, q, TEAMS, LINKS, NOISE, fix_noise_m=GNSS_M)]
    assert flagged == [liar]


def crowd(seed, n=60):
    """A dense swarm as at 100 + 100: n/2 UAVs over n/2 UGVs on 2 m grids, jittered."""
    rng = np.random.default_rng(seed)
    side = int(math.ceil(math.sqrt(n / 2)))
    grid = np.array([[2.0 * (k % side), 2.0 * (k // side)] for k in range(n // 2)])
    uav = np.c_[grid + rng.uniform(-0.3, 0.3, grid.shape), rng.uniform(2.5, 3.5, n // 2)]
    ugv = np.c_[grid + 1.0 + rng.uniform(-0.3, 0.3, grid.shape), np.zeros(n // 2)]
    x = np.r_[uav, ugv]
    teams = np.array([0] * (n // 2) + [1] * (n // 2))
    return x, teams, true_weights(x, teams), rng


@pytest.mark.parametrize("seed", [2, 3])
def test_a_crowded_honest_robot_with_two_lagging_links_is_not_flagged(seed):
    """A robot with many neighbours, two of whose pairs are measured as if 1 m farther
    apart (tables behind the fixes, as in a busy 100 + 100 drill): honest, so nobody is
    flagged; the same robot's fix moved 1 m is flagged (a lie shows on many of its links)."""
    x, teams, w, rng = crowd(seed)
    sloped = ((w > 0.02) & (w < 0.85)).sum(axis=1)  # heard (5 sigma), below saturation
    i = int(np.argmax(sloped))
    assert sloped[i] >= 15  # crowded: the share asks for more than 2 links
    fixes = x + rng.normal(0.0, GNSS_M, x.shape)
    q = neighbour_tables(w, rng)
    slope_links = [j for j in np.argsort(-w[i]) if 0.15 < w[i, j] < 0.6][:2]
    for j in slope_links:  # the pair's quality as the law gives it 1 m farther apart
        p = SAME if teams[i] == teams[j] else CROSS
        q[i, j] = q[j, i] = law(math.dist(x[i], x[j]) + 1.0, p)
    assert detect_spoofing(fixes, q, teams, LINKS, NOISE, fix_noise_m=GNSS_M) == []
    told = fixes.copy()
    told[i] += np.array([1.0, 0.0, 0.0])
    flagged = [v.index for v in detect_spoofing(told, q, teams, LINKS, NOISE, fix_noise_m=GNSS_M)]
    assert flagged == [i]


def case_study_network():
    """The case study at update 9 of the golden simulate run (tests/golden), rounded."""
    uav = [[4.38, 1.55, 2.0], [5.19, 1.7, 2.0], [5.39, 2.53, 2.0],
           [6.02, 2.05, 2.0], [6.25, 2.65, 2.0], [6.81, 2.18, 2.0]]
    ugv = [[4.43, 3.03, 0.0], [4.32, 2.0, 0.0], [4.99, 1.96, 0.0],
           [5.67, 2.22, 0.0], [6.16, 2.88, 0.0], [7.31, 2.68, 0.0]]
    x = np.array(uav + ugv)
    return x, true_weights(x, TEAMS)


def test_the_verdict_carries_the_evidence_and_the_liars_true_position():
    x, w = case_study_network()
    rng = np.random.default_rng(11)
    fixes, q = observe(x, w, rng, liar=2, shift=np.array([1.0, 0.0, 0.0]))
    (v,) = detect_spoofing(fixes, q, TEAMS, LINKS, NOISE, fix_noise_m=GNSS_M)
    assert v.index == 2
    assert v.residual_m > v.threshold_m > 0
    assert len(v.disagreeing) >= 2 and 2 not in v.disagreeing
    heard = {j for j in range(12) if q[2, j] > 0 or q[j, 2] > 0}
    assert {j for j, _ in v.ranges} <= heard
    for j, r in v.ranges:
        assert abs(r - math.dist(x[2], x[j])) < 0.5  # each a range to the TRUE position
    # its spread: Cramer-Rao from the geometry of the ranges used, each with the noise of
    # both fixes and of one direction's quality over the law's slope alpha w / span
    info = np.zeros((3, 3))
    for j, _ in v.ranges:
        p = SAME if TEAMS[j] == TEAMS[2] else CROSS
        u = (x[2] - x[j]) / math.dist(x[2], x[j])
        var = 2 * GNSS_M**2 + (NOISE * (p.rho2_m - p.rho1_m) / (p.alpha * w[2, j])) ** 2
        info += np.outer(u, u) / var
    spread = math.sqrt(float(np.trace(np.linalg.inv(info))))
    assert math.dist(v.estimate_enu_m, x[2]) < 4 * spread < 0.5  # and far under the 1 m lie
    assert 0.5 * spread < v.estimate_spread_m < 2 * spread


def test_no_verdict_on_the_case_study_as_it_forms():
    with open(Path(__file__).parents[3] / "missions" / "paper_case_study.toml", "rb") as f:
        start = np.array([p for team in tomllib.load(f)["teams"] for p in team["positions"]])
    rng = np.random.default_rng(2)
    for x in (start, case_study_network()[0]):
        w = true_weights(x, TEAMS)
        for _ in range(100):
            fixes, q = observe(x, w, rng)
            assert detect_spoofing(fixes, q, TEAMS, LINKS, NOISE, fix_noise_m=GNSS_M) == []


def test_links_heard_by_one_end_only_are_evidence_too():
    x, w = case_study_network()
    fixes, q = observe(x, w, np.random.default_rng(8), liar=7, shift=np.array([-0.8, 0.5, 0.0]))
    one_way = np.triu(q)  # only the lower-numbered end of each link reports it
    assert [v.index for v in detect_spoofing(fixes, one_way, TEAMS, LINKS, NOISE)] == [7]


def test_a_liar_too_thinly_linked_to_judge_flags_no_one():
    x, _ = case_study_network()
    x[11] = [10.0, 2.68, 0.0]  # ugv6 off the edge: weak cross links to uav4, uav5, uav6
    w = true_weights(x, TEAMS)
    assert set(np.nonzero(w[11])[0]) == {3, 4, 5}
    toward = (x[5] - x[11]) / math.dist(x[5], x[11])
    fixes, q = observe(x, w, np.random.default_rng(9), liar=11, shift=1.2 * toward)
    q[11, 3] = q[3, 11] = 0.0  # and one of them silenced: two links are too few to judge ugv6
    assert detect_spoofing(fixes, q, TEAMS, LINKS, NOISE) == []  # uav6 disagrees on one link only


def test_threshold_and_ignore_are_obeyed():
    x, w = case_study_network()
    fixes, q = observe(x, w, np.random.default_rng(5), liar=8, shift=np.array([0.0, 1.2, 0.0]))
    assert [v.index for v in detect_spoofing(fixes, q, TEAMS, LINKS, NOISE)] == [8]
    assert detect_spoofing(fixes, q, TEAMS, LINKS, NOISE, threshold_m=50.0) == []
    assert detect_spoofing(fixes, q, TEAMS, LINKS, NOISE, ignore=[8]) == []


def test_a_silenced_link_is_no_evidence_of_spoofing():
    x, w = case_study_network()
    fixes, q = observe(x, w, np.random.default_rng(6))
    strongest = np.unravel_index(np.argmax(np.where(w < 1, w, 0)), w.shape)
    q[strongest] = q[strongest[::-1]] = 0.0  # jammed: neither end hears
    q[4, :] = q[:, 4] = 0.0  # flooded
    assert detect_spoofing(fixes, q, TEAMS, LINKS, NOISE) == []
