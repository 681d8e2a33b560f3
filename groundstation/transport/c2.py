"""One door to a team's C2 link: a frozen :class:`C2Spec` and a registry of link kinds."""

from __future__ import annotations

import importlib
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from groundstation.protocol.checks import Box
from groundstation.protocol.clock import check_speedup
from groundstation.transport.team_link import TeamLink

#: ``tap(vehicle_id, direction, datagram)``: direction "rx" (from the vehicle) or "tx" (to it).
Tap = Callable[[str, str, bytes], None]
#: ``factory(spec, session) -> TeamLink``
Factory = Callable[["C2Spec", Any], TeamLink]
DIRECTIONS = ("rx", "tx")
TRANSPORTS = ("mavlink", "zenoh")


class C2Error(ValueError):
    """A C2 link kind is unknown, does not fit the team, or its spec is invalid (one line)."""


@dataclass(frozen=True)
class GeoOrigin:
    """Geodetic origin of the mission's ENU frame (WGS-84), as plain floats."""

    lat_deg: float
    lon_deg: float
    alt_m: float


@dataclass(frozen=True, kw_only=True)
class C2Spec:
    """Everything a C2 link needs to know of its team and its process; no mission object.

    ``team``/``transport`` name the team and its transport ("mavlink" or "zenoh"),
    ``vehicle_ids`` its own vehicles (UAV k is the k-th, MAVLink system k),
    ``mission_vehicle_ids`` every vehicle of the mission (a neighbour table may name any),
    ``address`` where telemetry arrives (``udpin://HOST:BASE`` for MAVLink; unused by
    Zenoh), ``signing_key`` the 32-byte MAVLink 2 key or None. ``clock`` is monotonic
    seconds (receive, ack, engage and heartbeat times), ``unix`` Unix seconds (only for
    MAVLink signing timestamps, which count from 2015-01-01), ``mission_now_s`` mission
    seconds stamped on Zenoh setpoints and commands (None: seconds since start),
    ``speedup`` mission seconds per wall second (stream rates). ``tap``, when set,
    receives every raw datagram the link receives ("rx") or sends ("tx"), for recorders.
    ``forward`` are ``udpout://HOST:PORT`` ground stations a MAVLink link relays every
    vehicle's telemetry to (commands back only when signed with ``signing_key``).
    ``box`` where telemetry may put a vehicle (``Mission.box()``; None: anywhere near the
    origin, :data:`~groundstation.protocol.checks.WORLD`).
    """

    team: str
    transport: str
    vehicle_ids: tuple[str, ...]
    mission_vehicle_ids: tuple[str, ...]
    origin: GeoOrigin
    address: str = "udpin://127.0.0.1:14540"
    signing_key: bytes | None = None
    clock: Callable[[], float] = time.monotonic
    unix: Callable[[], float] = time.time
    mission_now_s: Callable[[], float] | None = None
    speedup: float = 1.0
    tap: Tap | None = None
    forward: tuple[str, ...] = ()
    box: Box | None = None

    def __post_init__(self) -> None:
        if not self.team:
            raise C2Error("C2 spec: team must not be empty")
        if self.transport not in TRANSPORTS:
            raise C2Error(f"C2 spec: transport must be one of {TRANSPORTS}, got {self.transport!r}")
        object.__setattr__(self, "vehicle_ids", tuple(self.vehicle_ids))
        object.__setattr__(self, "mission_vehicle_ids", tuple(self.mission_vehicle_ids))
        if not self.vehicle_ids:
            raise C2Error(f"C2 spec: team {self.team} has no vehicles")
        strangers = [v for v in self.vehicle_ids if v not in self.mission_vehicle_ids]
        if strangers:
            raise C2Error(f"C2 spec: vehicles {strangers} of team {self.team} are not in the mission")
        if self.signing_key is not None and len(self.signing_key) != 32:
            raise C2Error(f"--signing-key must be 32 bytes, got {len(self.signing_key)}")
        if not all(math.isfinite(c) for c in (self.origin.lat_deg, self.origin.lon_deg,
                                               self.origin.alt_m)):
            raise C2Error(f"C2 spec: origin must be finite, got {self.origin}")
        object.__setattr__(self, "speedup", check_speedup(self.speedup))

    def record(self, vehicle_id: str, direction: str, datagram: bytes) -> bool:
        """Hand one datagram to :attr:`tap`; False if there is none or it failed (never raises)."""
        if self.tap is None:
            return False
        try:
            self.tap(vehicle_id, direction, datagram)
        except Exception:  # noqa: BLE001 - a recorder's trouble must not stop the link
            return False
        return True


@dataclass(frozen=True)
class LinkKind:
    """A registered kind of C2 link: the transport it fits and the module that registers it
    (imported on first use, so MAVSDK is loaded only when asked for). ``taps_raw``: the
    link hands raw datagrams to :attr:`C2Spec.tap` (the MAVSDK link sees decoded
    messages only)."""

    name: str
    transport: str
    module: str | None = None
    taps_raw: bool = False


_KINDS: dict[str, LinkKind] = {
    "pymavlink": LinkKind("pymavlink", "mavlink", "groundstation.transport.mavlink_team", True),
    "mavsdk": LinkKind("mavsdk", "mavlink", "groundstation.transport.mavsdk_team"),
    "zenoh": LinkKind("zenoh", "zenoh", "groundstation.transport.zenoh_team"),
}
_FACTORIES: dict[str, Factory] = {}
#: ``--c2 auto``: the kind used for each transport.
DEFAULT_KIND = {"mavlink": "pymavlink", "zenoh": "zenoh"}


def register_link(kind: str, factory: Factory, *, transport: str | None = None,
                  taps_raw: bool | None = None) -> None:
    """Register ``factory(spec, session)`` as the link of ``kind`` (a link module calls this
    when imported). A new kind needs its ``transport``."""
    known = _KINDS.get(kind)
    if known is None:
        if transport not in TRANSPORTS:
            raise C2Error(f"link kind {kind!r}: transport must be one of {TRANSPORTS}")
        known = LinkKind(kind, transport, None, bool(taps_raw))
    elif transport is not None and transport != known.transport:
        raise C2Error(f"link kind {kind!r} is a {known.transport} link, not {transport}")
    elif taps_raw is not None:
        known = LinkKind(kind, known.transport, known.module, taps_raw)
    _KINDS[kind] = known
    _FACTORIES[kind] = factory


def link_kinds() -> tuple[str, ...]:
    """Every kind :func:`open_team_link` accepts, sorted."""
    return tuple(sorted(_KINDS))


def resolve_kind(kind: str, team: str, transport: str) -> LinkKind:
    """The :class:`LinkKind` for ``--c2 kind`` ("auto": by the team's transport); C2Error
    naming ``--c2`` if unknown or not fitting the team's transport."""
    name = DEFAULT_KIND.get(transport, "") if kind == "auto" else kind
    known = _KINDS.get(name)
    if known is None:
        raise C2Error(f"--c2 {kind}: unknown C2 link (one of auto, {', '.join(link_kinds())})")
    if known.transport != transport:
        raise C2Error(f"--c2 {kind} does not fit team {team} (transport {transport})")
    return known


def open_team_link(kind: str, spec: C2Spec, *, session: Any = None) -> TeamLink:
    """Build (not start) the C2 link of ``kind`` for ``spec``; ``session`` is the process's
    Zenoh session (needed by Zenoh links). Raises :class:`C2Error` for a bad kind."""
    known = resolve_kind(kind, spec.team, spec.transport)
    if known.name not in _FACTORIES and known.module is not None:
        importlib.import_module(known.module)  # registers itself
    factory = _FACTORIES.get(known.name)
    if factory is None:
        raise C2Error(f"--c2 {known.name}: {known.module} registered no link")
    return factory(spec, session)
