"""What the model consumes: the game's limits and the whole game specification."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, replace

import numpy as np

from groundstation.model.faults import NO_FAULTS, Faults
from groundstation.model.graph import lambda2
from groundstation.model.links import LinkModel, weight_matrix
from groundstation.model.schedule import AttackSpec, TeamSchedule, playing_team, round_slots

#: Best-response methods: the paper's SDP, the sparse first-order ascent, or by size.
PLANNER_METHODS = ("sdp", "first_order", "auto")
#: "auto" plays the SDP up to this many robots in all, the first-order method above.
AUTO_SDP_MAX_ROBOTS = 24
#: The SDP is refused above this many robots (its memory grows like n^4).
SDP_MAX_ROBOTS = 60
#: The SDP's EDM condition: the paper's (one n x n cone), per neighbourhood (a
#: relaxation, docs/scale.md), or none. ``True`` is "full", ``False`` "off".
EDM_MODES = ("full", "reduced", "off")


def edm_mode(edm: bool | str) -> str:
    """One of :data:`EDM_MODES` from a mode or a bool (True is "full", False "off").

    Raises
    ------
    ValueError
        For anything else.
    """
    if edm is True or edm is False:
        return "full" if edm else "off"
    if edm not in EDM_MODES:
        raise ValueError(f"edm condition must be true, false or one of {', '.join(EDM_MODES)}, "
                         f"got {edm!r}")
    return str(edm)


@dataclass(frozen=True)
class Limits:
    """Per-team geometry limits, indexed by team label.

    ``min_separation_m[t]`` is team t's minimum distance between its own robots,
    ``altitude_m[t]`` its (low, high) band in metres, ``max_step_m`` the largest
    move of one robot in one update.
    """

    min_separation_m: tuple[float, ...]
    altitude_m: tuple[tuple[float, float], ...]
    max_step_m: float


@dataclass(frozen=True)
class GameSpec:
    """A two-team game as the model plays it, in plain tuples (no file, no names to resolve).

    Per vehicle (``vehicle_ids`` order): ``team_index`` (index into the per-team
    tuples) and ``start_positions_enu_m``. Per team: ``team_names``, ``schedules``,
    ``gnss_noise_m`` (per axis) and the entries of ``limits``. ``method`` picks the best
    response (one of :data:`PLANNER_METHODS`, see :attr:`planner_method`);
    ``edm_condition`` the SDP's EDM condition (:func:`edm_mode`).
    """

    vehicle_ids: tuple[str, ...]
    team_index: tuple[int, ...]
    team_names: tuple[str, ...]
    start_positions_enu_m: tuple[tuple[float, float, float], ...]
    links: LinkModel
    limits: Limits
    schedules: tuple[TeamSchedule, ...]
    updates: int
    tolerance: float
    retries: int = 4
    edm_condition: bool | str = True
    lmi_subspace: int = 0
    attacks: tuple[AttackSpec, ...] = ()
    gnss_noise_m: tuple[float, ...] = ()
    method: str = "auto"

    def __post_init__(self) -> None:
        n, teams = len(self.vehicle_ids), len(self.team_names)
        if len(self.team_index) != n or len(self.start_positions_enu_m) != n:
            raise ValueError("game spec: team_index, start_positions_enu_m and vehicle_ids differ "
                             "in length")
        if len(self.schedules) != teams or any(not 0 <= t < teams for t in self.team_index):
            raise ValueError("game spec: every team needs a schedule and every vehicle a team")
        if self.gnss_noise_m and len(self.gnss_noise_m) != teams:
            raise ValueError("game spec: gnss_noise_m needs one value per team")
        edm_mode(self.edm_condition)
        if self.method not in PLANNER_METHODS:
            raise ValueError(f"game spec: method must be one of {', '.join(PLANNER_METHODS)}, "
                             f"got {self.method!r}")
        if self.updates < 1 or self.tolerance < 0:
            raise ValueError(f"game spec: need updates >= 1 and tolerance >= 0, got "
                             f"{self.updates}, {self.tolerance}")

    @property
    def planner_method(self) -> str:
        """"sdp" or "first_order": ``method`` with "auto" resolved by the number of robots."""
        if self.method != "auto":
            return self.method
        return "sdp" if len(self.vehicle_ids) <= AUTO_SDP_MAX_ROBOTS else "first_order"

    @property
    def team_array(self) -> np.ndarray:
        """(n,) team index of each vehicle."""
        return np.array(self.team_index, dtype=int)

    @property
    def start_m(self) -> np.ndarray:
        """(n, 3) start positions, ENU metres."""
        return np.array(self.start_positions_enu_m, dtype=float)

    @property
    def team_of(self) -> tuple[str, ...]:
        """Team name of each vehicle."""
        return tuple(self.team_names[t] for t in self.team_index)

    @property
    def round_slots(self) -> int:
        """Slots in which every team plays once."""
        return round_slots(self.schedules)

    def playing_team(self, k: int) -> int | None:
        """Index of the team that plays 1-based update ``k``, None for an idle slot."""
        return playing_team(self.schedules, k)

    def weights(self, positions_m: np.ndarray) -> np.ndarray:
        """(n, n) link weights of the network at ``positions_m``."""
        return weight_matrix(positions_m, self.team_array, self.links)

    def lambda2(self, positions_m: np.ndarray, faults: Faults = NO_FAULTS) -> float:
        """lambda_2 of the network at ``positions_m`` (n, 3) with ``faults`` done to it (its
        cut links at weight 0, its removed vehicles gone)."""
        return lambda2(self.weights(positions_m), faults.cut_links, faults.removed)

    def with_attacks(self, attacks: Iterable[AttackSpec]) -> GameSpec:
        """The same game with other attacks."""
        return replace(self, attacks=tuple(attacks))
