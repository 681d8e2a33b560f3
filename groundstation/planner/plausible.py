"""Own telemetry a planner may use: a fix inside the mission's box, a speed within the vehicle's
reach, link qualities in [0, 1] of vehicles the mission knows (no I/O)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np

from groundstation.mission import Mission
from groundstation.transport.team_link import Track

#: Metres beyond the field (the start's bounding box grown by every step the game allows) at
#: which a fix is no longer believed: far outside anything a robot of the mission can reach.
MARGIN_M = 100.0
#: A reported speed above this multiple of the team's max_speed_m_s is not believed.
SPEED_FACTOR = 5.0


@dataclass(frozen=True)
class Bounds:
    """What own telemetry may say: ``low_m`` / ``high_m`` (3,) the box of believable fixes
    (ENU m), ``max_speed_m_s`` the fastest believable speed, ``vehicles`` the ids a
    neighbour table may name."""

    low_m: tuple[float, float, float]
    high_m: tuple[float, float, float]
    max_speed_m_s: float
    vehicles: frozenset[str]

    @classmethod
    def of(cls, mission: Mission, team: str) -> Bounds:
        x = np.array([p for t in mission.teams for p in t.positions_enu_m], dtype=float)
        grow = mission.game.max_step_m * mission.game.updates + MARGIN_M
        return cls(tuple(float(v) for v in x.min(axis=0) - grow),
                   tuple(float(v) for v in x.max(axis=0) + grow),
                   SPEED_FACTOR * mission.team(team).max_speed_m_s,
                   frozenset(mission.vehicle_ids))


def finite(values) -> bool:
    """Every value a finite real number (a string or a bool is none)."""
    return all(isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)
               and math.isfinite(v) for v in values)


def screen(track: Track, bounds: Bounds) -> tuple[Track | None, str | None]:
    """``(track, None)`` when it is believable; ``(None, why)`` when its fix or speed is not
    (the vehicle then counts as not heard); ``(cleaned, why)`` when only entries of its
    neighbour table are not (a quality outside [0, 1] or of an unknown vehicle), dropped."""
    p, v = tuple(track.position_enu_m), tuple(track.velocity_enu_m_s)
    if len(p) != 3 or not finite(p):
        return None, f"position {p} is not finite"
    if any(c < lo or c > hi for c, lo, hi in zip(p, bounds.low_m, bounds.high_m, strict=True)):
        return None, (f"position ({p[0]:.4g}, {p[1]:.4g}, {p[2]:.4g}) m lies outside the "
                      f"mission's box")
    if len(v) != 3 or not finite(v):
        return None, f"velocity {v} is not finite"
    speed = math.hypot(*v)
    if speed > bounds.max_speed_m_s:
        return None, f"speed {speed:.4g} m/s exceeds {bounds.max_speed_m_s:g} m/s"
    table: Mapping[str, float] = track.neighbours
    bad = sorted(k for k, q in table.items() if k not in bounds.vehicles or k == track.vehicle_id
                 or not finite((q,)) or not 0.0 <= q <= 1.0)
    if not bad:
        return track, None
    kept = {k: float(q) for k, q in table.items() if k not in bad}
    return replace(track, neighbours=kept), f"neighbour entries {', '.join(bad)} dropped"
