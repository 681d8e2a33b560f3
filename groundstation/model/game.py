"""The two-team game: schedules, attacks, best responses in turn, equilibrium detection."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from groundstation.mission import AttackConfig, Mission, attack_window
from groundstation.model import attacks as atk
from groundstation.model.graph import apply_faults
from groundstation.model.links import weight_matrix
from groundstation.model.planning import DISCONNECTED, Limits, Planner, team_optimal, true_lambda2


@dataclass(frozen=True)
class ResolvedAttack:
    """An attack with its target resolved to robot indices, and the analysis behind it."""

    kind: str
    start_update: int
    duration_updates: int | None
    target: int | tuple[int, int]
    chosen: str  # "worst" (the paper's criterion) or "named"
    candidates: tuple[atk.Candidate, ...] = ()

    def active_at(self, k: int) -> bool:
        return attack_window(self.start_update, self.duration_updates, k)


@dataclass(frozen=True)
class UpdateRecord:
    """One update slot: who played, what happened, where everyone is afterwards."""

    k: int
    team: str | None
    lambda2_before: float
    lambda2: float
    sdp_alpha: float
    status: str
    reason: str
    solve_ms: float
    solver_ms: float
    positions_m: np.ndarray
    attacks: tuple[ResolvedAttack, ...]


@dataclass(frozen=True)
class GameResult:
    """A played game."""

    vehicles: tuple[str, ...]
    teams: tuple[str, ...]
    initial_positions_m: np.ndarray
    initial_lambda2: float
    updates: tuple[UpdateRecord, ...]
    converged_at: int | None
    round_slots: int
    team_optimal_lambda2: float | None = None
    attacks: tuple[ResolvedAttack, ...] = field(default_factory=tuple)

    @property
    def lambda2(self) -> np.ndarray:
        """(N,) lambda_2 after each update."""
        return np.array([u.lambda2 for u in self.updates])


def planner_for(mission: Mission) -> Planner:
    """A :class:`Planner` with the mission's limits."""
    limits = Limits(tuple(t.min_separation_m for t in mission.teams),
                    tuple(t.altitude_m for t in mission.teams), mission.game.max_step_m)
    return Planner(mission.team_index, mission.links, limits, mission.game.retries,
                   mission.game.edm_condition, subspace=mission.game.lmi_subspace)


def playing_team(mission: Mission, k: int) -> int | None:
    """Index of the team that plays update ``k`` (1-based), or None for an idle slot."""
    for i, t in enumerate(mission.teams):
        if t.plays_in(k - 1):
            return i
    return None


def round_slots(mission: Mission) -> int:
    """Slots in which every team plays once: lcm of the periods."""
    return math.lcm(*(t.period for t in mission.teams))


def resolve_attack(cfg: AttackConfig, mission: Mission, positions_m: np.ndarray,
                   cut: list[tuple[int, int]], removed: list[int]) -> ResolvedAttack:
    """Resolve ``cfg``'s target on the network as it stands (with faults already in force)."""
    ids = mission.vehicle_ids
    w = weight_matrix(positions_m, mission.team_index, mission.links)
    a, keep = apply_faults(w, cut, removed)
    found = atk.candidates(cfg.kind, a)
    mapped = []
    for c in found:
        t = (int(keep[c.target[0]]), int(keep[c.target[1]])) if isinstance(c.target, tuple) \
            else int(keep[c.target])
        mapped.append(atk.Candidate(c.kind, t, c.score, c.bound, c.exact_lambda2))
    if cfg.target == "worst":
        if not mapped:
            raise ValueError(f"attack {cfg.kind} at update {cfg.start_update}: nothing to attack")
        target = max(mapped, key=lambda c: c.score).target
        chosen = "worst"
    elif isinstance(cfg.target, tuple):
        target = (ids.index(cfg.target[0]), ids.index(cfg.target[1]))
        chosen = "named"
    else:
        target = ids.index(cfg.target)
        chosen = "named"
    return ResolvedAttack(cfg.kind, cfg.start_update, cfg.duration_updates, target, chosen,
                          tuple(mapped))


def faults(active: list[ResolvedAttack]) -> tuple[list[int], list[tuple[int, int]], list[int]]:
    """Frozen robots, cut links and removed robots under the attacks in force."""
    frozen = [a.target for a in active if a.kind == "gps"]
    cut = [a.target for a in active if a.kind == "jam"]
    removed = [a.target for a in active if a.kind == "dos"]
    return frozen, cut, removed


def play(mission: Mission, planner: Planner | None = None, updates: int | None = None,
         on_update: Callable[[UpdateRecord], None] | None = None,
         with_team_optimal: bool = True) -> GameResult:
    """Play the mission's game in one process.

    Parameters
    ----------
    mission : Mission
        Teams, schedule, link laws and attacks.
    planner : Planner, optional
        Reuse compiled SDPs across games; built from the mission if absent.
    updates : int, optional
        Number of update slots (default: the mission's).
    on_update : callable, optional
        Called with each :class:`UpdateRecord` as it is played (progress views).
    with_team_optimal : bool
        Also compute the centralized benchmark (attack-free missions only).
    """
    planner = planner or planner_for(mission)
    n_updates = updates or mission.game.updates
    x = mission.positions_enu_m
    lam_init = true_lambda2(x, mission.team_index, mission.links)
    resolved: list[ResolvedAttack] = []
    pending = sorted(mission.attacks, key=lambda a: a.start_update)
    records = []
    for k in range(1, n_updates + 1):
        for cfg in [a for a in pending if a.start_update == k]:
            _, cut, removed = faults([a for a in resolved if a.active_at(k)])
            resolved.append(resolve_attack(cfg, mission, x, cut, removed))
        active = [a for a in resolved if a.active_at(k)]
        frozen, cut, removed = faults(active)
        before = true_lambda2(x, mission.team_index, mission.links, cut, removed)
        team = playing_team(mission, k)
        if team is None:
            rec = UpdateRecord(k, None, before, before, float("nan"), "idle", "", 0.0, 0.0,
                               x.copy(), tuple(active))
        else:
            movers = np.flatnonzero(mission.team_index == team)
            r = planner.best_response(x, movers, frozen, cut, removed)
            x = r.positions_m
            rec = UpdateRecord(k, mission.teams[team].name, before, r.lambda2_after,
                               r.sdp_alpha, r.status, r.reason, r.solve_ms, r.solver_ms,
                               x.copy(), tuple(active))
        records.append(rec)
        if on_update is not None:
            on_update(rec)
    rounds = round_slots(mission)
    conv = converged_at(records, rounds, mission.game.tolerance)
    optimum = None
    if with_team_optimal and not mission.attacks:
        optimum = team_optimum(planner, mission, x)
    return GameResult(mission.vehicle_ids, mission.team_of, mission.positions_enu_m,
                      lam_init, tuple(records), conv, rounds, optimum, tuple(resolved))


def improved(rec: UpdateRecord, tolerance: float) -> bool:
    """True if the update gained more than ``tolerance`` (relative), or closed gaps."""
    if rec.status == "connecting":
        return True
    return (rec.lambda2 - rec.lambda2_before) > tolerance * max(rec.lambda2_before, DISCONNECTED)


def converged_at(records: list[UpdateRecord], rounds: int, tolerance: float) -> int | None:
    """First update k after which a whole round of ``rounds`` slots brings no improvement.

    k = 0 means the start already was an equilibrium; None means no such round was seen.
    """
    flags = [improved(r, tolerance) for r in records]
    for k in range(0, len(records) - rounds + 1):
        if not any(flags[k:k + rounds]):
            return k
    return None


def team_optimum(planner: Planner, mission: Mission, equilibrium_m: np.ndarray) -> float:
    """Centralized benchmark: best of the joint SDP iterated from the start and from the
    equilibrium (both local optima of a non-convex problem; the second is never below
    the equilibrium)."""
    tol = mission.game.tolerance / 10.0
    _, from_start = team_optimal(planner, mission.positions_enu_m, tol)
    _, from_eq = team_optimal(planner, equilibrium_m, tol)
    return max(from_start, from_eq)
