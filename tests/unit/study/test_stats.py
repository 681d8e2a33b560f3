"""The study's statistics against textbook values and hand-counted tables."""

from __future__ import annotations

import pytest

from groundstation.study.stats import mean_ci, ranking, share_ci, summarise


def test_wilson_interval_matches_the_textbook():
    # 8 of 10: Wilson 95% interval [0.4902, 0.9433] (Newcombe 1998, method 3)
    s = share_ci(8, 10)
    assert s["share"] == 0.8
    assert s["low"] == pytest.approx(0.4902, abs=1e-4)
    assert s["high"] == pytest.approx(0.9433, abs=1e-4)
    zero = share_ci(0, 20)  # never: the interval still reaches above 0
    assert zero["low"] == 0.0 and zero["high"] == pytest.approx(0.1611, abs=1e-4)
    assert share_ci(0, 0)["share"] is None


def test_t_interval_of_a_small_sample():
    # 1..5: mean 3, s = sqrt(2.5), t(0.975, 4) = 2.776445
    m = mean_ci([1, 2, 3, 4, 5, None, float("nan")])
    half = 2.776445 * (2.5 ** 0.5) / 5 ** 0.5
    assert m["n"] == 5 and m["mean"] == 3.0
    assert m["low"] == pytest.approx(3 - half, abs=1e-5)
    assert m["high"] == pytest.approx(3 + half, abs=1e-5)
    assert mean_ci([2.5]) == {"n": 1, "mean": 2.5, "low": 2.5, "high": 2.5}
    assert mean_ci([])["mean"] is None


def rows_for(losses: dict[int, dict[str, float]], mode: str = "transient") -> list[dict]:
    out = []
    for m, per in losses.items():
        out.append({"mission": m, "attack": "none", "mode": "none", "converged_at": 10 + m,
                    "final_lambda2": 5.0, "initial_lambda2": 0.03,
                    "equilibrium_over_optimum": 0.99})
        for k, v in per.items():
            out.append({"mission": m, "attack": k, "mode": mode, "max_loss": v,
                        "drop_at_onset": -v, "loss_at_onset": -v, "final_loss": 0.0,
                        "updates_to_recover": 2, "cross_weight_attacked": 5.0 + (k == "dos"),
                        "cross_weight_baseline": 5.0})
    return out


def test_ranking_counts_the_deepest_loss_per_mission():
    losses = {0: {"gps": 0.1, "jam": 0.5, "dos": 0.9}, 1: {"gps": 0.2, "jam": 0.8, "dos": 0.3},
              2: {"gps": 0.1, "jam": 0.2, "dos": 0.6}, 3: {"gps": 0.4, "jam": 0.4, "dos": 0.1},
              4: {"gps": 0.1, "jam": 0.3}}  # mission 4 lacks dos: not ranked
    r = ranking(rows_for(losses), "transient", "max_loss", ("gps", "jam", "dos"))
    assert {k: v["hits"] for k, v in r.items()} == {"gps": 1, "jam": 2, "dos": 2}  # a tie: both
    assert all(v["n"] == 4 for v in r.values())


def test_summary_and_the_papers_claims():
    losses = {m: {"gps": 0.1, "jam": 0.2, "dos": 0.9} for m in range(30)}
    doc = summarise(rows_for(losses), ("gps", "jam", "dos"))
    assert doc["missions"] == 30
    assert doc["equilibrium"]["updates_to_equilibrium"]["mean"] == pytest.approx(10 + 14.5)
    assert doc["price_of_anarchy"]["mean"] == pytest.approx(0.99)
    t = doc["attacks"]["dos/transient"]
    assert t["runs"] == 30 and t["max_loss"]["mean"] == pytest.approx(0.9)
    assert t["more_cross_weight"]["hits"] == 30 and t["cross_weight_gain"]["mean"] == 1.0
    verdicts = {c["claim"]: c["verdict"] for c in doc["claims"]}
    assert verdicts["DoS hurts most (transient, deepest loss)"] == "holds"
    assert verdicts["GPS spoofing hurts least (transient, deepest loss)"] == "inconclusive"  # 0 of 30 each
    # the loss at the onset is -loss here: DoS loses least there, gps most
    assert verdicts["DoS hurts most (transient, loss at the onset)"] == "does not hold"
    assert verdicts["the untouched team strengthens the cross-team links (dos/transient)"] == "holds"
    assert "persistent" not in doc["ranking"]


def test_wilson_bounds_hold_the_share_at_the_ends():
    for n in (1, 3, 7, 40, 1000):
        for hits in (0, n):
            s = share_ci(hits, n)
            assert s["low"] <= s["share"] <= s["high"]
            assert (s["high"] == 1.0) if hits == n else (s["low"] == 0.0)

