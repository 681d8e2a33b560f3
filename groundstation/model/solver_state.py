"""What an SDP planner's solvers carry from one solve to the next: kept aside, and put back.

cvxpy keeps the Clarabel solver of a compiled problem's last solve and, at the next solve,
updates it with the new problem data. Clarabel keeps the equilibration (the row and column
scaling) it computed from the data it was built with and overwrites everything else, so a
solver's answer depends on two things only: the problem it was built from (the first solve
of its SDP since :meth:`~groundstation.model.planning.Planner.fresh`) and the problem it is
asked now, not on the problems solved in between. Two solvers built from different problems
answer the same question differently at the 1e-6 to 1e-4 level.

A game that continues another game's first updates (:func:`~groundstation.model.game.play`
with a prefix) therefore gives the same answers, bit for bit, as the game replayed from the
start when every solver it uses was built where the replay builds it: the SDPs the prefix
used keep the solvers the prefix built (still the same solver objects: none was rebuilt
since), and every other SDP forgets its solver, as :meth:`Planner.fresh` would have.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

log = logging.getLogger(__name__)

__all__ = ["SolverState", "restore", "snapshot"]


@dataclass(frozen=True, eq=False)
class SolverState:
    """The solvers a planner's compiled SDPs hold at one moment.

    ``planner`` is the planner they belong to; ``solvers`` maps each SDP's topology key (as
    in the planner's cache) to cvxpy's solver cache of that SDP at the time (solver name to
    solver object: the objects themselves, so that a later rebuild is told apart).
    """

    planner: Any
    solvers: tuple[tuple[tuple, tuple[tuple[str, Any], ...]], ...]


def _cache(planner: Any) -> dict | None:
    """The planner's compiled SDPs by topology, or None for a planner whose answers depend
    on more than its inputs (no ``deterministic``) or that compiles no SDP."""
    if not getattr(planner, "deterministic", False):
        return None
    cache = getattr(planner, "_cache", None)
    return cache if isinstance(cache, dict) else None


def snapshot(planner: Any) -> SolverState | None:
    """The solvers ``planner``'s SDPs hold now; None if its state cannot be kept (see
    :func:`restore`)."""
    cache = _cache(planner)
    if cache is None:
        return None
    held = tuple((key, tuple(sdp.problem._solver_cache.items())) for key, sdp in cache.items()
                 if sdp.problem._solver_cache)
    return SolverState(planner, held)


def restore(planner: Any, state: SolverState | None) -> bool:
    """Put ``planner``'s solvers back as ``state`` found them, if they can be.

    Every SDP that held a solver in ``state`` must still hold that same solver object (it
    may have solved other problems since: those leave no trace); every other SDP forgets
    its solver. Nothing is changed when that is impossible.

    Parameters
    ----------
    planner : Planner
        The planner of the game to continue.
    state : SolverState or None
        What :func:`snapshot` recorded.

    Returns
    -------
    bool
        True if the solvers are as ``state`` found them; False (nothing changed) if
        ``state`` is None or of another planner, or a solver it recorded has been dropped
        or rebuilt since (a :meth:`Planner.fresh`, a failed data update).
    """
    cache = _cache(planner)
    if cache is None or state is None or state.planner is not planner:
        return False
    held = dict(state.solvers)
    for key, solvers in held.items():
        sdp = cache.get(key)
        now = sdp.problem._solver_cache if sdp is not None else {}
        if len(now) != len(solvers) or any(now.get(name) is not s for name, s in solvers):
            log.debug("solver of SDP %s rebuilt or dropped since the snapshot", key)
            return False
    for key, sdp in cache.items():
        if key not in held:
            sdp.forget()
    return True
