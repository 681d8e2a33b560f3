"""The two-team game: attacks resolved, best responses in turn, equilibrium detection."""

from __future__ import annotations

import logging
from collections.abc import Callable, Collection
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
from groundstation.model.solver_state import SolverState, restore, snapshot
from groundstation.model.spec import GameSpec
from groundstation.model.vocab import UpdateStatus

if TYPE_CHECKING:
    from groundstation.model.first_order import FirstOrderPlanner

log = logging.getLogger(__name__)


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


def _started(spec: GameSpec, updates: int) -> tuple[AttackSpec, ...]:
    """``spec``'s attacks that start by update ``updates``, in the order play resolves them."""
    return tuple(sorted((a for a in spec.attacks if a.start_update <= updates),
                        key=lambda a: a.start_update))


@dataclass(frozen=True, eq=False)
class GamePrefix:
    """A game's first ``updates`` updates as :func:`play` left them, to continue from.

    ``spec`` is the game that played them, ``positions_m`` (n, 3) where every robot is
    after them, ``records`` those updates, ``attacks`` the attacks resolved in them,
    ``answers`` the planner's answers by question (a game does not ask one twice) and
    ``solvers`` the planner's solvers after them (:mod:`.solver_state`; None for a planner
    whose answers depend on more than its inputs).
    """

    spec: GameSpec
    updates: int
    positions_m: np.ndarray
    records: tuple[UpdateRecord, ...]
    attacks: tuple[AttackResolution, ...]
    answers: dict[tuple, Response]
    solvers: SolverState | None

    def check(self, spec: GameSpec, updates: int) -> None:
        """Raise ValueError unless ``spec``, played for ``updates`` updates, begins with
        this prefix: the same game but for attacks that start after it, and no longer than
        the game.
        """
        if self.updates > updates:
            raise ValueError(f"a prefix of {self.updates} updates is longer than the game "
                             f"({updates})")
        if spec.with_attacks(()) != self.spec.with_attacks(()) or \
                _started(spec, self.updates) != _started(self.spec, self.updates):
            raise ValueError(f"not a prefix of this game: another game, or other attacks in "
                             f"its first {self.updates} updates")


@dataclass(frozen=True)
class GameResult:
    """A played game (or a drill's record of one); ``prefixes`` are those :func:`play` was
    asked to record."""

    vehicles: tuple[str, ...]
    teams: tuple[str, ...]
    initial_positions_m: np.ndarray
    initial_lambda2: float
    updates: tuple[UpdateRecord, ...]
    converged_at: int | None
    round_slots: int
    team_optimal_lambda2: float | None = None
    attacks: tuple[AttackResolution, ...] = field(default_factory=tuple)
    prefixes: tuple[GamePrefix, ...] = field(default_factory=tuple, repr=False)

    @property
    def lambda2(self) -> np.ndarray:
        """(N,) lambda_2 after each update."""
        return np.array([u.lambda2 for u in self.updates])


def planner_for(spec: GameSpec, wall_budget_s: float | None = None) -> Planner | FirstOrderPlanner:
    """The game's planner: the SDP :class:`Planner` (with the game's SDP options) or the
    :class:`FirstOrderPlanner`, as ``spec.planner_method`` says, with its laws and limits;
    ``wall_budget_s`` the first-order response's wall budget (a planner on a clock; the SDP
    has none: one solve)."""
    if spec.planner_method == "first_order":  # its scipy.sparse imports only when used
        from groundstation.model.first_order import FirstOrderPlanner

        return FirstOrderPlanner(spec.team_array, spec.links, spec.limits, spec.retries,
                                 wall_budget_s=wall_budget_s)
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
         with_team_optimal: bool = True, start: GamePrefix | None = None,
         prefixes_at: Collection[int] = ()) -> GameResult:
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
        Called with each :class:`UpdateRecord` as it is played (progress views); with
        ``start``, first with each of the prefix's.
    with_team_optimal : bool
        Also compute the centralized benchmark (attack-free games only).
    start : GamePrefix, optional
        Continue from another game's first updates instead of playing them again (a
        mission's attacked games from its attack-free one, up to the update before their
        attacks start). The result is the replayed game's, bit for bit: the planner's
        solvers are put back as the prefix left them (:mod:`.solver_state`); where that is
        impossible (another planner, one whose answers depend on more than its inputs, or
        solvers dropped since by :meth:`Planner.fresh`) the prefix is played again.
    prefixes_at : collection of int
        Updates after which to record a :class:`GamePrefix` (in ``GameResult.prefixes``).

    Returns
    -------
    GameResult
        Every update, the resolved attacks and the equilibrium update.

    Raises
    ------
    ValueError
        If ``start`` is not a prefix of this game (see :meth:`GamePrefix.check`).
    """
    planner = planner or planner_for(spec)
    n_updates = updates or spec.updates
    # a planner whose answer depends on its inputs alone is not asked the same question
    # twice: at a fixed point every round repeats the last one (the same positions and
    # faults for each team), and those updates cost the most (a rejected step, re-solved
    # retries + 1 times before "kept")
    deterministic = getattr(planner, "deterministic", False)
    if start is not None:
        start.check(spec, n_updates)
    if start is not None and deterministic and restore(planner, start.solvers):
        x, first = start.positions_m.copy(), start.updates + 1
        records, resolved = list(start.records), list(start.attacks)
        memo: dict[tuple, Response] | None = dict(start.answers)
        if on_update is not None:
            for rec in records:
                on_update(rec)
    else:
        if start is not None:
            log.debug("the prefix of %d updates cannot continue on this planner: replayed",
                      start.updates)
        if hasattr(planner, "fresh"):
            planner.fresh()  # the outcome depends on this game's inputs alone
        x, first, records, resolved = spec.start_m, 1, [], []
        memo = {} if deterministic else None
    pending = sorted((a for a in spec.attacks if a.start_update >= first),
                     key=lambda a: a.start_update)
    prefixes = []
    for k in range(first, n_updates + 1):
        for asked in [a for a in pending if a.start_update == k]:
            resolved.append(resolve_attack(asked, spec, x,
                                           faults([a for a in resolved if a.active_at(k)])))
        rec, x = _update(spec, planner, k, x, [a for a in resolved if a.active_at(k)], memo)
        records.append(rec)
        if on_update is not None:
            on_update(rec)
        if k in prefixes_at:
            prefixes.append(GamePrefix(spec, k, x.copy(), tuple(records), tuple(resolved),
                                       dict(memo or {}), snapshot(planner)))
    conv = converged_at([r.lambda2_before for r in records], [r.lambda2 for r in records],
                        spec.round_slots, spec.tolerance,
                        [r.status == UpdateStatus.CONNECTING for r in records])
    optimum = None
    if with_team_optimal and not spec.attacks:
        optimum = team_optimum(planner, spec, x)
    return GameResult(spec.vehicle_ids, spec.team_of, spec.start_m, spec.lambda2(spec.start_m),
                      tuple(records), conv, spec.round_slots, optimum, tuple(resolved),
                      tuple(prefixes))


def _update(spec: GameSpec, planner: Planner, k: int, x: np.ndarray,
            active: list[AttackResolution], memo: dict[tuple, Response] | None
            ) -> tuple[UpdateRecord, np.ndarray]:
    """Play update ``k`` from positions ``x`` with the ``active`` attacks in force: its
    record and the positions after it."""
    damage = faults(active)
    before = spec.lambda2(x, damage)
    team = spec.playing_team(k)
    if team is None:
        return UpdateRecord(k, None, before, before, float("nan"), UpdateStatus.IDLE, "", 0.0,
                            0.0, x.copy(), tuple(active)), x
    movers = np.flatnonzero(spec.team_array == team)
    key = (team, x.tobytes(), damage)
    hit = memo.get(key) if memo is not None else None
    if hit is None:
        r = planner.best_response(x, movers, damage)
        if memo is not None:
            memo[key] = r
    else:  # the same question as before: its answer, at no cost
        r = replace(hit, positions_m=hit.positions_m.copy(), solve_ms=0.0, solver_ms=0.0)
    return UpdateRecord(k, spec.team_names[team], before, r.lambda2_after, r.sdp_alpha,
                        r.status, r.reason, r.solve_ms, r.solver_ms, r.positions_m.copy(),
                        tuple(active)), r.positions_m


def team_optimum(planner: Planner, spec: GameSpec, equilibrium_m: np.ndarray) -> float:
    """Centralized benchmark: best of the joint SDP iterated from the start and from the
    equilibrium (both local optima of a non-convex problem; the second is never below
    the equilibrium)."""
    tol = spec.tolerance / 10.0
    _, from_start = team_optimal(planner, spec.start_m, tol)
    _, from_eq = team_optimal(planner, equilibrium_m, tol)
    return max(from_start, from_eq)
