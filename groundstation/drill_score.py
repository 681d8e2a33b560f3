"""Drill scoring: TRUE lambda_2 from ``sim/**``, BELIEVED lambda_2 from ``picture/**``."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from groundstation.mission import Mission
from groundstation.model.game import round_slots
from groundstation.model.planning import true_lambda2
from groundstation.protocol import picture
from groundstation.protocol.payload import PayloadError, decode
from groundstation.protocol.sim import Truth
from groundstation.view import Observed, assemble, believed_lambda2


@dataclass
class Scoreboard:
    """Latest truth and picture of every vehicle, fed from Zenoh callbacks (thread-safe)."""

    mission: Mission
    stale_s: float = 3.0
    wall: Callable[[], float] = time.monotonic
    truth: dict[str, tuple[np.ndarray, float]] = field(default_factory=dict)
    tracks: dict[str, tuple[picture.PictureTrack, float]] = field(default_factory=dict)
    plans: dict[tuple[str, int], picture.PlanRecord] = field(default_factory=dict)
    dropped: int = 0

    def __post_init__(self) -> None:
        self.lock = threading.Lock()

    def on_truth(self, key: str, payload: bytes) -> None:
        try:
            t = decode(Truth, payload)
        except PayloadError:
            self.dropped += 1
            return
        with self.lock:
            self.truth[t.vehicle_id] = (np.array(t.position_enu_m), self.wall())

    def on_picture(self, key: str, payload: bytes) -> None:
        try:
            msg = picture.decode_picture(payload)
        except PayloadError:
            self.dropped += 1
            return
        with self.lock:
            if isinstance(msg, picture.PictureTrack):
                self.tracks[msg.vehicle_id] = (msg, self.wall())
            else:
                self.plans[(msg.team, msg.k)] = msg

    def truth_state(self) -> tuple[np.ndarray, list[int]]:
        """Positions (n, 3) from truth (mission start where never seen) and the indices
        of vehicles without fresh truth (their simulator is down)."""
        ids = self.mission.vehicle_ids
        x = self.mission.positions_enu_m.copy()
        gone = []
        now = self.wall()
        with self.lock:
            for i, v in enumerate(ids):
                if v in self.truth:
                    x[i] = self.truth[v][0]
                    if now - self.truth[v][1] > self.stale_s:
                        gone.append(i)
                else:
                    gone.append(i)
        return x, gone

    def lambda2_truth(self) -> float:
        x, gone = self.truth_state()
        return true_lambda2(x, self.mission.team_index, self.mission.links, removed=gone)

    def lambda2_believed(self) -> float:
        now = self.wall()
        with self.lock:
            obs = {v: Observed(tr.position_enu_m, tr.neighbours,
                               tr.healthy and now - seen <= self.stale_s)
                   for v, (tr, seen) in self.tracks.items()}
        return believed_lambda2(self.mission, assemble(self.mission, obs))

    def vehicle_rows(self) -> list[tuple[str, str, str, int, bool]]:
        """(vehicle, mode, armed, links heard, healthy) per vehicle, from the picture."""
        rows = []
        with self.lock:
            for v in self.mission.vehicle_ids:
                tr = self.tracks.get(v)
                if tr is None:
                    rows.append((v, "-", "-", 0, False))
                else:
                    p, seen = tr
                    rows.append((v, p.mode, "armed" if p.armed else "disarmed",
                                 len(p.neighbours), p.healthy and self.wall() - seen <= self.stale_s))
        return rows


def converged_from_series(lam0: float, series: list[float], rounds: int,
                          tolerance: float) -> int | None:
    """First update after which a whole round brought no relative gain above ``tolerance``."""
    prev = [lam0] + series[:-1]
    gains = [(b - a) > tolerance * max(a, 1e-9) for a, b in zip(prev, series, strict=True)]
    for k in range(0, len(series) - rounds + 1):
        if not any(gains[k:k + rounds]):
            return k
    return None


def noise_floor(mission: Mission, positions_m: np.ndarray, samples: int = 200,
                seed: int = 0) -> float:
    """Relative standard deviation of lambda_2 that GNSS noise alone causes at ``positions_m``.

    Each team's ``gnss_noise_m`` per axis (not vertically for a team held on the ground):
    a planner that sees its robots through such fixes cannot tell gains below a couple
    of these from noise.
    """
    rng = np.random.default_rng(seed)
    sigma = np.array([[t.gnss_noise_m] * 3 for t in mission.teams for _ in t.positions_enu_m])
    for i, t in enumerate(mission.team_index):
        lo, hi = mission.teams[t].altitude_m
        if lo == hi:
            sigma[i, 2] = 0.0
    lam = true_lambda2(positions_m, mission.team_index, mission.links)
    if lam <= 0 or not sigma.any():
        return 0.0
    draws = [true_lambda2(positions_m + rng.normal(0.0, 1.0, positions_m.shape) * sigma,
                          mission.team_index, mission.links) for _ in range(samples)]
    return float(np.std(draws) / lam)


def drill_document(mission: Mission, samples: list[dict], lam0: float, initial_x: np.ndarray,
                   plans: dict[tuple[str, int], picture.PlanRecord], extra: dict) -> dict:
    """results.json of a drill: the contract of DESIGN.md plus truth and belief per update."""
    updates = []
    for s in samples:
        k = s["k"]
        team = next((t.name for t in mission.teams if t.plays_in(k - 1)), None)
        plan = plans.get((team, k)) if team else None
        updates.append({
            "k": k, "team": team, "lambda2": s["lambda2_truth"],
            "lambda2_truth": s["lambda2_truth"], "lambda2_believed": s["lambda2_believed"],
            "sdp_alpha": plan.sdp_alpha if plan else None,
            "status": plan.status if plan else ("idle" if team is None else "no plan received"),
            "reason": plan.reason if plan else "",
            "solve_ms": plan.solve_ms if plan else None,
            "solver_ms": plan.solver_ms if plan else None,
            "latency_ms": plan.latency_ms if plan else None,
            "lambda2_expected": plan.lambda2_expected if plan else None,
            "lost": list(plan.lost) if plan else [], "stale": list(plan.stale) if plan else [],
            "positions": s["positions"], "attack": None, "attacks": [],
        })
    series = [s["lambda2_truth"] for s in samples]
    rounds, tol = round_slots(mission), mission.game.tolerance
    floor = noise_floor(mission, np.array(samples[-1]["positions"])) if samples else 0.0
    noise_tol = max(tol, 2.0 * floor)
    strict = converged_from_series(lam0, series, rounds, tol)
    conv = converged_from_series(lam0, series, rounds, noise_tol)
    return {
        "schema_version": 1, "mission": mission.name, "mission_file": mission.source,
        "vehicles": list(mission.vehicle_ids), "teams": list(mission.team_of),
        "initial_positions": initial_x.tolist(), "initial_lambda2": lam0,
        "final_lambda2": series[-1] if series else lam0,
        "lambda2_truth": series, "lambda2_believed": [s["lambda2_believed"] for s in samples],
        "updates": updates, "converged_at": conv, "converged_at_strict": strict,
        "noise_floor": floor, "noise_tolerance": noise_tol, "round_slots": rounds,
        "tolerance": tol, "attack_analysis": [], **extra,
    }
