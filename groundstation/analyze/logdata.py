"""What the log readers hand to the analysis (pure data, no I/O): per-vehicle samples on one
time base, and what else a log says (planner updates, alerts, adversary reports, damage).

Every reader (``tlog_read`` for MAVLink ``.tlog`` files, ``mcap_read`` for a drill's
``drill.mcap``) returns a :class:`LogData`; :func:`merge` joins several. Times are seconds
on the log's time base: mission seconds where the source knows them (a drill), else Unix
seconds (``time_base`` says which). Positions are ENU metres from the analysis origin.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: ``LogData.time_base`` values.
MISSION, UNIX = "mission", "unix"


@dataclass(frozen=True)
class VehicleLog:
    """One vehicle's samples as its telemetry reported them (what it BELIEVED).

    ``t_s`` (m,) increasing and ``position_enu_m`` (m, 3) its fixes; ``table_t_s`` (p,)
    and ``tables`` (p dicts ``{neighbour id: measured quality}``) its neighbour tables (both
    empty when none was logged, e.g. a real PX4); ``modes`` ``(t_s, mode)`` at each change
    (``hold``, ``offboard``, ... or the autopilot's own name); ``notes`` ``(t_s, kind,
    detail)`` for what else it said: ``failsafe``, ``statustext``, ``signing_rejected``.
    ``source`` names the file it came from.
    """

    vehicle_id: str
    team: str
    t_s: np.ndarray
    position_enu_m: np.ndarray
    table_t_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    tables: tuple[dict[str, float], ...] = ()
    modes: tuple[tuple[float, str], ...] = ()
    notes: tuple[tuple[float, str, str], ...] = ()
    source: str = ""


@dataclass(frozen=True)
class PlanUpdate:
    """One planner update from the picture (``picture/<team>/plan``)."""

    team: str
    k: int
    t_s: float
    status: str
    lambda2_before: float
    lambda2_after: float
    solve_ms: float
    latency_ms: float


@dataclass(frozen=True)
class LoggedAlert:
    """One planner alert from the picture (``picture/<team>/alert``)."""

    team: str
    t_s: float
    k: int
    kind: str
    targets: tuple[str, ...]
    active: bool
    text: str


@dataclass(frozen=True)
class Damage:
    """A stretch of a log that could not be read: ``skipped_bytes`` from ``offset``."""

    source: str
    offset: int
    skipped_bytes: int
    reason: str


@dataclass(frozen=True)
class LogData:
    """Everything the readers found. ``truth`` holds TRUE positions where a drill recorded
    them (``sim/truth/*``), as VehicleLogs without tables; ``adversary`` the adversary's
    reports ``(t_s, action, targets, active)``; ``home_lla`` the first HOME_POSITION seen
    (lat deg, lon deg, alt m) or None."""

    time_base: str
    vehicles: dict[str, VehicleLog] = field(default_factory=dict)
    truth: dict[str, VehicleLog] = field(default_factory=dict)
    plans: tuple[PlanUpdate, ...] = ()
    alerts: tuple[LoggedAlert, ...] = ()
    adversary: tuple[tuple[float, str, tuple[str, ...], bool], ...] = ()
    damage: tuple[Damage, ...] = ()
    home_lla: tuple[float, float, float] | None = None


def merge(parts: list[LogData]) -> LogData:
    """One LogData from several (vehicles by id: a later part's samples are appended and
    re-sorted); ValueError when they are on different time bases."""
    if not parts:
        return LogData(MISSION)
    bases = {p.time_base for p in parts}
    if len(bases) != 1:
        raise ValueError(f"logs on different time bases ({', '.join(sorted(bases))})")
    vehicles: dict[str, VehicleLog] = {}
    truth: dict[str, VehicleLog] = {}
    for p in parts:
        for into, new in ((vehicles, p.vehicles), (truth, p.truth)):
            for v, log in new.items():
                into[v] = log if v not in into else _join(into[v], log)
    return LogData(
        parts[0].time_base, vehicles, truth,
        tuple(sorted((x for p in parts for x in p.plans), key=lambda u: (u.t_s, u.team))),
        tuple(sorted((x for p in parts for x in p.alerts), key=lambda a: a.t_s)),
        tuple(sorted((x for p in parts for x in p.adversary), key=lambda r: r[0])),
        tuple(d for p in parts for d in p.damage),
        next((p.home_lla for p in parts if p.home_lla is not None), None))


def _join(a: VehicleLog, b: VehicleLog) -> VehicleLog:
    t = np.concatenate([a.t_s, b.t_s])
    order = np.argsort(t, kind="stable")
    tt = np.concatenate([a.table_t_s, b.table_t_s])
    torder = np.argsort(tt, kind="stable")
    tables = a.tables + b.tables
    return VehicleLog(a.vehicle_id, a.team, t[order],
                      np.concatenate([a.position_enu_m, b.position_enu_m])[order],
                      tt[torder], tuple(tables[i] for i in torder),
                      tuple(sorted(a.modes + b.modes)), tuple(sorted(a.notes + b.notes)),
                      ", ".join(s for s in (a.source, b.source) if s))


@dataclass(frozen=True)
class Grid:
    """The logs resampled on one time grid (what ``timeline.resample`` returns).

    ``t_s`` (g,) grid times; ``vehicle_ids`` (n,) and ``team_index`` (n,) the vehicles the
    logs contain, in a fixed order (mission order where a mission is known);
    ``positions_enu_m`` (n, g, 3) each one's latest fix at or before the grid time, NaN
    while it is absent (before its first fix, or lost: no fix for ``lost_after_s``);
    ``present`` (n, g) bool; ``quality`` (g, n, n) ``Q[t, i, j]`` how well i heard j in its
    latest table (0: not heard), NaN where i has no table in force; ``has_tables`` (n,)
    whether i logged any neighbour table at all.
    """

    t_s: np.ndarray
    vehicle_ids: tuple[str, ...]
    team_index: np.ndarray
    positions_enu_m: np.ndarray
    present: np.ndarray
    quality: np.ndarray
    has_tables: np.ndarray
    lost_after_s: float = 3.0


@dataclass(frozen=True)
class Event:
    """One thing that happened: ``kind`` (see ``timeline.EVENT_KINDS``), the ``vehicles``
    it concerns (one, or the two ends of a link) and one line of ``detail``."""

    t_s: float
    kind: str
    vehicles: tuple[str, ...]
    detail: str = ""


def rebase(data: LogData, t0_unix_s: float, speedup: float) -> LogData:
    """``data`` on Unix seconds moved to mission seconds: ``(t - t0_unix_s) * speedup`` (a
    drill's ``t0_wall`` and ``speedup``); data already on mission time is returned as is."""
    if data.time_base == MISSION:
        return data

    def m(t: np.ndarray | float) -> np.ndarray | float:
        return (np.asarray(t, dtype=float) - t0_unix_s) * speedup if isinstance(
            t, np.ndarray) else (float(t) - t0_unix_s) * speedup

    def veh(v: VehicleLog) -> VehicleLog:
        return VehicleLog(v.vehicle_id, v.team, m(v.t_s), v.position_enu_m, m(v.table_t_s),
                          v.tables, tuple((m(t), x) for t, x in v.modes),
                          tuple((m(t), k, d) for t, k, d in v.notes), v.source)

    return LogData(
        MISSION, {k: veh(v) for k, v in data.vehicles.items()},
        {k: veh(v) for k, v in data.truth.items()},
        tuple(PlanUpdate(p.team, p.k, m(p.t_s), p.status, p.lambda2_before, p.lambda2_after,
                         p.solve_ms, p.latency_ms) for p in data.plans),
        tuple(LoggedAlert(a.team, m(a.t_s), a.k, a.kind, a.targets, a.active, a.text)
              for a in data.alerts),
        tuple((m(t), a, tg, on) for t, a, tg, on in data.adversary), data.damage, data.home_lla)
