"""Pure fold of a UAV team's MAVLink telemetry into one state per vehicle (for the planner's link)."""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

from groundstation.protocol import mavlink_codec as mc
from groundstation.protocol import mavlink_neighbours as nb
from groundstation.protocol.mavlink_codec import C
from groundstation.protocol.vocab import Mode, Vec3

#: Track.mode vocabulary of the planner's TeamLink, by PX4 mode name (MAVSDK's FlightMode
#: names are the same). READY is PX4's idle mode, armed or not: it is "hold", never "landed".
MODES = {"OFFBOARD": Mode.OFFBOARD, "TAKEOFF": Mode.TAKEOFF, "LAND": Mode.LAND,
         "HOLD": Mode.HOLD, "POSCTL": Mode.HOLD, "ALTCTL": Mode.HOLD, "READY": Mode.HOLD}

#: The message ids :meth:`TelemetryAssembler.feed` reads; a link may skip the others unread.
READ_IDS = frozenset({C.MAVLINK_MSG_ID_HEARTBEAT, C.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                      C.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, C.MAVLINK_MSG_ID_GPS_RAW_INT,
                      C.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT, C.MAVLINK_MSG_ID_COMMAND_ACK,
                      C.MAVLINK_MSG_ID_STATUSTEXT, C.MAVLINK_MSG_ID_ESTIMATOR_STATUS})


def track_mode(px4_mode: str | None, armed: bool, landed_state: int) -> Mode:
    """Track.mode of a UAV: "landed" when disarmed and EXTENDED_SYS_STATE says on the
    ground (MAV_LANDED_STATE), else the PX4 mode's entry in :data:`MODES` or "other"."""
    if not armed and landed_state == C.MAV_LANDED_STATE_ON_GROUND:
        return Mode.LANDED
    return MODES.get(px4_mode or "", Mode.OTHER)


@dataclass(frozen=True)
class UavTelemetry:
    """What one UAV last reported, in mission terms.

    ``position_enu_m``/``velocity_enu_m_s`` from LOCAL_POSITION_NED (the vehicle's
    navigation estimate, ENU about the mission origin; None before the first),
    ``mode`` one of hold/offboard/takeoff/land/landed/other (:func:`track_mode` of the
    HEARTBEAT's PX4 mode ``px4_mode`` and EXTENDED_SYS_STATE's ``landed_state``),
    ``neighbours`` the latest complete neighbour table, ``signed`` whether the latest
    frame carried a verified signature, ``time_boot_s`` the vehicle's boot clock,
    ``gps_glitch`` whether its latest ESTIMATOR_STATUS says the estimator rejects its GNSS
    fix (``ESTIMATOR_GPS_GLITCH``), ``pos_horiz_ratio`` that fix's innovation test ratio.
    """

    vehicle_id: str
    system_id: int
    position_enu_m: Vec3 | None = None
    velocity_enu_m_s: Vec3 = (0.0, 0.0, 0.0)
    mode: str = "other"
    px4_mode: str | None = None
    armed: bool = False
    landed_state: int = C.MAV_LANDED_STATE_UNDEFINED
    neighbours: Mapping[str, float] = field(default_factory=dict)
    fix_type: int = 0
    satellites: int = 0
    signed: bool = False
    time_boot_s: float = 0.0
    heartbeats: int = 0
    gps_glitch: bool = False
    pos_horiz_ratio: float = 0.0


class TelemetryAssembler:
    """Folds :class:`~groundstation.protocol.mavlink_codec.Received` frames of a team.

    System id k is ``vehicle_ids[k - 1]`` (the simulator's scheme, like PX4 SITL's
    MAV_SYS_ID = instance + 1) unless ``system_ids`` maps them explicitly. Frames of
    other systems or components are counted in ``strangers`` and ignored.
    """

    def __init__(self, vehicle_ids: Sequence[str], mission_vehicle_ids: Sequence[str],
                 system_ids: Mapping[int, str] | None = None) -> None:
        self.vehicle_ids = tuple(vehicle_ids)
        self._by_sysid = dict(system_ids) if system_ids is not None else {
            k: v for k, v in enumerate(self.vehicle_ids, start=1)}
        self._state = {v: UavTelemetry(v, s) for s, v in self._by_sysid.items()}
        self._neighbours = nb.NeighbourAssembler(tuple(mission_vehicle_ids))
        self.strangers: Counter[tuple[int, int]] = Counter()
        self.acks: dict[str, list[tuple[int, int]]] = {v: [] for v in self.vehicle_ids}
        self.texts: dict[str, list[str]] = {v: [] for v in self.vehicle_ids}

    def system_id(self, vehicle_id: str) -> int:
        for s, v in self._by_sysid.items():
            if v == vehicle_id:
                return s
        raise KeyError(vehicle_id)

    def state(self, vehicle_id: str) -> UavTelemetry:
        return self._state[vehicle_id]

    def feed(self, r: mc.Received) -> str | None:
        """Apply one frame; returns the id of the vehicle it updated (None if ignored)."""
        vid = self._by_sysid.get(r.system_id)
        if vid is None or r.component_id != 1:
            self.strangers[(r.system_id, r.component_id)] += 1
            return None
        s, m, name = self._state[vid], r.message, r.name
        if name == "HEARTBEAT":
            armed = bool(m.base_mode & C.MAV_MODE_FLAG_SAFETY_ARMED)
            px4 = mc.px4_mode_of_heartbeat(m.custom_mode)
            s = replace(s, armed=armed, px4_mode=px4, mode=track_mode(px4, armed, s.landed_state),
                        heartbeats=s.heartbeats + 1)
        elif name == "LOCAL_POSITION_NED":
            s = replace(s, position_enu_m=mc.enu_from_local_position_ned(m),
                        velocity_enu_m_s=mc.ned_to_enu((m.vx, m.vy, m.vz)),
                        time_boot_s=m.time_boot_ms / 1000.0)
        elif name == "EXTENDED_SYS_STATE":
            s = replace(s, landed_state=m.landed_state,
                        mode=track_mode(s.px4_mode, s.armed, m.landed_state))
        elif name == "ESTIMATOR_STATUS":
            ratio = float(m.pos_horiz_ratio)
            s = replace(s, gps_glitch=bool(m.flags & C.ESTIMATOR_GPS_GLITCH),
                        pos_horiz_ratio=ratio if math.isfinite(ratio) else 0.0)
        elif name == "GPS_RAW_INT":
            s = replace(s, fix_type=m.fix_type, satellites=m.satellites_visible)
        elif name == "NAMED_VALUE_FLOAT":
            table = self._neighbours.feed(r.system_id, m)
            if table is None:  # most frames of a big team: one entry of a table, no new state
                if s.signed != r.signed:
                    self._state[vid] = replace(s, signed=r.signed)
                return vid
            s = replace(s, neighbours=table)
        elif name == "COMMAND_ACK":
            self.acks[vid] = (self.acks[vid] + [(m.command, m.result)])[-20:]
        elif name == "STATUSTEXT":
            self.texts[vid] = (self.texts[vid] + [nb.c_string(m.text)])[-20:]
        self._state[vid] = replace(s, signed=r.signed)
        return vid
