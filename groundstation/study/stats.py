"""A study's findings from its rows, with 95% confidence intervals (pure).

Rows are :func:`groundstation.study.tasks.play_mission`'s, one per mission and run. Means
get Student-t intervals (``mean +- t(0.975, n - 1) s / sqrt(n)``), shares Wilson score
intervals; both are what a reader can recompute from the table.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import numpy as np
from scipy import stats as _st

from groundstation.attack_kinds import KINDS

Z95 = 1.959963984540054
MODES = ("transient", "persistent")


def mean_ci(values: Iterable[float]) -> dict:
    """``{"n", "mean", "low", "high"}`` of the finite ``values`` (a t interval; one value:
    its own bounds; none: all None)."""
    x = np.array([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if x.size == 0:
        return {"n": 0, "mean": None, "low": None, "high": None}
    m = float(x.mean())
    if x.size == 1:
        return {"n": 1, "mean": m, "low": m, "high": m}
    half = float(_st.t.ppf(0.975, x.size - 1) * x.std(ddof=1) / math.sqrt(x.size))
    return {"n": int(x.size), "mean": m, "low": m - half, "high": m + half}


def share_ci(hits: int, n: int) -> dict:
    """``{"n", "hits", "share", "low", "high"}``: a Wilson 95% interval of hits out of n."""
    if n == 0:
        return {"n": 0, "hits": 0, "share": None, "low": None, "high": None}
    p = hits / n
    z2 = Z95 * Z95
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = Z95 * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    return {"n": n, "hits": hits, "share": p, "low": min(p, max(0.0, centre - half)),
            "high": max(p, min(1.0, centre + half))}  # p = 0 or 1: a bound, not rounding


def _by(rows: Sequence[dict], **match) -> list[dict]:
    return [r for r in rows if all(r.get(k) == v for k, v in match.items())]


def ranking(rows: Sequence[dict], mode: str, key: str, kinds: Sequence[str]) -> dict:
    """How often each attack hurts most in ``mode``, by ``key`` (``max_loss``: the deepest
    loss against the attack-free game; ``loss_at_onset``: the loss in the first attacked update), over the
    missions where every kind was played. Ties go to each tied kind."""
    per: dict[int, dict[str, float]] = {}
    for r in _by(rows, mode=mode):
        per.setdefault(r["mission"], {})[r["attack"]] = r[key]
    full = [v for v in per.values() if all(k in v for k in kinds)]
    out = {}
    for k in kinds:
        hits = sum(1 for v in full if v[k] >= max(v[j] for j in kinds) - 1e-12)
        out[k] = share_ci(hits, len(full))
    return out


def _verdict(best: str, shares: dict, most: bool = True) -> dict:
    """Whether ``best`` is (most or least) often the worst, with the intervals' say."""
    others = [k for k in shares if k != best]
    s = shares[best]
    if not others or s["n"] == 0:
        return {"verdict": "inconclusive", "why": "no missions with every attack"}
    if most:
        top = max(others, key=lambda k: shares[k]["share"])
        if s["low"] > shares[top]["high"]:
            return {"verdict": "holds", "why": f"{best} {s['share']:.0%} > {top} "
                    f"{shares[top]['share']:.0%}, intervals apart"}
        if shares[top]["low"] > s["high"]:
            return {"verdict": "does not hold", "why": f"{top} {shares[top]['share']:.0%} > "
                    f"{best} {s['share']:.0%}, intervals apart"}
    else:
        low = min(others, key=lambda k: shares[k]["share"])
        if s["high"] < shares[low]["low"]:
            return {"verdict": "holds", "why": f"{best} {s['share']:.0%} < {low} "
                    f"{shares[low]['share']:.0%}, intervals apart"}
        if shares[low]["high"] < s["low"]:
            return {"verdict": "does not hold", "why": f"{low} {shares[low]['share']:.0%} < "
                    f"{best} {s['share']:.0%}, intervals apart"}
    return {"verdict": "inconclusive", "why": "the 95% intervals overlap"}


def summarise(rows: Sequence[dict], kinds: Sequence[str] = KINDS) -> dict:
    """The study's findings (see docs/study.md for each field)."""
    kinds = [k for k in kinds if _by(rows, attack=k)]
    base = _by(rows, attack="none")
    converged = [r["converged_at"] for r in base if r["converged_at"] is not None]
    out: dict = {
        "missions": len(base),
        "equilibrium": {
            "converged": share_ci(len(converged), len(base)),
            "updates_to_equilibrium": mean_ci(converged),
            "final_lambda2": mean_ci(r["final_lambda2"] for r in base),
            "initial_lambda2": mean_ci(r["initial_lambda2"] for r in base),
        },
        "price_of_anarchy": mean_ci(r.get("equilibrium_over_optimum") for r in base),
        "attacks": {}, "ranking": {}, "claims": [],
    }
    for mode in MODES:
        for k in kinds:
            rs = _by(rows, attack=k, mode=mode)
            if not rs:
                continue
            gain = [r["cross_weight_attacked"] - r["cross_weight_baseline"] for r in rs]
            out["attacks"][f"{k}/{mode}"] = {
                "runs": len(rs),
                "drop_at_onset": mean_ci(r["drop_at_onset"] for r in rs),
                "loss_at_onset": mean_ci(r["loss_at_onset"] for r in rs),
                "max_loss": mean_ci(r["max_loss"] for r in rs),
                "final_loss": mean_ci(r["final_loss"] for r in rs),
                "recovered": share_ci(sum(r["updates_to_recover"] is not None for r in rs),
                                      len(rs)),
                "updates_to_recover": mean_ci(r["updates_to_recover"] for r in rs),
                "cross_weight_gain": mean_ci(gain),
                "more_cross_weight": share_ci(sum(g > 1e-9 for g in gain), len(rs)),
            }
        if len(kinds) >= 2 and _by(rows, mode=mode):
            out["ranking"][mode] = {"max_loss": ranking(rows, mode, "max_loss", kinds),
                                    "loss_at_onset": ranking(rows, mode, "loss_at_onset", kinds)}
    out["claims"] = claims(out, kinds)
    return out


def claims(found: dict, kinds: Sequence[str]) -> list[dict]:
    """The paper's findings (section VII) against the study's."""
    out = []
    for mode, r in found["ranking"].items():
        if "dos" in kinds:
            out.append({"claim": f"DoS hurts most ({mode}, deepest loss)",
                        **_verdict("dos", r["max_loss"])})
            out.append({"claim": f"DoS hurts most ({mode}, loss at the onset)",
                        **_verdict("dos", r["loss_at_onset"])})
        if "gps" in kinds:
            out.append({"claim": f"GPS spoofing hurts least ({mode}, deepest loss)",
                        **_verdict("gps", r["max_loss"], most=False)})
    for name, a in found["attacks"].items():
        g = a["cross_weight_gain"]
        if g["n"] < 2:
            continue
        v = ("holds" if g["low"] > 0 else "does not hold" if g["high"] < 0 else
             "inconclusive")
        out.append({"claim": f"the untouched team strengthens the cross-team links ({name})",
                    "verdict": v, "why": f"mean gain {g['mean']:+.3f} of cross-team weight "
                    f"[{g['low']:+.3f}, {g['high']:+.3f}]"})
    return out
