"""Slow drift: the CUSUM of normalised range residuals names a liar whose lie grows a few
millimetres per table, and no one else; a lie a whole team shares, stale tables and a lie
that stopped raise or keep nothing.

The world is written here: the case study's link laws (``exp(-alpha (d - rho1) / span)``),
qualities measured with Gaussian noise in both directions, fixes with GNSS noise, a
formation at rest."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from groundstation.mission import load_mission
from groundstation.model.drift_detection import DRIFT_H, DriftCusum, normalised_residuals

MISSION = load_mission(Path(__file__).parents[3] / "missions" / "paper_case_study.toml")
LINKS = MISSION.game_spec().links
NOISE, GNSS = 0.02, 0.02
#: 6 UAVs at 3 m over 6 UGVs, 1.5 m apart: every neighbour pair on its law's slope.
UAVS = [(x, y, 3.0) for y in (0.0, 1.5) for x in (0.0, 1.5, 3.0)]
UGVS = [(x + 0.75, y + 0.4, 0.0) for y in (0.0, 1.5) for x in (0.0, 1.5, 3.0)]
TRUTH = np.array(UAVS + UGVS)
TEAM = np.array([0] * 6 + [1] * 6)
LIAR = 4  # the middle UAV of the second row


def law(d: float, same: bool) -> float:
    p = LINKS.same_team if same else LINKS.cross_team
    if d <= p.rho1_m:
        return 1.0
    if d > p.rho2_m:
        return 0.0
    return math.exp(-p.alpha * (d - p.rho1_m) / (p.rho2_m - p.rho1_m))


def measured(rng: np.random.Generator, truth: np.ndarray, team: np.ndarray = TEAM,
             sensitivity: float = 0.0) -> np.ndarray:
    """Each receiver's quality of each transmitter: the law plus noise, clipped, 0 unheard
    (also below ``sensitivity``, a receiver that hears nothing fainter)."""
    n = len(truth)
    q = np.zeros((n, n))
    for i in range(n):
        for j in range(n):
            if i != j:
                w = law(float(np.linalg.norm(truth[i] - truth[j])), team[i] == team[j])
                if w > 0.0:
                    q[i, j] = min(max(w + rng.normal(0.0, NOISE), 0.0), 1.0)
    q[q < sensitivity] = 0.0
    return q


def step(cusum: DriftCusum, rng: np.random.Generator, lie: dict[int, np.ndarray],
         truth: np.ndarray = TRUTH, team: np.ndarray = TEAM, sensitivity: float = 0.0):
    fixes = truth + rng.normal(0.0, GNSS, truth.shape)
    for i, d in lie.items():
        fixes[i] = fixes[i] + d
    q = measured(rng, truth, team, sensitivity)
    z2, _, w = normalised_residuals(fixes, q, team, LINKS, NOISE, GNSS)
    state = cusum.step(z2, np.ones(len(truth), dtype=bool))
    step.ranged = (w > 0).sum(axis=1)  # links on the slope, per robot (for the thin test)
    return state


def test_the_normalised_residual_of_one_link_is_its_miss_over_its_variance():
    p = LINKS.same_team
    r = 1.6
    q = law(r, True)  # both directions hear q exactly: the law's range is 1.6 m
    x = np.array([[0.0, 0.0, 3.0], [1.5, 0.0, 3.0]])  # the fixes 1.5 m apart
    quality = np.array([[0.0, q], [q, 0.0]])
    slack = np.array([[0.0, 0.3], [0.3, 0.0]])
    z2, ranges, w = normalised_residuals(x, quality, np.array([0, 0]), LINKS, NOISE, GNSS, slack)
    # the range's sigma through the law's slope: the mean of two readings, d(range)/dq =
    # span / (alpha q); plus both fixes' noise, plus half the slack as one sigma
    sd = NOISE / math.sqrt(2.0) * (p.rho2_m - p.rho1_m) / (p.alpha * q)
    var = sd**2 + 2 * GNSS**2 + (0.3 / 2) ** 2
    assert ranges[0, 1] == pytest.approx(r, rel=1e-9)
    assert z2[0, 1] == pytest.approx((1.5 - r) ** 2 / var, rel=1e-9) and z2[1, 0] == z2[0, 1]
    assert w[0, 1] == pytest.approx(1.0 / var, rel=1e-9)
    # a faint link (heard only when its noise lifted it) and an unheard one do not count
    for q_off in (0.05, 0.0):
        z2, _, _ = normalised_residuals(x, np.array([[0.0, q_off], [q_off, 0.0]]), np.array([0, 0]),
                                        LINKS, NOISE, GNSS)
        assert np.isnan(z2).all(), q_off
    # a link at full quality within its noise says "closer than the range at q - 4.5
    # sigmas": the fixes' distance beyond that, over the fixes' variance; 0 within it
    q = 0.97
    most = p.rho1_m - (p.rho2_m - p.rho1_m) * math.log(q - 4.5 * NOISE / math.sqrt(2)) / p.alpha
    for gap, want in ((1.5, (1.5 - most) ** 2 / (2 * GNSS**2)), (most - 0.01, 0.0)):
        xs = np.array([[0.0, 0.0, 3.0], [gap, 0.0, 3.0]])
        z2, ranges, w = normalised_residuals(xs, np.array([[0.0, q], [q, 0.0]]), np.array([0, 0]),
                                             LINKS, NOISE, GNSS)
        assert z2[0, 1] == pytest.approx(want, rel=1e-9, abs=1e-12), gap
        assert w[0, 1] == 0.0 and ranges[0, 1] == 0.0  # no range to locate by


def test_an_honest_formation_raises_nothing_over_2000_tables():
    rng = np.random.default_rng(1)
    cusum = DriftCusum(len(TRUTH))
    worst = 0.0
    for _ in range(2000):
        state = step(cusum, rng, {})
        assert not cusum.alarmed.any(), state.cusum
        worst = max(worst, float(state.cusum.max()))
    assert worst < DRIFT_H / 2, worst  # nowhere near: honest excess drifts back to 0


def test_a_lie_growing_5_mm_per_table_is_named_on_its_robot_alone_and_forgotten_when_it_stops():
    rng = np.random.default_rng(2)
    cusum = DriftCusum(len(TRUTH))
    heading = np.array([0.6, 0.8, 0.0])
    t = 0
    while not cusum.alarmed.any():
        t += 1
        assert t <= 60, "no alarm by a lie of 0.3 m (about 10 range sigmas)"
        step(cusum, rng, {LIAR: 0.005 * t * heading})
    assert np.flatnonzero(cusum.alarmed).tolist() == [LIAR]
    assert 0.005 * t > 0.03  # not the first tables: it took accumulating
    for k in range(t + 1, t + 40):  # the lie goes on: the alarm stays, and no one else's
        step(cusum, rng, {LIAR: 0.005 * k * heading})
        assert np.flatnonzero(cusum.alarmed).tolist() == [LIAR]
    for k in range(1, 11):  # noqa: B007 -- the spoofer stops: gone within a few agreeing tables
        step(cusum, rng, {})
        if not cusum.alarmed.any():
            break
    assert not cusum.alarmed.any() and k <= 10, k


def test_a_lie_the_whole_team_shares_is_no_robots_and_stale_tables_add_nothing():
    rng = np.random.default_rng(3)
    cusum = DriftCusum(len(TRUTH))
    crowded = 0
    for t in range(1, 81):  # every UAV's fix dragged alike, 3 cm per table, to 2.4 m
        state = step(cusum, rng, {i: np.array([0.03 * t, 0.0, 0.0]) for i in range(6)})
        assert not cusum.alarmed.any(), (t, state.cusum)
        crowded += state.crowded and t > 33
    # from 1 m on (the cross-team links are mostly vertical here: a horizontal shift shows
    # late) most robots' links disagree and peeling one explains none of the others: the
    # scans say so (47 of the 47 in this world)
    assert crowded >= 40, crowded
    rng = np.random.default_rng(4)
    liar = DriftCusum(len(TRUTH))
    for _ in range(1, 30):
        step(liar, rng, {LIAR: np.array([0.3, 0.0, 0.0])})
    before = liar.sums.copy()
    fixes = TRUTH.copy()
    fixes[LIAR] += (3.0, 0.0, 0.0)
    z2, _, _ = normalised_residuals(fixes, measured(rng, TRUTH), TEAM, LINKS, NOISE, GNSS)
    liar.step(z2, np.zeros(len(TRUTH), dtype=bool))  # no table is new
    np.testing.assert_array_equal(liar.sums, before)


def test_a_thinly_linked_robot_is_judged_by_its_full_quality_links_too():
    # a 13th UAV 0.9 m from two others (full quality: "closer than about rho1") and on the
    # slope of two cross-team links only: fewer than 3 ranges, judged all the same
    truth = np.vstack([TRUTH, [0.75, -0.5, 3.0]])
    team = np.append(TEAM, 0)
    thin = 12
    rng = np.random.default_rng(5)
    honest = DriftCusum(len(truth))
    for _ in range(500):  # receivers deaf below 0.13: no faint third link lifted by noise
        step(honest, rng, {}, truth, team, 0.13)
        assert step.ranged[thin] <= 2
        assert not honest.alarmed.any(), honest.sums
    cusum = DriftCusum(len(truth))
    away = np.array([0.0, -1.0, 0.0])  # away from its two close neighbours
    t = 0
    while not cusum.alarmed.any():
        t += 1
        assert t <= 100, "no alarm by a lie of 0.5 m"
        step(cusum, rng, {thin: 0.005 * t * away}, truth, team, 0.13)
    assert np.flatnonzero(cusum.alarmed).tolist() == [thin], cusum.sums
