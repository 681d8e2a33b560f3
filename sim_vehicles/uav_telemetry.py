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

#: SYS_STATUS sensors present, enabled and healthy (PREARM_CHECK healthy: armable).
_SENSORS = (C.MAV_SYS_STATUS_SENSOR_3D_GYRO | C.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | C.MAV_SYS_STATUS_SENSOR_3D_MAG | C.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | C.MAV_SYS_STATUS_SENSOR_GPS | C.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
            | C.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | C.MAV_SYS_STATUS_SENSOR_YAW_POSITION
            | C.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL | C.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
            | C.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | C.MAV_SYS_STATUS_AHRS
            | C.MAV_SYS_STATUS_PREARM_CHECK)
#: AUTOPILOT_VERSION.capabilities: what MAVSDK and QGC check before they use a feature.
CAPABILITIES = (C.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | C.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | C.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                | C.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED)
#: PX4 mode reported in HEARTBEAT for each vehicle mode (LANDED shows as HOLD, on the ground).
_MODE_NAME = {Mode.HOLD: "HOLD", Mode.OFFBOARD: "OFFBOARD", Mode.TAKEOFF: "TAKEOFF",
              Mode.LAND: "LAND", Mode.LANDED: "HOLD"}


def landed(v: SimVehicle) -> bool:
    """On the ground: LANDED, or disarmed at (near) ground level."""
    return v.mode == Mode.LANDED or (not v.armed and v.nav_position_enu_m[2] <= 0.05)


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
    if mid == C.MAVLINK_MSG_ID_GPS_RAW_INT:
        g = mc.global_position_int(ms, nav, (0, 0, 0), origin)
        vel = v.velocity_enu_m_s
        speed = float(np.hypot(vel[0], vel[1]))
        cog = int(round(math.degrees(math.atan2(vel[0], vel[1])) % 360 * 100)) % 36000
        return [C.MAVLink_gps_raw_int_message(
            int(t_s * 1e6), v.fix.fix_type, g.lat, g.lon, g.alt,
            int(v.fix.hdop * 100), int(v.fix.hdop * 150), int(speed * 100),
            cog if speed > 0.05 else 65535, v.fix.satellites, g.alt,
            int(v.receiver.noise_m * 1000), int(v.receiver.noise_m * 1500), 50, 0, 0)]
    if mid == C.MAVLINK_MSG_ID_SYS_STATUS:
        return [C.MAVLink_sys_status_message(_SENSORS, _SENSORS, _SENSORS, 0, 65535, -1, -1,
                                             0, 0, 0, 0, 0, 0)]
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
