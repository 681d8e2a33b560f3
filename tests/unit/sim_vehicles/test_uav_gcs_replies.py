"""What stock ground stations (MAVProxy, QGC) get from the UAV endpoint: FTP NAKs, complete
STATUSTEXTs, SYS_STATUS without false alarms, AUTOPILOT_VERSION capabilities that hold."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from groundstation.mission import Origin
from groundstation.protocol import mavlink_codec as mc
from groundstation.protocol.mavlink_codec import C
from sim_vehicles.gnss import GnssReceiver
from sim_vehicles.kinematics import KinematicLimits
from sim_vehicles.uav import telemetry as ut
from sim_vehicles.uav.protocol import UavEndpoint
from sim_vehicles.vehicle import Mode, SimVehicle

ORIGIN = Origin(47.397742, 8.545594, 488.0)
POS_ONLY = 0b0000_1101_1111_1000
FTP_HEADER = "<HBBBBBBI"  # seq, session, opcode, size, req_opcode, burst_complete, pad, offset
FAILSAFE = "Failsafe: offboard setpoints lost, holding position"


def make_endpoint() -> tuple[UavEndpoint, mc.MavlinkCodec]:
    vehicle = SimVehicle("uav2", "uav", (2.0, 0.5, 3.0), KinematicLimits(2.0, 2.0),
                         GnssReceiver(noise_m=0.0))
    return UavEndpoint(vehicle, 2, mc.MavlinkCodec(2, 1), ORIGIN, ("uav1", "uav2")), \
        mc.MavlinkCodec(245, 190)


def send(ep: UavEndpoint, gcs: mc.MavlinkCodec, name: str, t_s: float = 0.0, **fields) -> list:
    frame = gcs.encode(gcs.build(name, **fields))
    return [r for f in ep.handle(frame, t_s, t_s) for r in gcs.parse(f)]


def ftp_request(seq: int, session: int, opcode: int, data: bytes = b"", offset: int = 0) -> list:
    head = struct.pack(FTP_HEADER, seq, session, opcode, len(data), 0, 0, 0, offset)
    return list((head + data).ljust(251, b"\0"))


def run(ep: UavEndpoint, seconds: float, t0: float, setpoint=None, dt: float = 0.02):
    out, t = [], t0
    rng = np.random.default_rng(0)
    for _ in range(int(round(seconds / dt))):
        t += dt
        if setpoint is not None:
            ep.vehicle.set_setpoint(setpoint, t)
        ep.vehicle.tick(t, dt, rng)
        out += ep.telemetry(t, t, lambda: {})
    return out, t


def reassemble(msgs) -> list[str]:
    """Texts as the MAVLink spec defines them: id 0 alone; else chunks 0.. of one id, the
    last one shorter than 50 characters (NUL-terminated)."""
    texts, parts = [], {}
    for m in msgs:
        text = m.text if isinstance(m.text, str) else m.text.decode()
        if m.id == 0:
            texts.append(text)
            continue
        chunks = parts.setdefault(m.id, {})
        chunks[m.chunk_seq] = text
        if len(text) < 50:
            assert sorted(chunks) == list(range(len(chunks))), "a chunk is missing"
            texts.append("".join(chunks[k] for k in sorted(chunks)))
            del parts[m.id]
    assert not parts, f"unterminated chunked texts: {parts}"
    return texts


# --- MAVLink FTP -----------------------------------------------------------------------------

@pytest.mark.parametrize(("opcode", "data"), [(4, b"@PARAM/param.pck"), (3, b"/"), (15, b""),
                                              (2, b""), (1, b"")])
def test_every_ftp_command_gets_a_nak_unknown_command(opcode, data):
    ep, gcs = make_endpoint()
    [r] = send(ep, gcs, "FILE_TRANSFER_PROTOCOL", target_network=0, target_system=2,
               target_component=1, payload=ftp_request(41, 3, opcode, data, offset=7))
    m = r.message
    assert m.get_type() == "FILE_TRANSFER_PROTOCOL"
    assert (m.target_network, m.target_system, m.target_component) == (0, 245, 190)
    raw = bytes(m.payload)
    seq, session, op, size, req_op, burst, _, offset = struct.unpack_from(FTP_HEADER, raw)
    assert (seq, session, op, size, req_op, burst) == (42, 3, 129, 1, opcode, 0)
    assert raw[12] == 7  # MAV_FTP_ERR_UNKNOWNCOMMAND (mavlink.io/en/services/ftp.html)
    assert offset == 7
    assert ep.counters.ftp_requests == 1


def test_ftp_seq_wraps_none_is_acked_and_replies_or_others_requests_are_ignored():
    ep, gcs = make_endpoint()
    [r] = send(ep, gcs, "FILE_TRANSFER_PROTOCOL", target_network=0, target_system=0,
               target_component=0, payload=ftp_request(65535, 0, 4, b"x"))
    assert struct.unpack_from("<H", bytes(r.message.payload))[0] == 0
    [r] = send(ep, gcs, "FILE_TRANSFER_PROTOCOL", target_network=0, target_system=2,
               target_component=1, payload=ftp_request(9, 0, 0))  # None: "always ACKed"
    assert struct.unpack_from(FTP_HEADER, bytes(r.message.payload))[:5] == (10, 0, 128, 0, 0)
    for target, opcode in ((2, 128), (2, 129), (3, 4)):  # replies; another system's request
        assert send(ep, gcs, "FILE_TRANSFER_PROTOCOL", target_network=0, target_system=target,
                    target_component=1, payload=ftp_request(5, 0, opcode)) == []
    assert ep.counters.ftp_requests == 2


# --- STATUSTEXT --------------------------------------------------------------------------------

@given(st.text(alphabet=st.characters(min_codepoint=32, max_codepoint=126), min_size=1,
               max_size=400), st.integers(1, 65535))
def test_statustexts_reassemble_to_the_whole_text(text, text_id):
    msgs = ut.statustexts(C.MAV_SEVERITY_INFO, text, text_id)
    codec = mc.MavlinkCodec(2, 1)
    decoded = [r.message for m in msgs for r in codec.parse(codec.encode(m))]
    assert reassemble(decoded) == [text]
    if len(text) <= 50:
        assert len(decoded) == 1 and decoded[0].id == 0
    else:
        assert {m.id for m in decoded} == {text_id}
        assert len(decoded) == len(text) // 50 + 1  # a multiple of 50: an empty last chunk


def test_failsafe_text_is_chunked_with_fresh_ids_and_arrives_whole():
    ep, gcs = make_endpoint()
    t, ids = 0.0, set()
    for _ in range(3):  # three offboard losses
        ep.vehicle.arm()
        ep.vehicle.set_setpoint((2.0, 0.5, 3.0), t)
        assert ep.vehicle.set_mode(Mode.OFFBOARD, t)
        frames, t = run(ep, 0.5, t, setpoint=(2.0, 0.5, 3.0))
        frames, t = run(ep, 2.0, t)  # no setpoints for COM_OF_LOSS_T = 1 s
        texts = [r.message for f in frames for r in gcs.parse(f)
                 if r.name == "STATUSTEXT" and r.message.id != 0]
        assert reassemble(texts) == [FAILSAFE]
        assert texts[0].severity == C.MAV_SEVERITY_WARNING
        ids |= {m.id for m in texts}
    assert ep.counters.failsafes_reported == 3
    assert len(ids) == 3  # a fresh id per chunked text: chunks of two texts never mix


# --- SYS_STATUS and AUTOPILOT_VERSION ---------------------------------------------------------

def test_sys_status_bits_are_consistent_and_raise_no_fence_breach():
    ep, gcs = make_endpoint()
    frames, _ = run(ep, 1.5, 0.0)
    [ss, *_] = [r.message for f in frames for r in gcs.parse(f) if r.name == "SYS_STATUS"]
    present, enabled = ss.onboard_control_sensors_present, ss.onboard_control_sensors_enabled
    health = ss.onboard_control_sensors_health
    assert present == enabled and present & health == present  # everything claimed is healthy
    fence = C.MAV_SYS_STATUS_GEOFENCE
    assert not present & fence and not enabled & fence
    # MAVProxy's fence module starts "healthy" and says "fence breach" on a cleared health bit
    assert health & fence
    for absent in (C.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS, C.MAV_SYS_STATUS_SENSOR_RC_RECEIVER,
                   C.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION, C.MAV_SYS_STATUS_LOGGING):
        assert not present & absent
    for needed in ("SENSOR_3D_GYRO", "SENSOR_3D_ACCEL", "SENSOR_3D_MAG", "SENSOR_GPS",
                   "PREARM_CHECK"):  # MAVSDK's health_all_ok reads these health bits
        assert health & getattr(C, f"MAV_SYS_STATUS_{needed}")


def test_autopilot_version_claims_only_what_is_answered():
    ep, gcs = make_endpoint()
    replies = send(ep, gcs, "COMMAND_LONG", target_system=2, target_component=1,
                   command=C.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, confirmation=0, param1=1,
                   param2=0, param3=0, param4=0, param5=0, param6=0, param7=0)
    [av] = [r.message for r in replies if r.name == "AUTOPILOT_VERSION"]
    caps = av.capabilities
    for bit in ("MAVLINK2", "COMMAND_INT", "PARAM_FLOAT", "SET_POSITION_TARGET_LOCAL_NED"):
        assert caps & getattr(C, f"MAV_PROTOCOL_CAPABILITY_{bit}"), bit
    for bit in ("FTP", "MISSION_INT", "MISSION_FLOAT", "MISSION_FENCE", "MISSION_RALLY"):
        assert not caps & getattr(C, f"MAV_PROTOCOL_CAPABILITY_{bit}"), bit
    # COMMAND_INT is claimed: it must work (arm through it)
    [ack] = [r.message for r in send(
        ep, gcs, "COMMAND_INT", target_system=2, target_component=1, frame=0,
        command=C.MAV_CMD_COMPONENT_ARM_DISARM, current=0, autocontinue=0, param1=1, param2=0,
        param3=0, param4=0, x=0, y=0, z=0) if r.name == "COMMAND_ACK"]
    assert ack.result == C.MAV_RESULT_ACCEPTED and ep.vehicle.armed
    # no mission protocol: every list is empty, so a GCS's download ends at once
    for mission_type in (0, 1, 2):
        [count] = [r.message for r in send(ep, gcs, "MISSION_REQUEST_LIST", target_system=2,
                                           target_component=1, mission_type=mission_type)]
        assert (count.get_type(), count.count, count.mission_type) == ("MISSION_COUNT", 0,
                                                                      mission_type)
