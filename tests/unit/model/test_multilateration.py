"""Batched multilateration (numpy Levenberg-Marquardt) against scipy's least_squares, against a
closed form, on refused inputs, and through the spoof detector's batch and cache."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import least_squares

from groundstation.model.links import LinkModel, LinkParams
from groundstation.model.multilateration import (
    ABSURD_M,
    MultilaterationCache,
    _model,
    multilaterate_batch,
)
from groundstation.model.spoof_detection import (
    detect_spoofing,
    flag_spoofing,
    locate,
    multilaterate,
)

EPS = np.finfo(float).eps


def scipy_solution(a, r, x0, w):
    """What ``multilaterate`` computed before the batch: trust-region least squares with
    scipy's finite-difference Jacobian, tolerances 1e-14."""
    sw = np.sqrt(w)
    return least_squares(lambda x: sw * (np.linalg.norm(x[None, :] - a, axis=1) - r), x0,
                         method="trf", x_scale=1.0, xtol=1e-14, ftol=1e-14, gtol=1e-14,
                         max_nfev=200).x


def newton_step(x, a, r, w):
    """Length of the Newton step to the minimum from ``x``: to first order, how far ``x`` is
    from it (the exact gradient and Hessian of the weighted squared range residuals)."""
    _, g, h, _ = _model(x[None], a[None], r[None], w[None], x[None], np.zeros(1))
    return float(np.linalg.norm(np.linalg.solve(h[0], g[0])))


def random_case(rng, m, noise_m):
    truth = rng.uniform(-30, 30, 3)
    a = rng.uniform(-30, 30, (m, 3))
    r = np.linalg.norm(a - truth, axis=1) + rng.normal(0, noise_m, m)
    return a, r, truth + rng.normal(0, 3, 3), rng.uniform(0.5, 2.0, m)


def test_the_batch_matches_scipy_within_scipys_own_distance_from_the_minimum():
    # scipy stops where its finite-difference Jacobian (error ~ sqrt(eps)) and its
    # Gauss-Newton steps (linear when the ranges disagree) leave it: its distance from the
    # true minimum is, to first order, its own Newton step there. The batch iterates
    # Newton's method to the gradient's rounding floor, so the two may differ by that step
    # (twice, for the second-order term) plus the rounding of the coordinates (1e-12 of the
    # problem's scale of ~60 m, with a margin of 100).
    rng = np.random.default_rng(1)
    cases = [random_case(rng, m, noise) for m in (4, 6, 11) for noise in (0.0, 0.3, 2.0)
             for _ in range(40)]
    m = max(len(c[1]) for c in cases)
    a, r, w = np.zeros((len(cases), m, 3)), np.zeros((len(cases), m)), np.zeros((len(cases), m))
    x0, ok = np.array([c[2] for c in cases]), np.zeros((len(cases), m), dtype=bool)
    for k, (ca, cr, _, cw) in enumerate(cases):
        a[k, :len(cr)], r[k, :len(cr)], w[k, :len(cr)], ok[k, :len(cr)] = ca, cr, cw, True
    got = multilaterate_batch(a, r, x0, w, ok)
    assert not got.refused.any()
    for k, (ca, cr, cx0, cw) in enumerate(cases):
        ref = scipy_solution(ca, cr, cx0, cw)
        scale = 1.0 + np.abs(ca).max() + np.abs(cr).max()
        tol = 2.0 * newton_step(ref, ca, cr, cw) + 100 * 1e-12 * scale
        assert np.linalg.norm(got.x_m[k] - ref) <= tol, k
        assert newton_step(got.x_m[k], ca, cr, cw) <= 1e-9 * scale  # converged, not stalled


def test_exact_ranges_from_four_non_coplanar_anchors_give_the_closed_form_point():
    # subtracting the first sphere's equation from the others leaves a linear system:
    # 2 (a_k - a_0) . x = |a_k|^2 - |a_0|^2 - r_k^2 + r_0^2, exact for exact ranges
    rng = np.random.default_rng(7)
    for _ in range(50):
        a = rng.uniform(-50, 50, (4, 3))
        truth = rng.uniform(-50, 50, 3)
        r = np.linalg.norm(a - truth, axis=1)
        lhs = 2.0 * (a[1:] - a[0])
        rhs = (a[1:] ** 2).sum(axis=1) - (a[0] ** 2).sum() - r[1:] ** 2 + r[0] ** 2
        closed = np.linalg.solve(lhs, rhs)
        got = multilaterate(a, r, truth + rng.normal(0, 2, 3))
        # rounding of the closed form grows with the anchors' conditioning
        tol = 1e-13 * 100 * np.linalg.cond(lhs)
        assert np.linalg.norm(got - closed) <= max(tol, 1e-9)


def test_a_batch_gives_each_point_what_it_gets_alone():
    rng = np.random.default_rng(3)
    cases = [random_case(rng, m, 0.5) for m in (3, 5, 8, 8, 2, 1)]
    cache = MultilaterationCache()
    together = cache.solve([(a, r, x0, w) for a, r, x0, w in cases])
    for (a, r, x0, w), (x, refused, _) in zip(cases, together, strict=True):
        assert not refused
        np.testing.assert_allclose(x, multilaterate(a, r, x0, w), atol=1e-9)


def test_with_three_ranges_the_answer_is_on_the_starts_side_of_the_anchors_plane():
    a = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [0.0, 10.0, 0.0]])
    for z in (4.0, -4.0):
        truth = np.array([3.0, 2.0, z])
        r = np.linalg.norm(a - truth, axis=1)
        # a start far off on the same side, well past the point: a long first step
        got = multilaterate(a, r, np.array([-20.0, 25.0, 0.5 * z]))
        np.testing.assert_allclose(got, truth, atol=1e-7)


def test_the_spread_is_the_cramer_rao_trace_of_the_weighted_ranges():
    rng = np.random.default_rng(5)
    a, r, x0, w = random_case(rng, 6, 0.1)
    res = multilaterate_batch(a[None], r[None], x0[None], w[None])
    d = res.x_m[0] - a
    u = d / np.linalg.norm(d, axis=1)[:, None]
    expected = np.sqrt(np.trace(np.linalg.inv((u * w[:, None]).T @ u)))
    assert res.spread_m[0] == pytest.approx(expected, rel=1e-9)
    two = multilaterate_batch(a[None, :2], r[None, :2], x0[None], w[None, :2])
    assert np.isinf(two.spread_m[0])  # two ranges pin no point down


@pytest.mark.parametrize("spoil", ["nan_anchor", "inf_range", "nan_start", "negative_weight",
                                   "absurd_anchor", "absurd_start", "nan_weight"])
def test_non_finite_or_absurd_inputs_are_refused_and_counted_never_raised(spoil):
    rng = np.random.default_rng(11)
    good = random_case(rng, 5, 0.2)
    a, r, x0, w = (np.array(v, dtype=float) for v in random_case(rng, 5, 0.2))
    if spoil == "nan_anchor":
        a[2, 1] = np.nan
    elif spoil == "inf_range":
        r[0] = np.inf
    elif spoil == "nan_start":
        x0[0] = np.nan
    elif spoil == "negative_weight":
        w[1] = -1.0
    elif spoil == "absurd_anchor":
        a[0] = 10 * ABSURD_M
    elif spoil == "absurd_start":
        x0[:] = 1e300
    else:
        w[3] = np.nan
    cache = MultilaterationCache()
    (gx, grefused, _), (bx, brefused, bspread) = cache.solve([good, (a, r, x0, w)])
    assert not grefused and brefused and np.isinf(bspread)
    np.testing.assert_array_equal(bx, x0)  # the start given back
    assert cache.refused == 1 and cache.solved == 2
    np.testing.assert_allclose(gx, multilaterate(*good), atol=1e-9)  # its neighbour unharmed
    np.testing.assert_array_equal(multilaterate(a, r, x0, w), x0)


def test_the_cache_solves_the_same_inputs_once():
    rng = np.random.default_rng(2)
    p, q = random_case(rng, 5, 0.3), random_case(rng, 6, 0.3)
    cache = MultilaterationCache()
    first = cache.solve([p, q, p])
    again = cache.solve([q])
    assert (cache.solved, cache.hits) == (2, 2)
    np.testing.assert_array_equal(first[0][0], first[2][0])
    np.testing.assert_array_equal(again[0][0], first[1][0])


# --- through the spoof detector ---------------------------------------------------------

LAW = LinkParams(1.0, 30.0, 5.0)
LINKS = LinkModel(LAW, LAW)
OFF_LAW = (1.0, 45.0, 3.0)  # a radio that reaches farther than the law: shorter ranges


def off_law_step(rng, n=12, t=0.0):
    phase = 2 * np.pi * np.arange(n) / n + 0.05 * t
    x = np.stack([20 * np.cos(phase), 20 * np.sin(phase), 3.0 + 0.1 * np.arange(n)], axis=1)
    d = np.linalg.norm(x[:, None] - x[None], axis=2)
    r1, r2, al = OFF_LAW
    w = np.where(d < r1, 1.0, np.where(d <= r2, np.exp(-al * (d - r1) / (r2 - r1)), 0.0))
    q = np.clip(w + rng.normal(0, 0.02, w.shape), 0.0, 1.0)
    np.fill_diagonal(q, 0.0)
    return x, q


def test_flagging_steps_then_locating_them_together_is_detecting_each():
    rng = np.random.default_rng(4)
    steps = [off_law_step(rng, t=t) for t in range(6)]
    team = np.zeros(12, dtype=int)
    each = [detect_spoofing(x, q, team, LINKS, 0.02) for x, q in steps]
    assert sum(map(len, each)) > 12  # off the law: most robots flagged at every step
    together = locate([flag_spoofing(x, q, team, LINKS, 0.02) for x, q in steps],
                      MultilaterationCache())
    assert together == each


def test_a_non_finite_fix_or_quality_is_skipped_not_raised():
    rng = np.random.default_rng(6)
    x, q = off_law_step(rng)
    team = np.zeros(12, dtype=int)
    x[3] = np.nan
    q[5, 7] = np.nan
    q[7, 5] = np.inf
    found = detect_spoofing(x, q, team, LINKS, 0.02)
    assert found and all(v.index != 3 and 3 not in dict(v.ranges) for v in found)
    assert all(np.isfinite(v.estimate_enu_m).all() for v in found)


def test_an_absurd_fix_is_flagged_and_its_estimate_refused_not_raised():
    rng = np.random.default_rng(8)
    x, _ = off_law_step(rng)
    d = np.linalg.norm(x[:, None] - x[None], axis=2)
    w = np.where(d < 1.0, 1.0, np.where(d <= 30.0, np.exp(-5.0 * (d - 1.0) / 29.0), 0.0))
    q = np.clip(w, 0.0, 1.0)  # tables on the law: nobody disagrees ...
    np.fill_diagonal(q, 0.0)
    team = np.zeros(12, dtype=int)
    assert detect_spoofing(x, q, team, LINKS, 0.02) == []
    x[4] = [1e12, 0.0, 0.0]  # ... but one fix a million kilometres off
    cache = MultilaterationCache()
    (v,) = locate([flag_spoofing(x, q, team, LINKS, 0.02)], cache)[0]
    assert v.index == 4 and v.residual_m > 1e12 and np.isinf(v.estimate_spread_m)
    assert v.estimate_enu_m == (1e12, 0.0, 0.0)  # refused: the fix given back
    assert cache.refused == 1
