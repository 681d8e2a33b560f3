"""Versioned JSON payloads of the Zenoh key spaces ``swarm/**`` and ``sim/**`` (pure).

Every payload is one UTF-8 JSON object ``{"v": 1, "kind": KIND, ...fields}``.
Decoding is strict: wrong version or kind, a missing or unknown field, a wrong
type, a NaN or infinity, a vector of the wrong length all raise
:class:`PayloadError` (a ``ValueError``) naming the reason; nothing else is
ever raised. A new field means a new version.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, fields
from typing import Any

VERSION = 1
#: Larger payloads are refused unread (no valid payload comes near this).
MAX_PAYLOAD_BYTES = 65536
COMMANDS = ("arm", "disarm", "hold", "offboard")
Vec3 = tuple[float, float, float]


class PayloadError(ValueError):
    """A payload cannot be decoded (or encoded); the message says why."""


@dataclass(frozen=True)
class VehicleState:
    """Telemetry of one vehicle (``swarm/<team>/<id>/state``), what the vehicle BELIEVES.

    ``position_enu_m`` and ``lat_deg``/``lon_deg``/``alt_m`` are its navigation
    estimate (GNSS fix; spoofable), ``velocity_enu_m_s`` its velocity,
    ``fix_type`` MAVLink GPS_FIX_TYPE (3 = 3D, 6 = RTK fixed), ``neighbours``
    the radios it heard recently ``{vehicle_id: link quality in [0, 1]}``,
    ``mode`` one of hold/offboard/takeoff/land/landed, ``dropped`` the number
    of malformed payloads its simulator has dropped so far.
    """

    vehicle_id: str
    team: str
    t_s: float
    position_enu_m: Vec3
    lat_deg: float
    lon_deg: float
    alt_m: float
    velocity_enu_m_s: Vec3
    fix_type: int
    satellites: int
    hdop: float
    neighbours: dict[str, float]
    mode: str
    armed: bool
    dropped: int = 0

    KIND = "state"


@dataclass(frozen=True)
class Setpoint:
    """Position setpoint, ENU metres (``swarm/<team>/<id>/setpoint``); ``t_s`` sender's
    mission time. The vehicle judges freshness by its own receipt time."""

    position_enu_m: Vec3
    t_s: float

    KIND = "setpoint"


@dataclass(frozen=True)
class Command:
    """Vehicle command (``swarm/<team>/<id>/cmd``): ``command`` in :data:`COMMANDS`."""

    command: str
    t_s: float

    KIND = "cmd"


@dataclass(frozen=True)
class Truth:
    """TRUE state of a vehicle on the physics bus (``sim/truth/<id>``); planners never read it."""

    vehicle_id: str
    team: str
    t_s: float
    position_enu_m: Vec3
    velocity_enu_m_s: Vec3

    KIND = "truth"


@dataclass(frozen=True)
class Beacon:
    """A radio beacon (``sim/beacon/<id>``): the transmitter's TRUE position, so that each
    receiver computes the link quality where physics puts it, at the receiver."""

    vehicle_id: str
    team: str
    t_s: float
    position_enu_m: Vec3

    KIND = "beacon"


@dataclass(frozen=True)
class Jam:
    """Jamming noise (``sim/jam/<jammer>``): ``links`` (id pairs) and/or flooded ``nodes``,
    in force until mission time ``until_t_s`` (None: until a later order; a past
    time ends it)."""

    links: tuple[tuple[str, str], ...] = ()
    nodes: tuple[str, ...] = ()
    until_t_s: float | None = None
    t_s: float = 0.0

    KIND = "jam"


@dataclass(frozen=True)
class GnssSpoof:
    """A counterfeit GNSS signal on one vehicle's antenna (``sim/gnss/<id>``).

    ``source`` names the spoofer, ``power_dbm`` its power at the antenna (the sky
    is about -130 dBm), ``position_enu_m`` the position it claims. It replaces
    the same source's earlier signal and lasts until ``until_t_s`` (None: until
    replaced; a past time removes it).
    """

    vehicle_id: str
    source: str
    power_dbm: float
    position_enu_m: Vec3
    until_t_s: float | None = None
    t_s: float = 0.0

    KIND = "gnss"


PAYLOADS: dict[str, type] = {c.KIND: c for c in
                             (VehicleState, Setpoint, Command, Truth, Beacon, Jam, GnssSpoof)}

# Field types: the validator of each field, by name.
_STR, _NUM, _INT, _BOOL, _VEC3, _OPTNUM = "str", "num", "int", "bool", "vec3", "optnum"
_NEIGH, _PAIRS, _STRS, _CMD = "neighbours", "pairs", "strs", "command"
_SPEC: dict[type, dict[str, str]] = {
    VehicleState: {"vehicle_id": _STR, "team": _STR, "t_s": _NUM, "position_enu_m": _VEC3,
                   "lat_deg": _NUM, "lon_deg": _NUM, "alt_m": _NUM,
                   "velocity_enu_m_s": _VEC3, "fix_type": _INT, "satellites": _INT,
                   "hdop": _NUM, "neighbours": _NEIGH, "mode": _STR, "armed": _BOOL,
                   "dropped": _INT},
    Setpoint: {"position_enu_m": _VEC3, "t_s": _NUM},
    Command: {"command": _CMD, "t_s": _NUM},
    Truth: {"vehicle_id": _STR, "team": _STR, "t_s": _NUM, "position_enu_m": _VEC3,
            "velocity_enu_m_s": _VEC3},
    Beacon: {"vehicle_id": _STR, "team": _STR, "t_s": _NUM, "position_enu_m": _VEC3},
    Jam: {"links": _PAIRS, "nodes": _STRS, "until_t_s": _OPTNUM, "t_s": _NUM},
    GnssSpoof: {"vehicle_id": _STR, "source": _STR, "power_dbm": _NUM,
                "position_enu_m": _VEC3, "until_t_s": _OPTNUM, "t_s": _NUM},
}


def _num(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise PayloadError(f"{name}: expected a number, got {type(value).__name__}")
    try:
        x = float(value)
    except OverflowError:
        raise PayloadError(f"{name}: number out of range") from None
    if not math.isfinite(x):
        raise PayloadError(f"{name}: expected a finite number, got {x}")
    return x


def _str(value: Any, name: str) -> str:
    if not isinstance(value, str) or not value:
        raise PayloadError(f"{name}: expected a non-empty string, got {value!r:.40}")
    return value


def _opt_num(value: Any, name: str) -> float | None:
    return None if value is None else _num(value, name)


def _int(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise PayloadError(f"{name}: expected an integer, got {value!r:.40}")
    return value


def _bool(value: Any, name: str) -> bool:
    if not isinstance(value, bool):
        raise PayloadError(f"{name}: expected true or false, got {value!r:.40}")
    return value


def _vec3(value: Any, name: str) -> Vec3:
    if not isinstance(value, list | tuple) or len(value) != 3:
        raise PayloadError(f"{name}: expected [x, y, z], got {value!r:.60}")
    return (_num(value[0], f"{name}[0]"), _num(value[1], f"{name}[1]"),
            _num(value[2], f"{name}[2]"))


def _neighbours(value: Any, name: str) -> dict[str, float]:
    if not isinstance(value, dict):
        raise PayloadError(f"{name}: expected an object {{id: quality}}")
    out = {}
    for k, q in value.items():
        _str(k, f"{name} key")
        q = _num(q, f"{name}[{k!r:.30}]")
        if not 0.0 <= q <= 1.0:
            raise PayloadError(f"{name}[{k!r:.30}]: quality {q} outside [0, 1]")
        out[k] = q
    return out


def _strs(value: Any, name: str) -> tuple[str, ...]:
    if not isinstance(value, list | tuple):
        raise PayloadError(f"{name}: expected a list of ids")
    return tuple(_str(v, f"{name}[{i}]") for i, v in enumerate(value))


def _pairs(value: Any, name: str) -> tuple[tuple[str, str], ...]:
    if not isinstance(value, list | tuple):
        raise PayloadError(f"{name}: expected a list of [id, id] pairs")
    pairs = []
    for i, p in enumerate(value):
        if not isinstance(p, list | tuple) or len(p) != 2:
            raise PayloadError(f"{name}[{i}]: expected [id, id], got {p!r:.40}")
        a, b = _str(p[0], f"{name}[{i}][0]"), _str(p[1], f"{name}[{i}][1]")
        if a == b:
            raise PayloadError(f"{name}[{i}]: a link needs two different vehicles")
        pairs.append((a, b))
    return tuple(pairs)


def _command(value: Any, name: str) -> str:
    if not isinstance(value, str) or value not in COMMANDS:
        raise PayloadError(f"{name}: expected one of {COMMANDS}, got {value!r:.40}")
    return value


_CHECK = {_STR: _str, _NUM: _num, _OPTNUM: _opt_num, _INT: _int, _BOOL: _bool, _VEC3: _vec3,
          _NEIGH: _neighbours, _STRS: _strs, _PAIRS: _pairs, _CMD: _command}
# Per class, in field order: (field name, checker, "kind.field" for messages, to-JSON).
_TO_JSON = {_VEC3: list, _STRS: list, _NEIGH: dict, _PAIRS: lambda v: [list(p) for p in v]}
_FIELDS = {cls: tuple((f.name, _CHECK[spec[f.name]], f"{cls.KIND}.{f.name}",
                       _TO_JSON.get(spec[f.name])) for f in fields(cls))
           for cls, spec in _SPEC.items()}
_ALLOWED = {cls: frozenset(spec) | {"v", "kind"} for cls, spec in _SPEC.items()}


def _build(cls: type, doc: Any) -> Any:
    if not isinstance(doc, dict):
        raise PayloadError(f"{cls.KIND}: expected a JSON object")
    v = doc.get("v")
    if type(v) is not int or v != VERSION:
        raise PayloadError(f"{cls.KIND}: unsupported version {v!r:.20} (expected {VERSION})")
    if doc.get("kind") != cls.KIND:
        raise PayloadError(f"expected kind {cls.KIND!r}, got {doc.get('kind')!r:.40}")
    allowed = _ALLOWED[cls]
    if len(doc) > len(allowed) or not allowed.issuperset(doc):
        unknown = sorted(str(k) for k in doc if k not in allowed)
        raise PayloadError(f"{cls.KIND}: unknown field {unknown[0][:40]!r}")
    values = {}
    for name, check, where, _ in _FIELDS[cls]:
        if name not in doc:
            raise PayloadError(f"{cls.KIND}: missing field {name!r}")
        values[name] = check(doc[name], where)
    return cls(**values)


def _kind_class(kind: str | type) -> type:
    if isinstance(kind, type) and kind in _SPEC:
        return kind
    if isinstance(kind, str) and kind in PAYLOADS:
        return PAYLOADS[kind]
    raise PayloadError(f"unknown payload kind {kind!r}")


def encode(obj: Any, *, validate: bool = True) -> bytes:
    """Payload object -> UTF-8 JSON bytes; raises PayloadError if it would not decode.

    ``validate=False`` skips the field checks (not the NaN check): a fast path
    for high-rate streams built by the sender itself from numbers it computed.
    """
    cls = _kind_class(type(obj))
    doc = {"v": VERSION, "kind": cls.KIND}
    for name, _, _, to_json in _FIELDS[cls]:
        value = getattr(obj, name)
        doc[name] = to_json(value) if to_json is not None and value is not None else value
    if validate:
        _build(cls, doc)  # the same checks as decode: never send what a receiver refuses
    try:
        return json.dumps(doc, separators=(",", ":"), allow_nan=False).encode()
    except (TypeError, ValueError) as exc:
        raise PayloadError(f"{cls.KIND}: cannot encode: {exc}") from None


def _reject_constant(name: str) -> float:
    raise PayloadError(f"non-finite number {name} in payload")


def decode(kind: str | type, data: bytes | bytearray | memoryview) -> Any:
    """Bytes -> payload object of ``kind`` (a ``KIND`` string or a payload class).

    Raises
    ------
    PayloadError
        On anything malformed, and on nothing else.
    """
    cls = _kind_class(kind)
    try:
        if len(data) > MAX_PAYLOAD_BYTES:
            raise PayloadError(f"{cls.KIND}: payload too large ({len(data)} bytes)")
        text = bytes(data).decode("utf-8")
    except PayloadError:
        raise
    except (TypeError, ValueError):
        raise PayloadError(f"{cls.KIND}: payload is not UTF-8 bytes") from None
    try:
        doc = json.loads(text, parse_constant=_reject_constant)
    except PayloadError:
        raise
    except (ValueError, RecursionError, OverflowError) as exc:
        raise PayloadError(f"{cls.KIND}: malformed JSON: {str(exc)[:80]}") from None
    try:
        return _build(cls, doc)
    except PayloadError:
        raise
    except (TypeError, ValueError, RecursionError) as exc:  # defensive: never leak others
        raise PayloadError(f"{cls.KIND}: invalid payload: {str(exc)[:80]}") from None


_NUMBER = {"type": "number"}
_SCHEMA_OF = {
    _STR: {"type": "string"}, _NUM: _NUMBER, _OPTNUM: {"type": ["number", "null"]},
    _INT: {"type": "integer"}, _BOOL: {"type": "boolean"},
    _VEC3: {"type": "array", "items": _NUMBER, "minItems": 3, "maxItems": 3,
            "description": "[x, y, z] ENU metres (or m/s) about the mission origin"},
    _NEIGH: {"type": "object", "additionalProperties": {"type": "number", "minimum": 0,
                                                          "maximum": 1},
             "description": "heard radios {vehicle_id: link quality}"},
    _STRS: {"type": "array", "items": {"type": "string"}},
    _PAIRS: {"type": "array", "items": {"type": "array", "items": {"type": "string"},
                                        "minItems": 2, "maxItems": 2}},
    _CMD: {"type": "string", "enum": list(COMMANDS)},
}


def json_schema(kind: str | type) -> dict[str, Any]:
    """JSON Schema (draft 2020-12) of payload ``kind`` (a ``KIND`` string or a payload
    class), e.g. for recording it in MCAP files; raises PayloadError for an unknown kind."""
    cls = _kind_class(kind)
    props: dict[str, Any] = {"v": {"const": VERSION}, "kind": {"const": cls.KIND}}
    props.update({name: dict(_SCHEMA_OF[spec]) for name, spec in _SPEC[cls].items()})
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": cls.__name__,
            "description": (cls.__doc__ or "").split("\n")[0].strip(), "type": "object",
            "properties": props, "required": list(props), "additionalProperties": False}


__all__ = ["VERSION", "MAX_PAYLOAD_BYTES", "COMMANDS", "PayloadError", "VehicleState",
           "Setpoint", "Command", "Truth", "Beacon", "Jam", "GnssSpoof", "PAYLOADS", "encode",
           "decode", "json_schema"]
