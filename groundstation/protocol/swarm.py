"""Payloads of a Zenoh team's command and control, ``swarm/<team>/<vehicle>/**`` (pure)."""

from __future__ import annotations

from dataclasses import dataclass

from groundstation.protocol import keys
from groundstation.protocol.payload import BOOL, INT, NEIGHBOURS, NUM, STR, VEC3, one_of, register
from groundstation.protocol.vocab import CommandKind, Mode, Vec3


@dataclass(frozen=True)
class VehicleState:
    """Telemetry of one vehicle (``swarm/<team>/<vehicle>/state``), what the vehicle BELIEVES.

    ``position_enu_m`` and ``lat_deg``/``lon_deg``/``alt_m`` are its navigation
    estimate (GNSS fix; spoofable), ``velocity_enu_m_s`` its velocity,
    ``fix_type`` MAVLink GPS_FIX_TYPE (3 = 3D, 6 = RTK fixed), ``neighbours``
    the radios it heard recently ``{vehicle_id: link quality in [0, 1]}``,
    ``mode`` one of hold/offboard/takeoff/land/landed, ``dropped`` the number
    of payloads its simulator has dropped so far (malformed or refused).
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
    mode: Mode
    armed: bool
    dropped: int = 0

    KIND = "state"


@dataclass(frozen=True)
class EstimatorReport:
    """What a vehicle's own estimator says of its GNSS fix
    (``swarm/<team>/<vehicle>/estimator``, 2 Hz mission, only from a vehicle with one): the
    fields of MAVLink's ESTIMATOR_STATUS a UAV sends. ``gps_glitch`` its
    ``ESTIMATOR_GPS_GLITCH`` flag (the innovation gate rejects the fix, or the receiver flags
    a counterfeit), ``pos_horiz_ratio`` / ``pos_vert_ratio`` the fix's innovation test ratios
    (above 1: outside the gate), ``pos_horiz_accuracy_m`` the estimate's 1-sigma accuracy.
    A kind of its own, as in MAVLink, so that a receiver that does not read it is unchanged.
    """

    vehicle_id: str
    team: str
    t_s: float
    gps_glitch: bool
    pos_horiz_ratio: float
    pos_vert_ratio: float
    pos_horiz_accuracy_m: float

    KIND = "estimator"


@dataclass(frozen=True)
class Setpoint:
    """Position setpoint, ENU metres (``swarm/<team>/<id>/setpoint``); ``t_s`` sender's
    mission time. The vehicle judges freshness by its own receipt time."""

    position_enu_m: Vec3
    t_s: float

    KIND = "setpoint"


@dataclass(frozen=True)
class Command:
    """Vehicle command (``swarm/<team>/<vehicle>/cmd``): ``command`` a :class:`CommandKind`."""

    command: CommandKind
    t_s: float

    KIND = "cmd"


register(VehicleState, {
    "vehicle_id": STR, "team": STR, "t_s": NUM, "position_enu_m": VEC3, "lat_deg": NUM,
    "lon_deg": NUM, "alt_m": NUM, "velocity_enu_m_s": VEC3, "fix_type": INT, "satellites": INT,
    "hdop": NUM, "neighbours": NEIGHBOURS, "mode": one_of(Mode), "armed": BOOL, "dropped": INT},
    key=keys.state_key("<team>", "<vehicle>"))
register(EstimatorReport, {
    "vehicle_id": STR, "team": STR, "t_s": NUM, "gps_glitch": BOOL, "pos_horiz_ratio": NUM,
    "pos_vert_ratio": NUM, "pos_horiz_accuracy_m": NUM},
    key=keys.estimator_key("<team>", "<vehicle>"))
register(Setpoint, {"position_enu_m": VEC3, "t_s": NUM}, key=keys.setpoint_key("<team>", "<vehicle>"))
register(Command, {"command": one_of(CommandKind), "t_s": NUM},
         key=keys.cmd_key("<team>", "<vehicle>"))
