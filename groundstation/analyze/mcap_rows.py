"""The rows an MCAP reader collected per vehicle, as :class:`VehicleLog` (mode changes,
armed notes, dropped-payload notes, planner tracks' lost/back notes)."""

from __future__ import annotations

from typing import Any

import numpy as np

from groundstation.analyze.logdata import VehicleLog


def _changes(rows: list[Any], mode_at: int, armed_at: int) -> tuple[list, list]:
    """Mode changes ``(t_s, mode)`` and armed/disarmed notes of time-sorted rows."""
    modes: list[tuple[float, str]] = []
    notes: list[tuple[float, str, str]] = []
    mode = armed = None
    for r in rows:
        if r[mode_at] != mode:
            mode = r[mode_at]
            modes.append((r[0], mode))
        if r[armed_at] != armed and (armed is not None or r[armed_at]):
            notes.append((r[0], "armed" if r[armed_at] else "disarmed", ""))
        armed = r[armed_at]
    return modes, notes


def state_log(v: str, team: str, rows: list[Any], source: str) -> VehicleLog:
    rows.sort(key=lambda r: r[0])
    t = np.array([r[0] for r in rows], dtype=float)
    modes, notes = _changes(rows, 3, 4)
    dropped = 0
    for r in rows:
        if r[5] > dropped:
            notes.append((r[0], "dropped_payloads", str(r[5] - dropped)))
        dropped = max(dropped, r[5])
    notes.sort(key=lambda n: n[0])
    return VehicleLog(v, team, t, np.array([r[1] for r in rows], dtype=float).reshape(-1, 3),
                      t.copy(), tuple(r[2] for r in rows), tuple(modes), tuple(notes), source)


def track_log(v: str, team: str, rows: list[Any], source: str) -> VehicleLog | None:
    """A vehicle from its picture tracks: the healthy ones are its fixes; None if none is."""
    rows.sort(key=lambda r: r[0])
    fixes = [r for r in rows if r[5]]
    if not fixes:
        return None
    modes, notes = _changes(fixes, 3, 4)
    healthy = True
    for r in rows:
        if r[5] != healthy:
            notes.append((r[0], "track_back", "") if r[5] else
                         (r[0], "track_lost", f"planner last heard it {r[6]:.1f} s before"))
        healthy = r[5]
    notes.sort(key=lambda n: n[0])
    t = np.array([r[0] for r in fixes], dtype=float)
    return VehicleLog(v, team, t, np.array([r[1] for r in fixes], dtype=float).reshape(-1, 3),
                      t.copy(), tuple(r[2] for r in fixes), tuple(modes), tuple(notes), source)
