"""The two-team game: attacks resolved, best responses in turn, equilibrium detection."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from groundstation.model import attacks as atk
from groundstation.model.attacks import AttackKind
from groundstation.model.faults import NO_FAULTS, Faults, union
from groundstation.model.graph import apply_faults
from groundstation.model.metrics import converged_at
from groundstation.model.planning import Planner, Response, team_optimal
from groundstation.model.schedule import WORST, AttackSpec
from groundstation.model.spec import GameSpec
from groundstation.model.vocab import UpdateStatus

if TYPE_CHECKING:
    from groundstation.model.first_order import FirstOrderPlanner


@dataclass(frozen=True)
class AttackResolution:
    """An attack as asked for (``spec``) and how it was resolved on the network.

    ``target`` is the robot index (gps, dos) or index pair (jam) attacked,
    ``chosen`` "worst" (the paper's criterion picked it) or "named" (the spec did),
    ``candidates`` every candidate with the paper's score, bound and exact lambda_2.
    """

    spec: AttackSpec
    target: int | tuple[int, int]
    chosen: str
    candidates: tuple[atk.Candidate, ...] = ()

    @property
    def kind(self) -> AttackKind:
        return self.spec.kind

    def active_at(self, k: int) -> bool:
        """True during 1-based update ``k``."""
        return self.spec.active_at(k)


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
    attacks: tuple[AttackResolution, ...]


@dataclass(frozen=True)
class GameResult:
    """A played game (or a drill's record of one)."""

    vehicles: tuple[str, ...]
    teams: tuple[str, ...]
    initial_positions_m: np.ndarray
    initial_lambda2: float
    updates: tuple[UpdateRecord, ...]
    converged_at: int | None
    round_slots: int
    team_optimal_lambda2: float | None = None
    attacks: tuple[AttackResolution, ...] = field(default_factory=tuple)

    @property
    def lambda2(self) -> np.ndarray:
        """(N,) lambda_2 after each update."""
        return np.array([u.lambda2 for u in self.updates])


def planner_for(spec: GameSpec) -> Planner | FirstOrderPlanner:
    """The game's planner: the SDP :class:`Planner` (with the game's SDP options) or the
    :class:`FirstOrderPlanner`, as ``spec.planner_method`` says, with its laws and limits."""
    if spec.planner_method == "first_order":  # its scipy.sparse imports only when used
        from groundstation.model.first_order import FirstOrderPlanner

        return FirstOrderPlanner(spec.team_array, spec.links, spec.limits, spec.retries)
    return Planner(spec.team_array, spec.links, spec.limits, spec.retries, spec.edm_condition,
                   subspace=spec.lmi_subspace)


def resolve_attack(spec: AttackSpec, game: GameSpec, positions_m: np.ndarray,
                   in_force: Faults = NO_FAULTS) -> AttackResolution:
    """Resolve ``spec``'s target on the network as it stands (with ``in_force`` already
    done to it).

    Raises
    ------
    ValueError
        If ``spec`` asks for the worst target and there is nothing to attack.
    """
    a, keep = apply_faults(game.weights(positions_m), in_force.cut_links, in_force.removed)
    mapped = []
    for c in atk.candidates(spec.kind, a):
        t = (int(keep[c.target[0]]), int(keep[c.target[1]])) if isinstance(c.target, tuple) \
            else int(keep[c.target])
        mapped.append(atk.Candidate(c.kind, t, c.score, c.bound, c.exact_lambda2))
    if spec.target == WORST:
        if not mapped:
            raise ValueError(f"attack {spec.kind} at update {spec.start_update}: nothing to attack")
        return AttackResolution(spec, max(mapped, key=lambda c: c.score).target, "worst",
                                tuple(mapped))
    return AttackResolution(spec, spec.target, "named", tuple(mapped))


def faults(active: list[AttackResolution]) -> Faults:
    """What the attacks in force do to the network, each by its kind's row of
    :data:`~groundstation.model.attacks.ATTACKS`."""
    return union(atk.attack_model(a.kind).effect(a.target) for a in active)


def play(spec: GameSpec, planner: Planner | None = None, updates: int | None = None,
         on_update: Callable[[UpdateRecord], None] | None = None,
         with_team_optimal: bool = True) -> GameResult:
    """Play a game in one process.

    Parameters
    ----------
    spec : GameSpec
        Teams, schedules, link laws, limits and attacks.
    planner : Planner, optional
        Reuse compiled SDPs across games; built from ``spec`` if absent.
    updates : int, optional
        Number of update slots (default: the spec's).
    on_update : callable, optional
        Called with each :class:`UpdateRecord` as it is played (progress views).
    with_team_optimal : bool
        Also compute the centralized benchmark (attack-free games only).

    Returns
    -------
    GameResult
        Every update, the resolved attacks and the equilibrium update.
    """
    planner = planner or planner_for(spec)
    if hasattr(planner, "fresh"):
        planner.fresh()  # the outcome depends on this game's inputs alone
    n_updates = updates or spec.updates
    x = spec.start_m
    team_index = spec.team_array
    lam_init = spec.lambda2(x)
    resolved: list[AttackResolution] = []
    pending = sorted(spec.attacks, key=lambda a: a.start_update)
    records = []
    # a planner whose answer depends on its inputs alone is not asked the same question
    # twice: at a fixed point every round repeats the last one (the same positions and
    # faults for each team), and those updates cost the most (a rejected step, re-solved
    # retries + 1 times before "kept")
    memo: dict[tuple, Response] | None = {} if getattr(planner, "deterministic", False) \
        else None
    for k in range(1, n_updates + 1):
        for asked in [a for a in pending if a.start_update == k]:
            resolved.append(resolve_attack(asked, spec, x,
                                           faults([a for a in resolved if a.active_at(k)])))
        active = [a for a in resolved if a.active_at(k)]
        damage = faults(active)
        before = spec.lambda2(x, damage)
        team = spec.playing_team(k)
        if team is None:
            rec = UpdateRecord(k, None, before, before, float("nan"), UpdateStatus.IDLE, "", 0.0,
                               0.0, x.copy(), tuple(active))
        else:
            movers = np.flatnonzero(team_index == team)
            key = (team, x.tobytes(), damage)
            hit = memo.get(key) if memo is not None else None
            if hit is None:
                r = planner.best_response(x, movers, damage)
                if memo is not None:
                    memo[key] = r
            else:  # the same question as before: its answer, at no cost
                r = replace(hit, positions_m=hit.positions_m.copy(), solve_ms=0.0, solver_ms=0.0)
            x = r.positions_m
            rec = UpdateRecord(k, spec.team_names[team], before, r.lambda2_after, r.sdp_alpha,
                               r.status, r.reason, r.solve_ms, r.solver_ms, x.copy(), tuple(active))
        records.append(rec)
        if on_update is not None:
            on_update(rec)
    conv = converged_at([r.lambda2_before for r in records], [r.lambda2 for r in records],
                        spec.round_slots, spec.tolerance,
                        [r.status == UpdateStatus.CONNECTING for r in records])
    optimum = None
    if with_team_optimal and not spec.attacks:
        optimum = team_optimum(planner, spec, x)
    return GameResult(spec.vehicle_ids, spec.team_of, spec.start_m, lam_init, tuple(records),
                      conv, spec.round_slots, optimum, tuple(resolved))


def team_optimum(planner: Planner, spec: GameSpec, equilibrium_m: np.ndarray) -> float:
    """Centralized benchmark: best of the joint SDP iterated from the start and from the
    equilibrium (both local optima of a non-convex problem; the second is never below
    the equilibrium)."""
    tol = spec.tolerance / 10.0
    _, from_start = team_optimal(planner, spec.start_m, tol)
    _, from_eq = team_optimal(planner, equilibrium_m, tol)
    return max(from_start, from_eq)
