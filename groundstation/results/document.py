"""results.json (docs/contracts.md): one builder for simulate and drill, and its checker."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from groundstation.mission import Mission
from groundstation.model.attacks import AttackKind
from groundstation.model.game import AttackResolution, GameResult
from groundstation.model.metrics import resilience

SCHEMA_VERSION = 1
TOP_CANDIDATES = 5


def _clean(value: Any) -> Any:
    """JSON-safe copy: numpy -> python, NaN/inf -> None."""
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if isinstance(value, np.ndarray):
        return _clean(value.tolist())
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        f = float(value)
        return f if math.isfinite(f) else None
    return value


@dataclass(frozen=True)
class TruthBelief:
    """A drill's extra section: what the planners believed next to the truth.

    Per update (same length as the game's updates): ``lambda2_believed`` and
    ``per_update`` (the plan's ``latency_ms``, ``lambda2_expected``, ``lost``,
    ``stale``). ``converged_at_strict`` is the equilibrium at the mission's tolerance;
    the game's ``converged_at`` is then the one at ``noise_tolerance``, which GNSS noise
    (relative ``noise_floor`` of lambda_2) cannot fake.
    """

    lambda2_believed: tuple[float, ...]
    converged_at_strict: int | None
    noise_floor: float
    noise_tolerance: float
    per_update: tuple[Mapping[str, Any], ...] = ()


def _target(a: AttackResolution | Any, ids: tuple[str, ...]) -> Any:
    t = a.target
    return [ids[t[0]], ids[t[1]]] if isinstance(t, tuple) else ids[t]


def attack_entry(a: AttackResolution, ids: tuple[str, ...]) -> dict:
    """``{"kind": ..., "target": ...}`` of an attack in force, as the contract shows it."""
    return {"kind": a.kind, "target": _target(a, ids)}


def attack_analysis(a: AttackResolution, result: GameResult) -> dict:
    """The attack's choice: the paper's best-scored candidates with bound and exact lambda_2."""
    ids = result.vehicles
    start = a.spec.start_update
    ranked = sorted(a.candidates, key=lambda c: -c.score)[:TOP_CANDIDATES]
    worst_exact = min(a.candidates, key=lambda c: c.exact_lambda2) if a.candidates else None
    rec = resilience(result.lambda2, start, result.initial_lambda2) \
        if start <= len(result.updates) else None
    return {
        "kind": a.kind, "start_update": start, "duration_updates": a.spec.duration_updates,
        "target": _target(a, ids), "chosen": a.chosen,
        "candidates": [{"target": _target(c, ids), "score": c.score, "bound": c.bound,
                        "exact_lambda2": c.exact_lambda2} for c in ranked],
        "truly_worst": None if worst_exact is None else {
            "target": _target(worst_exact, ids), "exact_lambda2": worst_exact.exact_lambda2},
        "resilience": None if rec is None else {
            "pre_attack": rec.pre_attack, "drop_at_onset": rec.drop_at_onset,
            "worst": rec.worst, "updates_to_recover": rec.updates_to_recover,
            "recovered_fraction": rec.recovered_fraction},
    }


def results_dict(result: GameResult, mission: Mission, extra: dict | None = None,
                 truth: TruthBelief | None = None) -> dict:
    """The results.json document of a game played by ``simulate`` or recorded by a drill.

    Parameters
    ----------
    result : GameResult
        The updates (a drill's carry TRUE lambda_2), attacks and equilibrium.
    mission : Mission
        Name, file and tolerance of the game.
    extra : dict, optional
        Bookkeeping fields added at the top level (``run``, ``wall_s``, processes, ...).
    truth : TruthBelief, optional
        A drill's belief section: adds ``lambda2_truth`` and ``lambda2_believed`` (top
        level and per update), the plan fields per update, ``converged_at_strict``,
        ``noise_floor`` and ``noise_tolerance``.
    """
    ids = result.vehicles
    n = len(result.updates)
    if truth is not None and (len(truth.lambda2_believed) != n
                              or len(truth.per_update) not in (0, n)):
        raise ValueError(f"truth/belief section does not cover the {n} updates")
    updates = []
    for i, u in enumerate(result.updates):
        in_force = [attack_entry(a, ids) for a in u.attacks]
        row = {
            "k": u.k, "team": u.team, "lambda2": u.lambda2, "lambda2_before": u.lambda2_before,
            "sdp_alpha": u.sdp_alpha, "status": u.status, "reason": u.reason,
            "solve_ms": u.solve_ms, "solver_ms": u.solver_ms, "positions": u.positions_m,
            "attack": in_force[0] if in_force else None, "attacks": in_force,
        }
        if truth is not None:
            row["lambda2_truth"] = u.lambda2
            row["lambda2_believed"] = truth.lambda2_believed[i]
            row.update(truth.per_update[i] if truth.per_update else {})
        updates.append(row)
    optimum = result.team_optimal_lambda2
    final = float(result.lambda2[-1]) if len(result.updates) else result.initial_lambda2
    doc = {
        "schema_version": SCHEMA_VERSION,
        "mission": mission.name, "mission_file": mission.source,
        "vehicles": list(ids), "teams": list(result.teams),
        "initial_positions": result.initial_positions_m,
        "initial_lambda2": result.initial_lambda2,
        "final_lambda2": final,
        "updates": updates,
        "converged_at": result.converged_at, "round_slots": result.round_slots,
        "tolerance": mission.game.tolerance,
        "team_optimal_lambda2": optimum,
        "equilibrium_fraction_of_team_optimal": None if not optimum else final / optimum,
        "attack_analysis": [attack_analysis(a, result) for a in result.attacks],
    }
    if truth is not None:
        doc.update({
            "lambda2_truth": result.lambda2, "lambda2_believed": truth.lambda2_believed,
            "converged_at_strict": truth.converged_at_strict, "noise_floor": truth.noise_floor,
            "noise_tolerance": truth.noise_tolerance,
        })
    doc.update(extra or {})
    return _clean(doc)


def write_results(path: Path, doc: dict) -> Path:
    """Write a results document as indented JSON; returns the path."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    return path


REQUIRED_TOP = ("vehicles", "teams", "initial_lambda2", "updates", "converged_at",
                "team_optimal_lambda2")
REQUIRED_UPDATE = ("k", "team", "lambda2", "sdp_alpha", "status", "solve_ms", "solver_ms",
                   "positions", "attack")


def check_results(doc: dict) -> list[str]:
    """Problems of a results document against the contract (empty when it conforms)."""
    problems = [f"missing {k}" for k in REQUIRED_TOP if k not in doc]
    n = len(doc.get("vehicles", []))
    if len(doc.get("teams", [])) != n:
        problems.append("teams and vehicles differ in length")
    for i, u in enumerate(doc.get("updates", [])):
        problems += [f"updates[{i}] missing {k}" for k in REQUIRED_UPDATE if k not in u]
        if u.get("k") != i + 1:
            problems.append(f"updates[{i}].k is {u.get('k')}, expected {i + 1}")
        pos = u.get("positions", [])
        if len(pos) != n or any(len(p) != 3 for p in pos):
            problems.append(f"updates[{i}].positions is not {n} x 3")
        a = u.get("attack")
        if a is not None and (set(a) != {"kind", "target"} or a["kind"] not in tuple(AttackKind)):
            problems.append(f"updates[{i}].attack malformed: {a}")
    return problems
