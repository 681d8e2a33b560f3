"""Telemetry of a simulated PX4-like UAV: the MAVLink messages of each stream, from the model."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from groundstation.protocol import mavlink_codec as mc
from groundstation.protocol import mavlink_neighbours as nb
from groundstation.protocol.mavlink_codec import C
from sim_vehicles.vehicle import Mode, SimVehicle

#: SYS_STATUS sensors present and enabled: what the simulator models. The IMU, compass and
#: barometer of a PX4 SITL (MAVSDK's and QGC's health checks read their bits), the GNSS
#: receiver, the estimator (AHRS), yaw and the position controller (kinematics.py) and the
#: pre-arm check (always armable). No attitude loop or motors (a point mass), no RC, no fence.
SENSORS = (C.MAV_SYS_STATUS_SENSOR_3D_GYRO | C.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | C.MAV_SYS_STATUS_SENSOR_3D_MAG | C.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
           | C.MAV_SYS_STATUS_SENSOR_GPS | C.MAV_SYS_STATUS_SENSOR_YAW_POSITION
           | C.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
           | C.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | C.MAV_SYS_STATUS_AHRS
           | C.MAV_SYS_STATUS_PREARM_CHECK)
#: Health bits set although not present: the geofence is "not breached", as ArduPilot reports
#: it. MAVProxy's fence module starts from healthy and says "fence breach" at the first
#: SYS_STATUS whose health lacks MAV_SYS_STATUS_GEOFENCE, present or not.
HEALTHY_ABSENT = C.MAV_SYS_STATUS_GEOFENCE
#: Longest STATUSTEXT.text; a longer text goes out in MAVLink 2 chunks.
STATUSTEXT_LEN = 50
#: AUTOPILOT_VERSION.capabilities: what MAVSDK and QGC check before they use a feature.
#: No MAVLINK_FTP (FILE_TRANSFER_PROTOCOL is NAKed, uav_ftp.py) and no MISSION_* (the mission
#: lists are empty: MISSION_COUNT 0); COMMAND_INT is handled like COMMAND_LONG.
CAPABILITIES = (C.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | C.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | C.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | C.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                | C.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED)
#: PX4 mode reported in HEARTBEAT for each vehicle mode (LANDED shows as HOLD, on the ground).
_MODE_NAME = {Mode.HOLD: "HOLD", Mode.OFFBOARD: "OFFBOARD", Mode.TAKEOFF: "TAKEOFF",
              Mode.LAND: "LAND", Mode.LANDED: "HOLD"}


def landed(v: SimVehicle) -> bool:
    """On the ground: LANDED, or disarmed at (near) ground level."""
    return v.mode == Mode.LANDED or (not v.armed and v.nav_position_enu_m[2] <= 0.05)


def sensors_health(v: SimVehicle) -> int:
    """SYS_STATUS health: every sensor of :data:`SENSORS` (GPS only with a 3-D fix or better),
    plus :data:`HEALTHY_ABSENT`."""
    health = SENSORS | HEALTHY_ABSENT
    if v.fix.fix_type < 3:
        health &= ~C.MAV_SYS_STATUS_SENSOR_GPS
    return health


#: ESTIMATOR_STATUS flags of an estimator aided by GNSS (PX4's when all is well).
ESTIMATOR_OK = (C.ESTIMATOR_ATTITUDE | C.ESTIMATOR_VELOCITY_HORIZ | C.ESTIMATOR_VELOCITY_VERT
                | C.ESTIMATOR_POS_HORIZ_REL | C.ESTIMATOR_POS_HORIZ_ABS | C.ESTIMATOR_POS_VERT_ABS
                | C.ESTIMATOR_PRED_POS_HORIZ_REL | C.ESTIMATOR_PRED_POS_HORIZ_ABS)


def estimator_status(v: SimVehicle, t_s: float) -> list[Any]:
    """ESTIMATOR_STATUS of a vehicle with an estimator ([] without one): the GNSS position
    test ratios, ``ESTIMATOR_GPS_GLITCH`` while the fix is rejected or the receiver flags a
    counterfeit, the horizontal and vertical accuracy of the estimate."""
    s = v.estimator_status()
    if s is None:
        return []
    flags = ESTIMATOR_OK
    if v.gps_glitch():
        flags |= C.ESTIMATOR_GPS_GLITCH
    return [C.MAVLink_estimator_status_message(
        int(t_s * 1e6), flags, 0.0, min(s.pos_horiz_ratio, 1e6), min(s.pos_vert_ratio, 1e6),
        0.0, 0.0, 0.0, s.pos_horiz_accuracy_m, s.pos_horiz_accuracy_m)]


def statustexts(severity: int, text: str, text_id: int) -> list[Any]:
    """STATUSTEXT message(s) of ``text``: one with ``id`` 0 when it fits in
    :data:`STATUSTEXT_LEN` bytes, else MAVLink 2 chunks.

    Parameters
    ----------
    severity : int
        MAV_SEVERITY.
    text : str
        The text (UTF-8; at most 255 chunks are sent, the rest is cut).
    text_id : int
        ``id`` of the chunks, 1..65535, different from the sender's previous chunked text.

    Returns
    -------
    list
        Chunks ``chunk_seq`` 0, 1, ... of 50 bytes each but the last, which is shorter
        (an empty chunk follows a text of a multiple of 50 bytes), so that the NUL that pads
        it marks the end, as MAVProxy and QGC reassemble them.
    """
    raw = text.encode()
    if len(raw) <= STATUSTEXT_LEN:
        return [C.MAVLink_statustext_message(severity, raw, 0, 0)]
    if not 0 < text_id <= 0xFFFF:
        raise ValueError(f"STATUSTEXT id {text_id} outside 1..65535")
    raw = raw[:255 * STATUSTEXT_LEN - 1]
    chunks = [raw[i:i + STATUSTEXT_LEN] for i in range(0, len(raw), STATUSTEXT_LEN)]
    if len(chunks[-1]) == STATUSTEXT_LEN:
        chunks.append(b"")
    return [C.MAVLink_statustext_message(severity, c, text_id, k) for k, c in enumerate(chunks)]


def message(mid: int, v: SimVehicle, system_id: int, t_s: float, origin: Any, yaw_rad: float,
            neighbours: Mapping[str, float], vehicle_ids: Sequence[str]) -> list[Any]:
    """The message(s) of stream ``mid`` for vehicle ``v`` at mission time ``t_s`` ([] if none)."""
    t_s = max(t_s, 0.0)  # before mission time 0 (a drill's warm-up) the boot clock reads 0
    ms = int(t_s * 1000)
    nav = v.nav_position_enu_m
    if mid == C.MAVLINK_MSG_ID_HEARTBEAT:
        mode = _MODE_NAME[v.mode]
        base = C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | C.MAV_MODE_FLAG_STABILIZE_ENABLED
        if mode == "OFFBOARD":
            base |= C.MAV_MODE_FLAG_GUIDED_ENABLED
        else:
            base |= C.MAV_MODE_FLAG_AUTO_ENABLED | C.MAV_MODE_FLAG_GUIDED_ENABLED
        if v.armed:
            base |= C.MAV_MODE_FLAG_SAFETY_ARMED
        state = C.MAV_STATE_ACTIVE if v.armed else C.MAV_STATE_STANDBY
        return [C.MAVLink_heartbeat_message(C.MAV_TYPE_QUADROTOR, C.MAV_AUTOPILOT_PX4, base,
                                            mc.px4_custom_mode(mode), state, 3)]
    if mid == C.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
        return [mc.global_position_int(ms, nav, v.velocity_enu_m_s, origin,
                                       math.degrees(yaw_rad))]
    if mid == C.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
        return [mc.local_position_ned(ms, nav, v.velocity_enu_m_s)]
    if mid == C.MAVLINK_MSG_ID_ATTITUDE:
        return [C.MAVLink_attitude_message(ms & 0xFFFFFFFF, 0.0, 0.0, yaw_rad,
                                           0.0, 0.0, 0.0)]
    if mid == C.MAVLINK_MSG_ID_GPS_RAW_INT:  # the receiver's own fix, not the estimate
        g = mc.global_position_int(ms, np.array(v.fix.position_enu_m), (0, 0, 0), origin)
        vel = v.velocity_enu_m_s
        speed = float(np.hypot(vel[0], vel[1]))
        cog = int(round(math.degrees(math.atan2(vel[0], vel[1])) % 360 * 100)) % 36000
        return [C.MAVLink_gps_raw_int_message(
            int(t_s * 1e6), v.fix.fix_type, g.lat, g.lon, g.alt,
            int(v.fix.hdop * 100), int(v.fix.hdop * 150), int(speed * 100),
            cog if speed > 0.05 else 65535, v.fix.satellites, g.alt,
            int(v.receiver.noise_m * 1000), int(v.receiver.noise_m * 1500), 50, 0, 0)]
    if mid == C.MAVLINK_MSG_ID_ESTIMATOR_STATUS:
        return estimator_status(v, t_s)
    if mid == C.MAVLINK_MSG_ID_SYS_STATUS:
        return [C.MAVLink_sys_status_message(SENSORS, SENSORS, sensors_health(v), 0, 65535, -1,
                                             -1, 0, 0, 0, 0, 0, 0)]
    if mid == C.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
        state = {Mode.TAKEOFF: C.MAV_LANDED_STATE_TAKEOFF,
                 Mode.LAND: C.MAV_LANDED_STATE_LANDING}.get(
            v.mode, C.MAV_LANDED_STATE_ON_GROUND if landed(v) else C.MAV_LANDED_STATE_IN_AIR)
        return [C.MAVLink_extended_sys_state_message(C.MAV_VTOL_STATE_UNDEFINED, state)]
    if mid == C.MAVLINK_MSG_ID_HOME_POSITION:
        g = mc.global_position_int(ms, v.home_enu_m, (0, 0, 0), origin)
        n, e, d = mc.enu_to_ned(v.home_enu_m)
        return [C.MAVLink_home_position_message(g.lat, g.lon, g.alt, n, e, d, [1, 0, 0, 0],
                                                0, 0, 0, int(t_s * 1e6))]
    if mid == C.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT:
        return nb.encode_neighbours(ms, neighbours, vehicle_ids)
    if mid == C.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
        px4_v1_15 = (1 << 24) | (15 << 16) | (0 << 8) | 255  # major.minor.patch.release
        return [C.MAVLink_autopilot_version_message(
            CAPABILITIES, px4_v1_15, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
            0x5157_0000 + system_id, [0] * 18)]
    return []
