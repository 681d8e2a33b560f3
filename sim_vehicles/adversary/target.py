"""Who an adversary attacks: the paper's worst case from the TRUE geometry, or a named target."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from groundstation.mission import Mission
from groundstation.model.attacks import AttackKind, worst_case
from groundstation.model.links import weight_matrix

WORST = "worst"
#: ``--victim team:NAME``: every vehicle of team NAME (one common counterfeit offset).
TEAM_PREFIX = "team:"


class TargetError(ValueError):
    """A target flag names no vehicle or link of the mission; the message is one line."""


def true_positions(mission: Mission, truth: Mapping[str, Sequence[float]]) -> np.ndarray | None:
    """(n, 3) TRUE positions in ``mission.vehicle_ids`` order, or None while one is unknown."""
    if any(v not in truth for v in mission.vehicle_ids):
        return None
    return np.array([truth[v] for v in mission.vehicle_ids], dtype=float)


def worst_target(kind: AttackKind | str, mission: Mission,
                 positions_enu_m: np.ndarray) -> tuple[str, ...]:
    """The paper's worst-case target of ``kind`` at these TRUE positions, as vehicle ids.

    Parameters
    ----------
    kind : AttackKind or str
        ``gps`` (argmax_i sum_j w_ij), ``jam`` (argmax w_ij (u_i - u_j)^2) or ``dos``
        (argmax_i sum_j w_ij (u_i - u_j)^2), u the Fiedler vector; first on ties.
    mission : Mission
        Its vehicle ids, team index and link laws.
    positions_enu_m : numpy.ndarray
        (n, 3) TRUE positions in ``mission.vehicle_ids`` order.

    Returns
    -------
    tuple of str
        ``(victim,)`` for gps and dos, ``(a, b)`` for jam.

    Raises
    ------
    TargetError
        If there is nothing to attack (a jam on a network without links).
    """
    adjacency = weight_matrix(np.asarray(positions_enu_m, dtype=float), mission.team_index,
                              mission.links)
    try:
        found = worst_case(kind, adjacency)
    except ValueError as exc:
        raise TargetError(str(exc)) from None
    ids = mission.vehicle_ids
    if isinstance(found.target, tuple):
        return tuple(ids[i] for i in found.target)
    return (ids[found.target],)


def parse_target(flag: str, text: str, mission: Mission, *, link: bool) -> tuple[str, ...] | None:
    """None for ``worst``; ``(id,)`` or, with ``link``, ``(a, b)`` from ``a-b``; else TargetError."""
    if text == WORST:
        return None
    parts = tuple(text.split("-")) if link else (text,)
    shape = "worst or ID-ID (e.g. uav6-ugv6)" if link else "worst or a vehicle id"
    if len(parts) != (2 if link else 1) or len(set(parts)) != len(parts):
        raise TargetError(f"{flag} must be {shape}, got {text!r}")
    for p in parts:
        if p not in mission.vehicle_ids:
            raise TargetError(f"{flag}: no vehicle {p!r} in {mission.source} "
                              f"(vehicles: {', '.join(mission.vehicle_ids)})")
    return parts


def parse_victims(flag: str, text: str, mission: Mission) -> tuple[str, ...] | None:
    """Like :func:`parse_target` for one vehicle, plus ``team:NAME``: every vehicle of that
    team, in mission order (``team:worst``: None, the worst victim's team is chosen at the
    start); TargetError for a team the mission does not have."""
    if not text.startswith(TEAM_PREFIX):
        return parse_target(flag, text, mission, link=False)
    name = text[len(TEAM_PREFIX):]
    if name == WORST:
        return None
    teams = [t.name for t in mission.teams]
    if name not in teams:
        raise TargetError(f"{flag}: no team {name!r} in {mission.source} "
                          f"(teams: {', '.join(teams)})")
    return mission.team(name).vehicle_ids
