"""The golden comparison: a played case study against tests/golden/case_study_attack_all.json.

The game is deterministic on one machine, not across machines: another CPU's BLAS kernels
round differently, Clarabel stops at another point within its tolerance, and the
iterated game amplifies the difference (measure_spread.py; numbers and derivation in
tests/golden/README.md). So:

* lambda_2 (after and before each update) and positions after update k agree to
  ``SAFETY`` times the worst spread measured at update k or earlier (the tables below);
* ``attack`` is exact at every update;
* ``status`` is exact, except that "kept" and "moved"/"shrunk" may stand for each other
  where both updates gained less than the game's own tolerance (updates the game itself
  counts as bringing nothing: at the equilibrium a near-zero step is accepted on one
  machine and rejected on another), and "moved" and "shrunk" (a full step or a halved
  one) may stand for each other from the update where the measured spread of lambda_2
  passes that tolerance (update 11 on: the post-check's verdict on the full step is no
  longer fixed by the game there; measured: updates 13, 14 and 16 flip under Clarabel's
  looser tolerance);
* ``converged_at`` is exactly what the equilibrium rule gives on the played series, and
  one the rule can give on a series within the lambda_2 tolerance of the golden one.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
from regenerate import MISSION, RUNS

#: over the worst spread measured: for CPUs, solver builds and seeds not measured
SAFETY = 10.0
#: per update k = 1..20, the worst |d lambda_2| / lambda_2 at update k or earlier over the
#: legitimate variations of measure_spread.py and all four runs, rounded up (README.md)
SPREAD_LAMBDA2_REL = (9.4e-07, 1.4e-05, 2.4e-05, 2.4e-05, 2.4e-05, 2.4e-05, 2.7e-05, 2.7e-05,
                      4.2e-05, 8.1e-04, 2.2e-03, 6.0e-03, 7.4e-02, 7.4e-02, 7.4e-02, 7.4e-02,
                      7.4e-02, 7.4e-02, 7.4e-02, 7.4e-02)
#: the same for max |d position| over all robots, in metres
SPREAD_POSITION_M = (6.2e-05, 1.9e-04, 1.9e-04, 1.9e-04, 1.9e-04, 1.9e-04, 1.9e-04, 4.1e-04,
                     3.2e-03, 1.0e-02, 1.2e-02, 3.9e-02, 5.7e-01, 7.8e-01, 7.9e-01, 7.9e-01,
                     7.9e-01, 7.9e-01, 7.9e-01, 7.9e-01)
#: statuses that are the same accept test's outcome (the step's true lambda_2 rose, or not)
_ACCEPTED, _KEPT = {"moved", "shrunk"}, "kept"


def _spread(table: tuple[float, ...], k: np.ndarray) -> np.ndarray:
    return np.asarray(table)[np.minimum(np.asarray(k), len(table)) - 1]


def lambda2_tolerance(k: np.ndarray, want: np.ndarray) -> np.ndarray:
    """Allowed |d lambda_2| after update k (1-based) of golden value ``want``."""
    return SAFETY * _spread(SPREAD_LAMBDA2_REL, k) * np.abs(want) + 1e-12


def position_tolerance(k: np.ndarray) -> np.ndarray:
    """Allowed max |d position| (m) over all robots after update k."""
    return SAFETY * _spread(SPREAD_POSITION_M, k)


def game_rule(mission: Path = MISSION) -> tuple[float, int]:
    """The mission's equilibrium tolerance and round length (slots in which every team
    plays once: the lcm of the periods)."""
    doc = tomllib.loads(mission.read_text())
    return float(doc["game"]["tolerance"]), math.lcm(*(t.get("period", 2) for t in doc["teams"]))


def gains(run: dict, tau: float) -> np.ndarray:
    """Per update: lambda_2's rise minus the rise that counts as a gain (> 0: a gain)."""
    before, after = np.asarray(run["lambda2_before"]), np.asarray(run["lambda2"])
    return after - before - tau * np.maximum(before, 1e-9)


def converged(flags: list[bool], rounds: int) -> int | None:
    """The equilibrium rule: first k after which ``rounds`` updates brought no gain."""
    return next((k for k in range(len(flags) - rounds + 1) if not any(flags[k:k + rounds])),
                None)


def reachable(want: dict, c: int | None, tau: float, rounds: int) -> bool:
    """Whether some series within the lambda_2 tolerance of ``want`` converges at ``c``.

    A gain flag is open when the golden rise is within the tolerance of lambda_2 before
    and after of the threshold; open flags inside the flat round ``c`` asks for are set
    to no gain, all others to gain (which only keeps the earlier rounds from being flat).
    """
    k = np.arange(1, len(want["lambda2"]) + 1)
    margin = gains(want, tau)
    band = lambda2_tolerance(k, want["lambda2"]) + (1 + tau) * lambda2_tolerance(
        k, want["lambda2_before"])
    connecting = [s == "connecting" for s in want["status"]]
    sure = [bool(link or m > b) for m, b, link in zip(margin, band, connecting, strict=True)]
    maybe = [bool(link or m >= -b) for m, b, link in zip(margin, band, connecting, strict=True)]
    flat = set(range(c, c + rounds)) if c is not None else set()
    flags = [sure[i] if i in flat else maybe[i] for i in range(len(sure))]
    return converged(flags, rounds) == c


def rises(run: dict) -> np.ndarray:
    """Per update: lambda_2's relative rise."""
    before = np.asarray(run["lambda2_before"])
    return (np.asarray(run["lambda2"]) - before) / np.maximum(before, 1e-9)


def _status_ok(got: str, want: str, got_rise: float, want_rise: float, tau: float,
               k: int) -> bool:
    if got == want:
        return True
    pair = {got, want}
    if pair == _ACCEPTED:  # full step or halved: open once lambda_2's spread passes tau
        return _spread(SPREAD_LAMBDA2_REL, np.array([k]))[0] >= tau
    return _KEPT in pair and bool(pair & _ACCEPTED) and max(got_rise, want_rise) < tau


def mismatches(got: dict, want: dict, runs: tuple[str, ...] = RUNS,
               mission: Path = MISSION) -> list[str]:
    """Where ``got`` (the golden fields of each run) differs from ``want`` beyond the
    tolerances, one line each; empty when ``got`` plays the golden game."""
    tau, rounds = game_rule(mission)
    out = []
    for run in runs:
        g, w = got[run], want[run]
        if len(g["lambda2"]) != len(w["lambda2"]):
            out.append(f"{run}: {len(g['lambda2'])} updates, expected {len(w['lambda2'])}")
            continue
        k = np.arange(1, len(w["lambda2"]) + 1)
        for field in ("lambda2", "lambda2_before"):
            gf, wf = np.asarray(g[field], dtype=float), np.asarray(w[field], dtype=float)
            d, tol = np.abs(gf - wf), lambda2_tolerance(k, wf)
            out += [f"{run} update {k[i]}: {field} {float(gf[i])!r} vs {float(wf[i])!r}, "
                    f"|d| {d[i]:.2e} > {tol[i]:.2e}" for i in np.flatnonzero(~(d <= tol))]
        d_x = np.abs(np.asarray(g["positions"]) - np.asarray(w["positions"])).max(axis=(1, 2))
        tol_x = position_tolerance(k)
        out += [f"{run} update {k[i]}: positions differ by {d_x[i]:.2e} m > {tol_x[i]:.2e}"
                for i in np.flatnonzero(~(d_x <= tol_x))]
        out += [f"{run} update {i}: attack {a!r} != {b!r}"
                for i, (a, b) in enumerate(zip(g["attack"], w["attack"], strict=True), 1) if a != b]
        out += [f"{run} update {i}: status {a!r} != {b!r}"
                for i, (a, b, ra, rb) in enumerate(zip(g["status"], w["status"], rises(g), rises(w),
                                                       strict=True), 1)
                if not _status_ok(a, b, ra, rb, tau, i)]
        rule = converged([bool(m > 0) or s == "connecting" for m, s in
                          zip(gains(g, tau), g["status"], strict=True)], rounds)
        if g["converged_at"] != rule:
            out.append(f"{run}: converged_at {g['converged_at']!r}, the rule on its own series "
                       f"gives {rule!r}")
        elif g["converged_at"] != w["converged_at"] and not reachable(w, g["converged_at"],
                                                                       tau, rounds):
            out.append(f"{run}: converged_at {g['converged_at']!r} != {w['converged_at']!r}, "
                       "and no series within the lambda2 tolerance converges there")
    return out
