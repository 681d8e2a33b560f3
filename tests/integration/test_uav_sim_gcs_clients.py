"""The UAV simulator as MAVProxy and QGroundControl meet it, as a real
process: FTP is NAKed at once so parameters come over PARAM_REQUEST_LIST without a timeout,
long STATUSTEXTs arrive whole, SYS_STATUS raises no false alarm, AUTOPILOT_VERSION is honest."""

from __future__ import annotations

import logging
import struct
import time

import pytest
from pymavlink import mavutil
from uav_helpers import command, connect, send_setpoint, wait_for

from groundstation.protocol import mavlink_codec as mc

pytestmark = [pytest.mark.integration, pytest.mark.timeout(60)]

FTP_HEADER = "<HBBBBBBI"  # seq, session, opcode, size, req_opcode, burst_complete, pad, offset
OPEN_FILE_RO, LIST_DIRECTORY, NAK, UNKNOWN_COMMAND = 4, 3, 129, 7  # mavlink.io FTP spec
FAILSAFE = "Failsafe: offboard setpoints lost, holding position"


def ftp_send(conn, sysid: int, seq: int, opcode: int, path: bytes) -> None:
    head = struct.pack(FTP_HEADER, seq, 0, opcode, len(path), 0, 0, 0, 0)
    conn.mav.file_transfer_protocol_send(0, sysid, 1, list((head + path).ljust(251, b"\0")))


def ftp_reply(conn) -> tuple:
    m = wait_for(conn, "FILE_TRANSFER_PROTOCOL", 5)
    assert (m.target_system, m.target_component) == (255, 190)
    raw = bytes(m.payload)
    return struct.unpack_from(FTP_HEADER, raw)[:6] + (raw[12],)


def test_ftp_is_nakked_then_the_param_list_is_whole_and_a_set_works(uav_sim):
    sim = uav_sim()
    conn = connect(sim.base + 1)  # uav2
    try:
        wait_for(conn, "HEARTBEAT", 5)
        t_first_ftp = time.monotonic()
        ftp_send(conn, 2, 0, OPEN_FILE_RO, b"@PARAM/param.pck")  # MAVProxy's param fetch
        assert ftp_reply(conn) == (1, 0, NAK, 1, OPEN_FILE_RO, 0, UNKNOWN_COMMAND)
        ftp_send(conn, 2, 1, LIST_DIRECTORY, b"/")  # QGC / MAVSDK
        assert ftp_reply(conn) == (2, 0, NAK, 1, LIST_DIRECTORY, 0, UNKNOWN_COMMAND)

        conn.mav.param_request_list_send(2, 1)
        values, counts = {}, set()
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.2)
            if m is not None:
                values[m.param_index] = m
                counts.add(m.param_count)
                if len(values) == m.param_count:
                    break
        t_last_param = time.monotonic()
        assert len(counts) == 1
        [n] = counts
        assert sorted(values) == list(range(n))  # every index once, 0..n-1
        assert len({m.param_id for m in values.values()}) == n
        print(f"\nFTP request -> NAK -> {n} parameters: "
              f"{(t_last_param - t_first_ftp) * 1000:.0f} ms")

        conn.mav.param_set_send(2, 1, b"MPC_XY_VEL_MAX", 3.5, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
        echo = wait_for(conn, "PARAM_VALUE", 5, lambda m: m.param_id == "MPC_XY_VEL_MAX")
        assert echo.param_value == pytest.approx(3.5)
    finally:
        conn.close()
    assert sim.stop() == 0
    uav2 = sim.stdout().split("uav2 accepted=")[1].splitlines()[0]
    assert "ftp_requests=2 " in uav2


def test_pymavlinks_ftp_client_fails_at_once_as_mavproxy_needs(uav_sim, caplog):
    from pymavlink.mavftp import MAVFTP, FtpError

    sim = uav_sim()
    conn = connect(sim.base)  # uav1
    failed = []
    try:
        wait_for(conn, "HEARTBEAT", 5)
        with caplog.at_level(logging.INFO):
            ftp = MAVFTP(conn, 1, 1)  # sends ResetSessions and waits for its reply
            t0 = time.monotonic()
            ftp.cmd_get(["@PARAM/param.pck"],  # MAVProxy's param fetch, with its callback
                        callback=lambda fh: failed.append((fh, time.monotonic())))
            # returns after the client's own idle detection (seconds); the callback is at once
            ret = ftp.process_ftp_reply("OpenFileRO", timeout=10)
        assert ret.error_code == FtpError.UnknownCommand
        [(fh, t_failed)] = failed
        assert fh is None  # MAVProxy's ftp_callback(None): "the fetch failed", fall back
        print(f"\npymavlink MAVFTP: OpenFileRO failure callback after "
              f"{(t_failed - t0) * 1000:.0f} ms")
    finally:
        conn.close()
    assert sim.stop() == 0


def reassemble(msgs) -> list[str]:
    """STATUSTEXTs per the MAVLink spec: id 0 stands alone; chunks 0.. of one id end with a
    chunk shorter than 50 characters."""
    texts, parts = [], {}
    for m in msgs:
        if m.id == 0:
            texts.append(m.text)
            continue
        chunks = parts.setdefault(m.id, {})
        chunks[m.chunk_seq] = m.text
        if len(m.text) < 50:
            assert sorted(chunks) == list(range(len(chunks))), "a chunk is missing"
            texts.append("".join(chunks[k] for k in sorted(chunks)))
            del parts[m.id]
    return texts


def test_the_failsafe_text_arrives_whole(uav_sim):
    sim = uav_sim("--speedup", "4")
    conn = connect(sim.base + 2)  # uav3
    texts = []
    try:
        wait_for(conn, "HEARTBEAT", 5)
        assert command(conn, 3, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
        for _ in range(5):
            send_setpoint(conn, 3, 0.0, 4.0, -2.5)
            time.sleep(0.05)
        assert command(conn, 3, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, 6) == 0
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:  # stream, then stop: offboard loss
            send_setpoint(conn, 3, 0.0, 4.0, -2.5)
            time.sleep(0.05)
        deadline = time.monotonic() + 10
        while FAILSAFE not in reassemble(texts) and time.monotonic() < deadline:
            m = conn.recv_match(type="STATUSTEXT", blocking=True, timeout=0.2)
            if m is not None:
                texts.append(m)
        wait_for(conn, "HEARTBEAT", 3, lambda m: m.custom_mode == mc.px4_custom_mode("HOLD"))
    finally:
        conn.close()
    assert FAILSAFE in reassemble(texts), [(m.id, m.chunk_seq, m.text) for m in texts]
    assert sim.stop() == 0


def test_sys_status_and_autopilot_version_tell_the_truth(uav_sim):
    sim = uav_sim()
    conn = connect(sim.base)  # uav1
    try:
        ss = wait_for(conn, "SYS_STATUS", 5)
        present, enabled = ss.onboard_control_sensors_present, ss.onboard_control_sensors_enabled
        health = ss.onboard_control_sensors_health
        assert present and present == enabled
        for bit in range(32):  # every sensor present and enabled is healthy
            if present & enabled & (1 << bit):
                assert health & (1 << bit), f"sensor bit {bit} present, enabled, unhealthy"
        fence = mavutil.mavlink.MAV_SYS_STATUS_GEOFENCE
        assert not present & fence and not enabled & fence
        assert health & fence  # MAVProxy 1.8's fence module: a clear bit is "fence breach"

        assert command(conn, 1, mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE,
                       mavutil.mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == 0
        caps = wait_for(conn, "AUTOPILOT_VERSION", 5).capabilities
        assert caps & mavutil.mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        assert not caps & mavutil.mavlink.MAV_PROTOCOL_CAPABILITY_FTP
        assert not caps & (mavutil.mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                           | mavutil.mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT)
        conn.mav.mission_request_list_send(1, 1, 0)  # QGC's first mission download
        assert wait_for(conn, "MISSION_COUNT", 5).count == 0
    finally:
        conn.close()
    assert sim.stop() == 0
