"""Payloads of the common operating picture ``picture/<team>/**`` (pure).

``picture/<team>/track/<vehicle>`` carries a :class:`PictureTrack` (what that team's
planner knows of its own vehicle), ``picture/<team>/plan`` a :class:`PlanRecord` per
update the team played, ``picture/<team>/alert`` an :class:`Alert` each time that
team's planner raises or clears a detection (spoofing, jamming, flooding). The picture
is not encrypted: anyone on the Zenoh network can read it, an adversary included.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from groundstation.protocol import keys
from groundstation.protocol.payload import (
    BOOL,
    INT,
    NEIGHBOURS,
    NUM,
    NUM_MAP,
    OPTNUM,
    STR,
    STRS,
    TEXT,
    VEC3,
    VEC3_MAP,
    decode_any,
    one_of,
    register,
)
from groundstation.protocol.vocab import AlertKind, Mode, Vec3

#: A plan record lists a setpoint per vehicle: large teams need more than the default.
MAX_PLAN_BYTES = 1 << 20


@dataclass(frozen=True)
class PictureTrack:
    """One vehicle as its own team's planner sees it.

    ``t_s`` mission time of publication, ``age_s`` mission seconds since the
    planner last heard the vehicle, ``healthy`` False once the vehicle counts as
    lost (telemetry older than the planner's timeout).
    """

    team: str
    vehicle_id: str
    t_s: float
    position_enu_m: Vec3
    neighbours: dict[str, float]
    mode: Mode
    armed: bool
    healthy: bool
    age_s: float

    KIND = "track"


@dataclass(frozen=True)
class PlanRecord:
    """What a planner did in update ``k``.

    ``lambda2_expected`` is the true lambda_2 of its model of the network after its
    move (as far as it knows the network), ``latency_ms`` wall time from the
    telemetry snapshot to the last setpoint sent, ``lost`` own vehicles it treats
    as removed, ``stale`` other teams whose picture was stale.
    """

    team: str
    k: int
    t_s: float
    lambda2_before: float
    lambda2_expected: float
    sdp_alpha: float | None
    status: str
    reason: str
    solve_ms: float
    solver_ms: float
    latency_ms: float
    setpoints: dict[str, Vec3]
    lost: tuple[str, ...]
    stale: tuple[str, ...]

    KIND = "plan"


@dataclass(frozen=True)
class Alert:
    """A detection raised (``active``) or cleared by a team's planner in update ``k``.

    ``alert_kind`` what was detected (the envelope already has a ``kind``: "alert"),
    ``targets`` one vehicle (spoofing, flooding) or the two ends of a link (jamming),
    ``evidence`` the detector's numbers (``residual_m``, ``ranges``, ``silent_links``,
    ...), ``text`` one human-readable line; ``t_s`` mission time of publication.
    """

    team: str
    t_s: float
    k: int
    alert_kind: AlertKind
    targets: tuple[str, ...]
    active: bool
    evidence: dict[str, float]
    text: str

    KIND = "alert"

    @property
    def kind(self) -> AlertKind:
        """Alias of ``alert_kind`` (on the wire ``kind`` is the envelope's: "alert")."""
        return self.alert_kind


register(PictureTrack, {
    "team": STR, "vehicle_id": STR, "t_s": NUM, "position_enu_m": VEC3, "neighbours": NEIGHBOURS,
    "mode": one_of(Mode), "armed": BOOL, "healthy": BOOL, "age_s": NUM},
    key=keys.track_key("<team>", "<vehicle>"))
register(PlanRecord, {
    "team": STR, "k": INT, "t_s": NUM, "lambda2_before": NUM, "lambda2_expected": NUM,
    "sdp_alpha": OPTNUM, "status": STR, "reason": TEXT, "solve_ms": NUM, "solver_ms": NUM,
    "latency_ms": NUM, "setpoints": VEC3_MAP, "lost": STRS, "stale": STRS},
    key=keys.plan_key("<team>"), max_bytes=MAX_PLAN_BYTES)
register(Alert, {
    "team": STR, "t_s": NUM, "k": INT, "alert_kind": one_of(AlertKind), "targets": STRS,
    "active": BOOL, "evidence": NUM_MAP, "text": TEXT},
    key=keys.alert_key("<team>"))


def decode_picture(data: bytes | bytearray | memoryview) -> Any:
    """Bytes of ``picture/**`` -> :class:`PictureTrack`, :class:`PlanRecord` or :class:`Alert`;
    PayloadError otherwise."""
    return decode_any(data, (PictureTrack, PlanRecord, Alert))


def speaks_for(key: str, msg: Any) -> bool:
    """Whether ``msg`` (decoded from ``key``) is what that key may carry: the key its own team
    and vehicle give (``picture/<team>/track/<vehicle>``, ``.../plan``, ``.../alert``), and a
    track of a vehicle of that team (vehicle ids are the team's name and a 1-based index). A
    receiver trusts the key, which access control vouches for, never the body's claim."""
    if isinstance(msg, PictureTrack):
        number = msg.vehicle_id[len(msg.team):]
        return (key == keys.track_key(msg.team, msg.vehicle_id)
                and msg.vehicle_id.startswith(msg.team) and number.isdigit()
                and not number.startswith("0"))
    if isinstance(msg, PlanRecord):
        return key == keys.plan_key(msg.team)
    if isinstance(msg, Alert):
        return key == keys.alert_key(msg.team)
    return False
