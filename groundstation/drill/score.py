"""Drill scoring: TRUE lambda_2 from ``sim/**``, BELIEVED lambda_2 from ``picture/**``."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from groundstation.believed import Observed, PictureFeed, assemble, removed_by_alerts
from groundstation.drill.adversaries import AdversaryLog, resolutions
from groundstation.drill.signals import SignalLog
from groundstation.mission import Mission
from groundstation.model.faults import Faults
from groundstation.model.game import GameResult, UpdateRecord
from groundstation.model.metrics import converged_at
from groundstation.model.silence_detection import silent_weight
from groundstation.model.spec import GameSpec
from groundstation.model.vocab import UpdateStatus
from groundstation.protocol import picture
from groundstation.protocol.checks import Refusals, screened
from groundstation.protocol.sim import Truth
from groundstation.results.document import TruthBelief, results_dict


@dataclass
class Scoreboard:
    """Latest truth and picture of every vehicle, fed from Zenoh callbacks (thread-safe)."""

    mission: Mission
    stale_s: float = 3.0
    wall: Callable[[], float] = time.monotonic
    truth: dict[str, tuple[np.ndarray, float]] = field(default_factory=dict)
    dropped: int = 0  # malformed truth samples

    def __post_init__(self) -> None:
        self.lock = threading.Lock()
        self.spec = self.mission.game_spec()
        self.picture = PictureFeed(self.wall)
        self.adversary = AdversaryLog(self.spec.vehicle_ids, self.stale_s, self.wall)
        self.box = self.mission.box()
        self.signals = SignalLog(self.spec.vehicle_ids, self.box)
        self.refused = Refusals("drill scorer")  # well-formed truth it does not believe

    def on_truth(self, key: str, payload: bytes) -> None:
        t, why, detail = screened(Truth, key, payload, self.box)
        if t is None:
            if why == f"{Truth.KIND} malformed":
                self.dropped += 1
            else:  # a truth whose body is not its key's, or that no vehicle can have
                self.refused.refuse(key, why, detail)
            return
        with self.lock:
            self.truth[t.vehicle_id] = (np.array(t.position_enu_m), self.wall())

    def truth_state(self) -> tuple[np.ndarray, list[int]]:
        """Positions (n, 3) from truth (mission start where never seen) and the indices
        of vehicles without fresh truth (their simulator is down)."""
        ids = self.spec.vehicle_ids
        x = self.spec.start_m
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

    def lambda2_truth(self, t_s: float = float("inf")) -> float:
        """TRUE lambda_2 now, counting the attacks in force at mission time ``t_s``."""
        return self.sample(0, t_s)["lambda2_truth"]

    def sample(self, k: int, t_s: float | None = None) -> dict:
        """Update ``k`` as it stands: TRUE positions, TRUE lambda_2 (counting what the
        adversary really did during update ``k``, at ``t_s`` (default: the middle of its slot):
        jammed links cut, flooded robots removed, as simulate counts them), BELIEVED lambda_2
        and the attacks in force."""
        x, gone = self.truth_state()
        mid = (k - 0.5) * self.mission.game.slot_s if t_s is None else t_s
        in_force = self.adversary.in_force(mid)
        reported = self.adversary.reported()  # what no adversary reported, the bus tells
        in_force += [a for a in self.signals.in_force(mid) if a not in reported]
        damage = AdversaryLog.faults(in_force) | Faults(removed=gone)
        return {"k": k, "positions": x.tolist(),
                "lambda2_truth": self.spec.lambda2(x, damage),
                "lambda2_believed": self.lambda2_believed(), "attacks": in_force}

    def lambda2_believed(self) -> float:
        """BELIEVED lambda_2: the picture's tracks and neighbour tables as the planners plan
        on them (a spoofed robot's track is already its radio estimate; a robot a flooding
        alert is in force for is removed, as TRUE removes a flooded one)."""
        now = self.wall()
        tracks, _ = self.picture.snapshot()
        flooded = removed_by_alerts(self.picture.alert_log(), self.spec)
        obs = {v: Observed(tr.position_enu_m, tr.neighbours,
                           tr.healthy and now - seen <= self.stale_s and v not in flooded)
               for v, (tr, seen) in tracks.items()}
        view = assemble(self.spec, obs, silent_weight(self.mission.radio.quality_noise))
        return self.spec.lambda2(view.positions_m, view.faults)

    def vehicle_rows(self) -> list[tuple[str, str, str, int, bool]]:
        """(vehicle, mode, armed, links heard, healthy) per vehicle, from the picture."""
        rows = []
        tracks, _ = self.picture.snapshot()
        for v in self.mission.vehicle_ids:
            tr = tracks.get(v)
            if tr is None:
                rows.append((v, "-", "-", 0, False))
            else:
                p, seen = tr
                rows.append((v, p.mode, "armed" if p.armed else "disarmed",
                             len(p.neighbours), p.healthy and self.wall() - seen <= self.stale_s))
        return rows


def noise_floor(spec: GameSpec, positions_m: np.ndarray, samples: int = 200,
                seed: int = 0) -> float:
    """Relative standard deviation of lambda_2 that GNSS noise alone causes at ``positions_m``.

    Each team's ``gnss_noise_m`` per axis (not vertically for a team held on the ground,
    whose altitude band is a single value): a planner that sees its robots through such
    fixes cannot tell gains below a couple of these from noise. 0 when the network is
    disconnected or nobody is noisy.
    """
    rng = np.random.default_rng(seed)
    noise = spec.gnss_noise_m or (0.0,) * len(spec.team_names)
    sigma = np.array([[noise[t]] * 3 for t in spec.team_index], dtype=float)
    for i, t in enumerate(spec.team_index):
        lo, hi = spec.limits.altitude_m[t]
        if lo == hi:
            sigma[i, 2] = 0.0
    lam = spec.lambda2(positions_m)
    if lam <= 0 or not sigma.any():
        return 0.0
    draws = [spec.lambda2(positions_m + rng.normal(0.0, 1.0, positions_m.shape) * sigma)
             for _ in range(samples)]
    return float(np.std(draws) / lam)


def missing_plans(spec: GameSpec, ks: list[int],
                  plans: dict[tuple[str, int], picture.PlanRecord]) -> list[int]:
    """The updates among ``ks`` whose playing team published no plan record (not played)."""
    missing = []
    for k in ks:
        i = spec.playing_team(k)
        if i is not None and (spec.team_names[i], k) not in plans:
            missing.append(k)
    return missing


def drill_document(mission: Mission, samples: list[dict], lam0: float, initial_x: np.ndarray,
                   plans: dict[tuple[str, int], picture.PlanRecord], extra: dict,
                   team_optimal_lambda2: float | None = None) -> dict:
    """results.json of a drill: the simulate document, with TRUE lambda_2 as the game's
    lambda_2, plus the truth/belief section.

    ``samples`` holds per update ``k``, ``positions`` and ``lambda2_truth`` and
    ``lambda2_believed`` (sampled just before the next slot); ``plans`` the planners'
    records by (team, k). ``converged_at`` is taken at the noise tolerance
    (``max(tolerance, 2 * noise_floor)``), ``converged_at_strict`` at the tolerance.
    """
    spec = mission.game_spec()
    records, per_update = [], []
    in_force, played = resolutions(spec.attacks, [s.get("attacks", []) for s in samples])
    before = lam0
    for s, attacks in zip(samples, in_force, strict=True):
        k = s["k"]
        i = spec.playing_team(k)
        team = None if i is None else spec.team_names[i]
        plan = plans.get((team, k)) if team else None
        status = plan.status if plan else (UpdateStatus.IDLE if team is None else UpdateStatus.NO_PLAN)
        nan = float("nan")
        records.append(UpdateRecord(
            k, team, before, s["lambda2_truth"],
            plan.sdp_alpha if plan and plan.sdp_alpha is not None else nan, status,
            plan.reason if plan else "", plan.solve_ms if plan else nan,
            plan.solver_ms if plan else nan, np.array(s["positions"], dtype=float), attacks))
        per_update.append({
            "latency_ms": plan.latency_ms if plan else None,
            "lambda2_expected": plan.lambda2_expected if plan else None,
            "lost": list(plan.lost) if plan else [], "stale": list(plan.stale) if plan else []})
        before = s["lambda2_truth"]
    series = [r.lambda2 for r in records]
    prior = [r.lambda2_before for r in records]
    rounds, tol = spec.round_slots, spec.tolerance
    floor = noise_floor(spec, records[-1].positions_m) if records else 0.0
    noise_tol = max(tol, 2.0 * floor)
    result = GameResult(spec.vehicle_ids, spec.team_of, np.asarray(initial_x, dtype=float), lam0,
                        tuple(records), converged_at(prior, series, rounds, noise_tol), rounds,
                        team_optimal_lambda2, attacks=played)
    truth = TruthBelief(tuple(s["lambda2_believed"] for s in samples),
                        converged_at(prior, series, rounds, tol), floor, noise_tol,
                        tuple(per_update))
    return results_dict(result, mission, extra, truth)
