"""A signing planner's team link on loopback: unsigned frames from a vehicle's system id, of
any message, never touch its position, liveness, mode or armed state; each is counted.
Frames are packed and signed by pymavlink itself, not by our codec."""

from __future__ import annotations

import socket
import time

import pytest
from proc_helpers import wait_until
from pymavlink.dialects.v20 import common as C  # noqa: N812

from groundstation.drill.supervise import free_udp_ports
from groundstation.transport.c2 import C2Spec, GeoOrigin
from groundstation.transport.mavlink_team import MavlinkTeamLink

KEY = bytes(range(32))
OFFBOARD = 6 << 16  # PX4 custom_mode: main mode 6
HOLD = (4 << 16) | (3 << 24)  # AUTO.LOITER


def packer(key: bytes | None, system_id: int = 1) -> C.MAVLink:
    mav = C.MAVLink(None, srcSystem=system_id, srcComponent=1)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.link_id = system_id
        mav.signing.timestamp = int((time.time() - 1420070400) * 100_000)
        mav.signing.sign_outgoing = True
    return mav


def heartbeat(mav: C.MAVLink, *, armed: bool, custom_mode: int) -> bytes:
    base = C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (C.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    return bytes(C.MAVLink_heartbeat_message(C.MAV_TYPE_QUADROTOR, C.MAV_AUTOPILOT_PX4, base,
                                             custom_mode, C.MAV_STATE_ACTIVE, 3).pack(mav))


def telemetry(mav: C.MAVLink, north_m: float) -> list[bytes]:
    """Every stream a PX4 sends that carries state, at ``north_m`` north of the origin."""
    msgs = [C.MAVLink_local_position_ned_message(1000, north_m, 0.0, -10.0, 1.0, 0.0, 0.0),
            C.MAVLink_global_position_int_message(1000, 474000000, 85000000, 498000, 10000,
                                                  100, 0, 0, 0),
            C.MAVLink_sys_status_message(0, 0, 0, 0, 0, -1, -1, 0, 0, 0, 0, 0, 0),
            C.MAVLink_extended_sys_state_message(0, C.MAV_LANDED_STATE_IN_AIR),
            C.MAVLink_gps_raw_int_message(0, 3, 474000000, 85000000, 498000, 100, 100, 0, 0,
                                          12)]
    return [bytes(m.pack(mav)) for m in msgs]


@pytest.fixture
def link():
    base = free_udp_ports(2)
    spec = C2Spec(team="uav", transport="mavlink", vehicle_ids=("uav1", "uav2"),
                  mission_vehicle_ids=("uav1", "uav2"), origin=GeoOrigin(47.4, 8.5, 488.0),
                  address=f"udpin://127.0.0.1:{base}", signing_key=KEY)
    made = MavlinkTeamLink(spec)
    uav1 = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    uav1.bind(("127.0.0.1", 0))
    made.start()
    try:
        yield made, lambda d: uav1.sendto(d, ("127.0.0.1", base))
    finally:
        made.close()
        uav1.close()


def counts(link: MavlinkTeamLink) -> dict[str, int]:
    return link.security_counts()["vehicles"]["uav1"]


def test_unsigned_frames_of_any_message_never_make_a_track(link):
    team, send = link
    forger = packer(None)
    send(heartbeat(forger, armed=True, custom_mode=OFFBOARD))
    for frame in telemetry(forger, 50.0):
        send(frame)
    wait_until(lambda: counts(team)["unsigned"] == 5 and counts(team)["unsigned_ignored"] == 1,
               "the link to count five unsigned frames refused and one heartbeat ignored")
    assert team.tracks() == {}
    assert counts(team)["accepted"] == 1  # the heartbeat, which the codec lets through
    assert team.security_counts()["signing"] is True


def test_unsigned_frames_do_not_move_a_live_signed_vehicle(link):
    team, send = link
    genuine = packer(KEY)
    send(heartbeat(genuine, armed=False, custom_mode=HOLD))
    for frame in telemetry(genuine, 5.0):
        send(frame)
    wait_until(lambda: team.tracks().get("uav1"), "uav1's signed telemetry")
    wait_until(lambda: counts(team)["accepted"] >= 4, "every signed frame the planner reads")
    track = team.tracks()["uav1"]
    assert track.position_enu_m == pytest.approx((0.0, 5.0, 10.0)) and not track.armed
    forger = packer(None)
    send(heartbeat(forger, armed=True, custom_mode=OFFBOARD))
    for frame in telemetry(forger, 50.0):
        send(frame)
    wait_until(lambda: counts(team)["unsigned"] == 5 and counts(team)["unsigned_ignored"] == 1,
               "the link to count the forger's frames")
    after = team.tracks()["uav1"]
    assert after == track  # same position, mode, armed state and last-heard time
    assert counts(team)["bad_signature"] == counts(team)["replayed"] == 0
