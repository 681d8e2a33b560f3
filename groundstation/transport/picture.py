"""Common operating picture on Zenoh ``picture/<team>/**``: codec (pure) and key names.

``picture/<team>/track/<vehicle>`` carries a :class:`PictureTrack` (what that team's
planner knows of its own vehicle), ``picture/<team>/plan`` a :class:`PlanRecord` per
update the team played. Payloads are JSON objects ``{"v": 1, "kind": ..., ...}``;
:func:`decode` raises :class:`PictureError` (a ValueError) on anything malformed.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from typing import Any

VERSION = 1
MAX_BYTES = 256 * 1024
Vec3 = tuple[float, float, float]


class PictureError(ValueError):
    """A picture payload is malformed; the message says why."""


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
    mode: str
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


def track_key(team: str, vehicle_id: str) -> str:
    return f"picture/{team}/track/{vehicle_id}"


def plan_key(team: str) -> str:
    return f"picture/{team}/plan"


def _num(v: Any, name: str, optional: bool = False) -> float | None:
    if v is None and optional:
        return None
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise PictureError(f"{name}: expected a finite number, got {v!r:.40}")
    return float(v)


def _vec(v: Any, name: str) -> Vec3:
    if not isinstance(v, list) or len(v) != 3:
        raise PictureError(f"{name}: expected [x, y, z]")
    return tuple(_num(c, name) for c in v)  # type: ignore[return-value]


def _str(v: Any, name: str) -> str:
    if not isinstance(v, str):
        raise PictureError(f"{name}: expected a string")
    return v


def _check(cls: type, doc: Any) -> dict:
    if not isinstance(doc, dict):
        raise PictureError("expected a JSON object")
    if doc.get("v") != VERSION or doc.get("kind") != cls.KIND:
        raise PictureError(f"expected v {VERSION} kind {cls.KIND!r}, got v {doc.get('v')!r:.10} "
                           f"kind {doc.get('kind')!r:.20}")
    names = {f for f in cls.__dataclass_fields__}
    extra = set(doc) - names - {"v", "kind"}
    missing = names - set(doc)
    if extra or missing:
        raise PictureError(f"{cls.KIND}: unknown {sorted(extra)[:3]} / missing {sorted(missing)[:3]}")
    return doc


def _track(doc: dict) -> PictureTrack:
    nb = doc["neighbours"]
    if not isinstance(nb, dict):
        raise PictureError("track.neighbours: expected an object")
    if not isinstance(doc["armed"], bool) or not isinstance(doc["healthy"], bool):
        raise PictureError("track.armed/healthy: expected true or false")
    return PictureTrack(_str(doc["team"], "track.team"), _str(doc["vehicle_id"], "track.vehicle_id"),
                        _num(doc["t_s"], "track.t_s"), _vec(doc["position_enu_m"], "track.position"),
                        {_str(k, "neighbour id"): _num(q, "neighbour quality") for k, q in nb.items()},
                        _str(doc["mode"], "track.mode"), doc["armed"], doc["healthy"],
                        _num(doc["age_s"], "track.age_s"))


def _plan(doc: dict) -> PlanRecord:
    sp = doc["setpoints"]
    if not isinstance(sp, dict):
        raise PictureError("plan.setpoints: expected an object")
    k = doc["k"]
    if isinstance(k, bool) or not isinstance(k, int):
        raise PictureError("plan.k: expected an integer")
    for name in ("lost", "stale"):
        if not isinstance(doc[name], list):
            raise PictureError(f"plan.{name}: expected a list")
    return PlanRecord(
        _str(doc["team"], "plan.team"), k, _num(doc["t_s"], "plan.t_s"),
        _num(doc["lambda2_before"], "plan.lambda2_before"),
        _num(doc["lambda2_expected"], "plan.lambda2_expected"),
        _num(doc["sdp_alpha"], "plan.sdp_alpha", optional=True), _str(doc["status"], "plan.status"),
        _str(doc["reason"], "plan.reason"), _num(doc["solve_ms"], "plan.solve_ms"),
        _num(doc["solver_ms"], "plan.solver_ms"), _num(doc["latency_ms"], "plan.latency_ms"),
        {_str(v, "setpoint id"): _vec(p, "setpoint") for v, p in sp.items()},
        tuple(_str(v, "plan.lost") for v in doc["lost"]),
        tuple(_str(v, "plan.stale") for v in doc["stale"]))


def encode(obj: PictureTrack | PlanRecord) -> bytes:
    """Payload -> JSON bytes."""
    doc = {"v": VERSION, "kind": obj.KIND, **asdict(obj)}
    if isinstance(obj, PlanRecord):
        doc["lost"], doc["stale"] = list(obj.lost), list(obj.stale)
        doc["setpoints"] = {k: list(v) for k, v in obj.setpoints.items()}
        if doc["sdp_alpha"] is not None and not math.isfinite(doc["sdp_alpha"]):
            doc["sdp_alpha"] = None
    else:
        doc["position_enu_m"] = list(obj.position_enu_m)
    return json.dumps(doc, separators=(",", ":"), allow_nan=False).encode()


def decode(data: bytes) -> PictureTrack | PlanRecord:
    """JSON bytes -> :class:`PictureTrack` or :class:`PlanRecord`; raises :class:`PictureError`."""
    if len(data) > MAX_BYTES:
        raise PictureError(f"payload too large ({len(data)} bytes)")
    try:
        doc = json.loads(bytes(data).decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise PictureError(f"malformed JSON: {str(exc)[:60]}") from None
    kind = doc.get("kind") if isinstance(doc, dict) else None
    try:
        if kind == PictureTrack.KIND:
            return _track(_check(PictureTrack, doc))
        if kind == PlanRecord.KIND:
            return _plan(_check(PlanRecord, doc))
    except (TypeError, AttributeError) as exc:
        raise PictureError(f"invalid {kind}: {str(exc)[:60]}") from None
    raise PictureError(f"unknown picture kind {kind!r:.20}")
