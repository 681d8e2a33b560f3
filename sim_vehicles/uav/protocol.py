"""One simulated UAV's MAVLink side, PX4-like: telemetry streams, commands, offboard, params.

Pure of sockets and clocks: datagrams and times come in, frames go out.
"""

from __future__ import annotations

import math
import struct
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from groundstation.protocol import mavlink_codec as mc
from groundstation.protocol import mavlink_neighbours as nb
from groundstation.protocol.mavlink_codec import C
from sim_vehicles.kinematics import POSITION_GAIN_1_S
from sim_vehicles.uav import ftp as uav_ftp
from sim_vehicles.uav import params as up
from sim_vehicles.uav import telemetry as ut
from sim_vehicles.uav.sources import CommandSources
from sim_vehicles.vehicle import Mode, SimVehicle

#: Default stream rates, wall-clock Hz, by message id (changeable by MAV_CMD_SET_MESSAGE_INTERVAL).
DEFAULT_RATES_HZ: Mapping[int, float] = {
    C.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    C.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
    C.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0,
    C.MAVLINK_MSG_ID_ATTITUDE: 10.0,
    C.MAVLINK_MSG_ID_GPS_RAW_INT: 5.0,
    C.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    C.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    C.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    C.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: 2.0,  # the neighbour table
    C.MAVLINK_MSG_ID_ESTIMATOR_STATUS: 1.0,  # only with --estimator
}
#: Neighbour-table frames (NAMED_VALUE_FLOAT, count included) a UAV sends per MISSION second at
#: most: a table of n entries (n + 1 frames) waits (n + 1) / budget mission seconds for the next.
#: The case study's 6 + 6 (at most 12 frames a table, 2 tables a mission second: 24) never
#: reaches it; a 100 + 100 swarm's 30-entry tables go at 1 Hz instead of 2 (docs/sim_uav.md).
TABLE_FRAMES_PER_MISSION_S = 32.0
FORCE_DISARM = 21196
#: Takeoff targets above this (m over the origin) are refused as nonsense.
MAX_TAKEOFF_ALT_M = 1000.0
_POS_IGNORE = (C.POSITION_TARGET_TYPEMASK_X_IGNORE, C.POSITION_TARGET_TYPEMASK_Y_IGNORE,
               C.POSITION_TARGET_TYPEMASK_Z_IGNORE)
_VEL_IGNORE = (C.POSITION_TARGET_TYPEMASK_VX_IGNORE, C.POSITION_TARGET_TYPEMASK_VY_IGNORE,
               C.POSITION_TARGET_TYPEMASK_VZ_IGNORE)


@dataclass
class EndpointCounters:
    """What one UAV endpoint did with the commands and setpoints it accepted."""

    commands: int = 0
    unsupported: int = 0
    setpoints: int = 0
    bad_setpoints: int = 0
    param_errors: int = 0
    handler_errors: int = 0
    telemetry_errors: int = 0
    failsafes_reported: int = 0
    tables_deferred: int = 0  # neighbour tables due but over the frame budget
    ftp_requests: int = 0  # MAVLink FTP commands answered (NAK UnknownCommand: no files)
    foreign_sysid: int = 0  # commands for us from a system that is no ground station (sources.py)
    unsupported_ids: Counter[int] = field(default_factory=Counter)


@dataclass
class _Stream:
    period_s: float | None  # None: off
    next_wall_s: float | None = None  # None: not scheduled yet


@dataclass
class UavEndpoint:
    """MAVLink system ``system_id`` (component 1, autopilot) for one :class:`SimVehicle`.

    ``handle(datagram, wall_s, t_s)`` and ``telemetry(wall_s, t_s, neighbours)``
    return frames (bytes) to send to the GCS. ``wall_s`` drives stream rates (wall
    seconds, like the GCS's own clock); ``t_s`` is the mission time the vehicle lives
    in, also the clock of the offboard-loss timeout (COM_OF_LOSS_T, mission seconds).
    ``unix_offset_s`` turns ``wall_s`` into Unix seconds for signing timestamps
    (``time.time() - time.monotonic()``). ``sources`` says which systems may command
    (default: any but this vehicle's own id and 0).
    """

    vehicle: SimVehicle
    system_id: int
    codec: mc.MavlinkCodec
    origin: Any
    vehicle_ids: Sequence[str]
    phase: float = 0.0
    unix_offset_s: float = 0.0
    trace: Callable[[str], None] | None = None
    rates_hz: Mapping[int, float] = field(default_factory=lambda: dict(DEFAULT_RATES_HZ))
    counters: EndpointCounters = field(default_factory=EndpointCounters)
    sources: CommandSources | None = None

    def __post_init__(self) -> None:
        if self.sources is None:
            self.sources = CommandSources.of((self.system_id,))
        self.streams = {mid: _Stream(1.0 / hz if hz > 0 else None)
                        for mid, hz in self.rates_hz.items()}
        self._yaw_rad = 0.0
        self._table_free_t_s = -math.inf  # mission time the budget allows the next table at
        self._failsafes_seen = self.vehicle.failsafes
        self._rejected_seen = 0
        self._text_id = 0  # id of the last chunked STATUSTEXT
        self._pending: list[Any] = self._statustext(C.MAV_SEVERITY_INFO,
                                                    f"{self.vehicle.vehicle_id} ready")
        self.params = up.ParamTable(
            {"MPC_XY_VEL_MAX": self.vehicle.limits.max_speed_m_s,
             "MPC_ACC_HOR_MAX": self.vehicle.limits.max_accel_m_s2,
             "COM_OF_LOSS_T": self.vehicle.setpoint_timeout_s,
             "MIS_TAKEOFF_ALT": self.vehicle.takeoff_alt_m, "MAV_SYS_ID": self.system_id,
             "MAV_SIGN_CFG": 2 if self.codec.key is not None else 0},
            self._param_changed,
            {"SIM_SIG_REJECT": lambda: self.codec.counters.rejected,
             "SIM_RX_BAD": lambda: self.codec.counters.malformed + self.codec.counters.unknown})

    def rebase(self, jump_s: float) -> None:
        """The mission clock jumped by ``jump_s`` (a drill's clock adopted): shift the budget."""
        self._table_free_t_s += jump_s

    # --- incoming ----------------------------------------------------------------------

    def handle(self, datagram: bytes, wall_s: float, t_s: float) -> list[bytes]:
        """Parse one datagram from the GCS and act on it; returns the reply frames."""
        out: list[Any] = []
        for r in self.codec.parse(datagram):
            try:
                self._dispatch(r, wall_s, t_s, out)
            except (ValueError, TypeError, OverflowError, KeyError, struct.error):
                self.counters.handler_errors += 1  # odd field values: drop, keep serving
        return self._encode_all(out, wall_s)

    def _for_me(self, msg: Any) -> bool:
        return getattr(msg, "target_system", 0) in (0, self.system_id) and getattr(
            msg, "target_component", 0) in (0, 1)

    def _dispatch(self, r: mc.Received, wall_s: float, t_s: float, out: list[Any]) -> None:
        m = r.message
        name = r.name
        if not self.sources.allows(name, r.system_id) and self._for_me(m):
            self.counters.foreign_sysid += 1  # a vehicle's id: reflected or impersonated
            return
        if self.trace is not None and name not in ("SET_POSITION_TARGET_LOCAL_NED", "HEARTBEAT"):
            self.trace(f"{self.vehicle.vehicle_id} <- {r.system_id}/{r.component_id}: {m}")
        if name in ("COMMAND_LONG", "COMMAND_INT") and self._for_me(m):
            self.counters.commands += 1
            params = (m.param1, m.param2, m.param3, m.param4,
                      *((m.param5, m.param6, m.param7) if name == "COMMAND_LONG"
                        else (m.x / 1e7, m.y / 1e7, m.z)))
            try:
                result, extra = self._command(m.command, params, t_s)
            except (ValueError, TypeError, OverflowError, KeyError) as exc:  # odd values: say so
                self.counters.handler_errors += 1
                result, extra = C.MAV_RESULT_FAILED, []
                if self.trace is not None:
                    self.trace(f"{self.vehicle.vehicle_id}: command {m.command} failed: {exc}")
            if result == C.MAV_RESULT_UNSUPPORTED:
                self.counters.unsupported += 1
                self.counters.unsupported_ids[int(m.command)] += 1
            out.append(C.MAVLink_command_ack_message(m.command, result, 0, 0, r.system_id,
                                                     r.component_id))
            out.extend(extra)
        elif name == "SET_POSITION_TARGET_LOCAL_NED" and self._for_me(m):
            self._setpoint(m, t_s)
        elif name == "MISSION_REQUEST_LIST" and self._for_me(m):
            # no mission, fence or rally points: an empty list ends the transfer (QGC, MAVProxy)
            out.append(C.MAVLink_mission_count_message(r.system_id, r.component_id, 0,
                                                       m.mission_type))
        elif name == "FILE_TRANSFER_PROTOCOL" and self._for_me(m):
            self._ftp(m, r, out)
        elif name == "PING" and m.target_system == 0:  # a ping request: echo it back
            out.append(C.MAVLink_ping_message(m.time_usec, m.seq, r.system_id, r.component_id))
        elif name == "TIMESYNC" and m.tc1 == 0:
            out.append(C.MAVLink_timesync_message(int(wall_s * 1e9), m.ts1))
        elif name == "PARAM_REQUEST_LIST" and self._for_me(m):
            out.extend(self._param_value(i) for i in range(len(self.params)))
        elif name == "PARAM_REQUEST_READ" and self._for_me(m):
            key = m.param_index if m.param_index >= 0 else nb.c_string(m.param_id)
            if self.params.entry(key) is None:
                out.append(self._param_error(nb.c_string(m.param_id), m.param_index, 1, r))
            else:
                out.append(self._param_value(key))
        elif name == "PARAM_SET" and self._for_me(m):
            pid = nb.c_string(m.param_id)
            try:
                self.params.set_wire(pid, m.param_value, m.param_type)
                out.append(self._param_value(pid))
            except up.ParamError as exc:
                self.counters.param_errors += 1
                out.append(self._param_error(pid, -1, exc.code, r))
                if exc.code != 1:
                    out.append(self._param_value(pid))  # PX4 answers a refused set with the value

    def _ftp(self, m: Any, r: mc.Received, out: list[Any]) -> None:
        header = uav_ftp.parse_header(bytes(m.payload))
        if header is None or not uav_ftp.is_request(header):
            return  # a reply (ACK/NAK) is not ours to answer
        self.counters.ftp_requests += 1
        out.append(C.MAVLink_file_transfer_protocol_message(
            0, r.system_id, r.component_id, list(uav_ftp.reply_payload(header))))

    def _command(self, cmd: int, p: tuple[float, ...], t_s: float) -> tuple[int, list[Any]]:
        v = self.vehicle
        ok, denied = C.MAV_RESULT_ACCEPTED, C.MAV_RESULT_DENIED
        if cmd == C.MAV_CMD_COMPONENT_ARM_DISARM:
            if not math.isfinite(p[0]):
                return denied, []
            if p[0] >= 0.5:
                return (ok if v.arm() else denied), []
            if ut.landed(v) or _int(p[1]) == FORCE_DISARM:
                return (ok if v.disarm() else denied), []
            return denied, []  # PX4 refuses to disarm in the air unless forced
        if cmd == C.MAV_CMD_NAV_TAKEOFF:
            alt = p[6] - self.origin.alt_m if math.isfinite(p[6]) else v.takeoff_alt_m
            if not 0.0 < alt <= MAX_TAKEOFF_ALT_M:
                return denied, []
            return (ok if v.takeoff(alt) else denied), []
        if cmd == C.MAV_CMD_NAV_LAND:
            return (ok if v.land() else denied), []
        if cmd == C.MAV_CMD_NAV_LOITER_UNLIM:
            return (ok if v.hold() else denied), []
        if cmd == C.MAV_CMD_DO_SET_MODE:
            return self._set_mode(p, t_s), []
        if cmd in (C.MAV_CMD_REQUEST_MESSAGE, C.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                   C.MAV_CMD_GET_HOME_POSITION):
            mid = {C.MAV_CMD_REQUEST_MESSAGE: _int(p[0]),
                   C.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: C.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                   C.MAV_CMD_GET_HOME_POSITION: C.MAVLINK_MSG_ID_HOME_POSITION}[cmd]
            msgs = self._message(mid, t_s, {})
            return (ok, msgs) if msgs else (C.MAV_RESULT_UNSUPPORTED, [])
        if cmd == C.MAV_CMD_SET_MESSAGE_INTERVAL:
            stream = self.streams.get(_int(p[0]))
            if stream is None:
                return C.MAV_RESULT_UNSUPPORTED, []
            interval_us = p[1]
            if not math.isfinite(interval_us) or interval_us == 0:
                hz = self.rates_hz[_int(p[0])]
                stream.period_s = 1.0 / hz if hz > 0 else None
            elif interval_us < 0:
                stream.period_s = None
            else:
                stream.period_s = max(interval_us * 1e-6, 0.01)  # at most 100 Hz
            stream.next_wall_s = None
            return ok, []
        if cmd == C.MAV_CMD_GET_MESSAGE_INTERVAL:
            stream = self.streams.get(_int(p[0]))
            if stream is None:
                return C.MAV_RESULT_UNSUPPORTED, []
            us = -1 if stream.period_s is None else int(stream.period_s * 1e6)
            return ok, [C.MAVLink_message_interval_message(_int(p[0]), us)]
        return C.MAV_RESULT_UNSUPPORTED, []

    def _set_mode(self, p: tuple[float, ...], t_s: float) -> int:
        if not _int(p[0], 0) & C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return C.MAV_RESULT_UNSUPPORTED  # only PX4 custom modes are understood
        name = mc.px4_mode_name(_int(p[1]), _int(p[2], 0))
        v = self.vehicle
        if name in ("HOLD", "POSCTL", "ALTCTL", "READY"):
            done = v.hold()
        elif name == "OFFBOARD":
            done = v.set_mode(Mode.OFFBOARD, t_s)
        elif name == "TAKEOFF":
            done = v.takeoff(v.takeoff_alt_m)
        elif name == "LAND":
            done = v.land()
        else:
            return C.MAV_RESULT_UNSUPPORTED
        return C.MAV_RESULT_ACCEPTED if done else C.MAV_RESULT_DENIED

    def _setpoint(self, m: Any, t_s: float) -> None:
        if m.coordinate_frame != C.MAV_FRAME_LOCAL_NED:
            self.counters.bad_setpoints += 1
            return
        mask = int(m.type_mask)
        pos_ned, vel_ned = (m.x, m.y, m.z), (m.vx, m.vy, m.vz)
        nav_ned = mc.enu_to_ned(self.vehicle.nav_position_enu_m)
        target = []
        for axis in range(3):
            if not mask & _POS_IGNORE[axis]:
                target.append(pos_ned[axis])
            elif not mask & _VEL_IGNORE[axis]:  # velocity: a carrot one gain-time ahead
                target.append(nav_ned[axis] + vel_ned[axis] / POSITION_GAIN_1_S)
            else:
                target.append(nav_ned[axis])
        if not all(math.isfinite(c) for c in target):
            self.counters.bad_setpoints += 1
            return
        if not mask & C.POSITION_TARGET_TYPEMASK_YAW_IGNORE and math.isfinite(m.yaw):
            self._yaw_rad = float(m.yaw)
        self.vehicle.set_setpoint(mc.ned_to_enu(target), t_s)
        self.counters.setpoints += 1

    # --- parameters ------------------------------------------------------------------

    def _param_changed(self, name: str, value: float) -> None:
        v = self.vehicle
        if name == "MPC_XY_VEL_MAX":
            v.limits = replace(v.limits, max_speed_m_s=value)
        elif name == "MPC_ACC_HOR_MAX":
            v.limits = replace(v.limits, max_accel_m_s2=value)
        elif name == "COM_OF_LOSS_T":
            v.setpoint_timeout_s = value  # mission seconds, like --setpoint-timeout
        elif name == "MIS_TAKEOFF_ALT":
            v.takeoff_alt_m = value

    def _param_value(self, key: str | int) -> Any:
        index, spec, value = self.params.entry(key)
        return C.MAVLink_param_value_message(spec.name.encode(),
                                             up.to_wire(value, spec.param_type),
                                             spec.param_type, len(self.params), index)

    def _param_error(self, pid: str, index: int, code: int, r: mc.Received) -> Any:
        return C.MAVLink_param_error_message(r.system_id, r.component_id, pid.encode()[:16],
                                             index, code)

    # --- outgoing --------------------------------------------------------------------

    def telemetry(self, wall_s: float, t_s: float,
                  neighbours: Callable[[], Mapping[str, float]]) -> list[bytes]:
        """Frames of every stream due at ``wall_s``, plus pending status texts;
        ``neighbours()`` gives the radio's table ``{id: quality}`` when it is due."""
        self._notice_events()
        msgs, self._pending = self._pending, []
        for mid, s in self.streams.items():
            if s.period_s is None:
                continue
            if s.next_wall_s is None:
                s.next_wall_s = wall_s + s.period_s * self.phase
            if wall_s < s.next_wall_s:
                continue
            s.next_wall_s += s.period_s
            if s.next_wall_s < wall_s - s.period_s:
                s.next_wall_s = wall_s  # fell far behind: skip, do not burst
            table = mid == C.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT
            if table and t_s < self._table_free_t_s:
                self.counters.tables_deferred += 1  # over TABLE_FRAMES_PER_MISSION_S: skip
                continue
            try:
                out = self._message(mid, t_s, neighbours() if table else {})
            except (ValueError, OverflowError):  # e.g. a spoofed fix far outside the world
                self.counters.telemetry_errors += 1
                continue
            if table:
                self._table_free_t_s = t_s + len(out) / TABLE_FRAMES_PER_MISSION_S
            msgs.extend(out)
        return self._encode_all(msgs, wall_s)

    def _encode_all(self, msgs: list[Any], wall_s: float) -> list[bytes]:
        out = []
        for m in msgs:
            try:
                out.append(self.codec.encode(m, wall_s + self.unix_offset_s))
            except (struct.error, OverflowError, ValueError):  # a field that cannot be packed
                self.counters.telemetry_errors += 1
        return out

    def _notice_events(self) -> None:
        v = self.vehicle
        if v.failsafes != self._failsafes_seen:
            self._failsafes_seen = v.failsafes
            self.counters.failsafes_reported += 1
            self._pending.extend(self._statustext(
                C.MAV_SEVERITY_WARNING, "Failsafe: offboard setpoints lost, holding position"))
        rejected = self.codec.counters.rejected
        if rejected != self._rejected_seen:
            self._rejected_seen = rejected
            self._pending.extend(self._statustext(
                C.MAV_SEVERITY_WARNING, f"signing: {rejected} unsigned, badly signed or "
                                        "replayed frames rejected"))

    def _message(self, mid: int, t_s: float, neighbours: Mapping[str, float]) -> list[Any]:
        return ut.message(mid, self.vehicle, self.system_id, t_s, self.origin, self._yaw_rad,
                          neighbours, self.vehicle_ids)

    def _statustext(self, severity: int, text: str) -> list[Any]:
        """STATUSTEXT of ``text``, chunked (a fresh nonzero id) when it exceeds 50 bytes."""
        if len(text.encode()) > ut.STATUSTEXT_LEN:
            self._text_id = self._text_id % 0xFFFF + 1
        return ut.statustexts(severity, text, self._text_id)



def _int(x: float, default: int = -1) -> int:
    """A command parameter as an integer; NaN (MAVSDK's "unused") and infinities -> default."""
    return int(x) if math.isfinite(x) and abs(x) < 2**31 else default
