"""The UAV endpoint takes commands from ground stations only: a command, setpoint or parameter
write from a vehicle's system id (the team's own traffic reflected, or a vehicle posing as a
ground station) changes nothing, gets no answer and is counted; reads and pings still work."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as C  # noqa: N812

from groundstation.mission import Origin
from groundstation.protocol import mavlink_codec as mc
from sim_vehicles.gnss import GnssReceiver
from sim_vehicles.kinematics import KinematicLimits
from sim_vehicles.uav.protocol import UavEndpoint
from sim_vehicles.uav.sources import CommandSources, parse_sysids
from sim_vehicles.vehicle import SimVehicle

ORIGIN = Origin(47.397742, 8.545594, 488.0)
IDS = ("uav1", "uav2", "uav3")
POS_ONLY = 0b0000_1101_1111_1000


def endpoint(sources: CommandSources | None = None) -> UavEndpoint:
    vehicle = SimVehicle("uav2", "uav", (2.0, 0.5, 3.0), KinematicLimits(2.0, 2.0),
                         GnssReceiver(noise_m=0.0))
    return UavEndpoint(vehicle, 2, mc.MavlinkCodec(2, 1), ORIGIN, IDS,
                       sources=sources if sources is not None else CommandSources.of((1, 2, 3)))


def frames(system_id: int) -> dict[str, bytes]:
    """What a ground station sends to change state, packed by pymavlink as ``system_id``."""
    mav = C.MAVLink(None, srcSystem=system_id, srcComponent=190)
    msgs = {
        "arm": C.MAVLink_command_long_message(2, 1, C.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                              1, 0, 0, 0, 0, 0, 0),
        "arm_int": C.MAVLink_command_int_message(2, 1, 0, C.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0,
                                                 1, 0, 0, 0, 0, 0, 0),
        "setpoint": C.MAVLink_set_position_target_local_ned_message(
            0, 2, 1, C.MAV_FRAME_LOCAL_NED, POS_ONLY, 40.0, 30.0, -5.0, 0, 0, 0, 0, 0, 0, 0, 0),
        "param": C.MAVLink_param_set_message(2, 1, b"MPC_XY_VEL_MAX", 9.0,
                                             C.MAV_PARAM_TYPE_REAL32),
        "ftp": C.MAVLink_file_transfer_protocol_message(0, 2, 1, [0] * 251),
    }
    return {k: bytes(m.pack(mav)) for k, m in msgs.items()}


def replies(ep: UavEndpoint, frame: bytes) -> list[str]:
    rx = mc.MavlinkCodec(255, 190)
    return [r.name for f in ep.handle(frame, 0.0, 0.0) for r in rx.parse(f)]


@pytest.mark.parametrize("source", [1, 2, 3, 0])
def test_commands_from_a_vehicle_id_change_nothing_and_are_counted(source):
    ep = endpoint()
    v = ep.vehicle
    speed = v.limits.max_speed_m_s
    answered = {k: replies(ep, f) for k, f in frames(source).items()}
    assert answered == {k: [] for k in answered}  # no COMMAND_ACK, PARAM_VALUE, FTP reply
    assert not v.armed and v.limits.max_speed_m_s == speed
    assert ep.counters.foreign_sysid == 5
    assert ep.counters.commands == ep.counters.setpoints == ep.counters.ftp_requests == 0


def test_the_same_commands_from_a_ground_station_are_obeyed():
    ep = endpoint()
    got = {k: replies(ep, f) for k, f in frames(255).items()}
    assert got["arm"] == ["COMMAND_ACK"] and got["param"] == ["PARAM_VALUE"]
    assert ep.vehicle.armed and ep.vehicle.limits.max_speed_m_s == 9.0
    assert ep.counters.setpoints == 1 and ep.counters.foreign_sysid == 0


def test_reads_and_pings_from_a_vehicle_id_are_still_answered():
    ep = endpoint()
    mav = C.MAVLink(None, srcSystem=1, srcComponent=1)
    ping = bytes(C.MAVLink_ping_message(5, 7, 0, 0).pack(mav))
    read = bytes(C.MAVLink_param_request_read_message(2, 1, b"MAV_SYS_ID", -1).pack(mav))
    assert replies(ep, ping) == ["PING"] and replies(ep, read) == ["PARAM_VALUE"]
    assert ep.counters.foreign_sysid == 0


def test_a_command_for_another_vehicle_is_not_ours_to_count():
    ep = endpoint()
    mav = C.MAVLink(None, srcSystem=1, srcComponent=1)
    other = C.MAVLink_command_long_message(3, 1, C.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                           1, 0, 0, 0, 0, 0, 0)
    assert replies(ep, bytes(other.pack(mav))) == []
    assert ep.counters.foreign_sysid == 0 and ep.counters.commands == 0


def test_an_explicit_gcs_list_admits_only_those_ids():
    ep = endpoint(CommandSources.of((1, 2, 3), parse_sysids("255, 245")))
    assert replies(ep, frames(250)["arm"]) == [] and not ep.vehicle.armed
    assert replies(ep, frames(245)["arm"]) == ["COMMAND_ACK"] and ep.vehicle.armed
    assert ep.counters.foreign_sysid == 1


def test_the_default_endpoint_refuses_its_own_id():
    vehicle = SimVehicle("uav2", "uav", (0.0, 0.0, 3.0), KinematicLimits(2.0, 2.0),
                         GnssReceiver(noise_m=0.0))
    ep = UavEndpoint(vehicle, 2, mc.MavlinkCodec(2, 1), ORIGIN, IDS)
    assert replies(ep, frames(2)["arm"]) == [] and ep.counters.foreign_sysid == 1
    assert replies(ep, frames(1)["arm"]) == ["COMMAND_ACK"]  # no team given: only its own id


@pytest.mark.parametrize("text", ["", "0", "256", "255,x", "-1"])
def test_gcs_sysid_lists_are_checked(text):
    with pytest.raises(ValueError, match="--gcs-sysid"):
        parse_sysids(text)
