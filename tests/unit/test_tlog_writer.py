"""TlogWriter writes what pymavlink (and so MAVProxy, MAVExplorer, mavlogdump) reads as a .tlog."""

from __future__ import annotations

import struct
import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from groundstation.recording import RecordingError, TlogTap, TlogWriter, split_frames

T0 = 1_797_000_000.25  # a Unix time in 2026


def packets() -> list[bytes]:
    mav = mavlink2.MAVLink(None, srcSystem=3, srcComponent=1)
    hb = mavlink2.MAVLink_heartbeat_message(mavlink2.MAV_TYPE_QUADROTOR,
                                            mavlink2.MAV_AUTOPILOT_PX4, 0, 0, 3, 3)
    gp = mavlink2.MAVLink_global_position_int_message(1234, 473977420, 85455940, 491000,
                                                      3000, 10, -20, 0, 9000)
    signer = mavlink2.MAVLink(None, srcSystem=3, srcComponent=1)
    signer.signing.secret_key = bytes(range(32))
    signer.signing.sign_outgoing = True
    signer.signing.link_id = 2
    signer.signing.timestamp = 1
    att = mavlink2.MAVLink_attitude_message(1234, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)
    return [hb.pack(mav), gp.pack(mav), att.pack(signer)]


def test_records_read_back_with_pymavlink_types_and_timestamps(tmp_path: Path):
    path = tmp_path / "uav.tlog"
    raw = packets()
    assert raw[0][0] == 0xFD  # MAVLink 2
    with TlogWriter(path) as log:
        log.write(raw[0], T0)
        log.write(raw[1], T0 + 0.5)
        log.write(raw[2], T0 + 1.0, link=2)
    assert log.records == 3
    data = path.read_bytes()
    assert data[:8] == struct.pack(">Q", int(T0 * 1e6)) and data[8:8 + len(raw[0])] == raw[0]
    assert len(data) == 3 * 8 + sum(map(len, raw))

    conn = mavutil.mavlink_connection(str(path), dialect="common")
    got = []
    while (m := conn.recv_match()) is not None:
        got.append(m)
    conn.close()
    assert [m.get_type() for m in got] == ["HEARTBEAT", "GLOBAL_POSITION_INT", "ATTITUDE"]
    assert [m._timestamp for m in got] == pytest.approx([T0, T0 + 0.5, T0 + 1.0], abs=4e-6)
    assert got[0].get_srcSystem() == 3 and got[0].autopilot == mavlink2.MAV_AUTOPILOT_PX4
    assert got[1].lat == 473977420 and got[1].relative_alt == 3000
    assert got[2]._link == 2 and got[2].roll == pytest.approx(0.1)
    assert raw[2][2] & mavlink2.MAVLINK_IFLAG_SIGNED  # signed packets are logged whole
    assert [bytes(m.get_msgbuf()) for m in got] == raw


def test_default_time_is_the_injected_unix_clock_and_errors(tmp_path: Path):
    path = tmp_path / "now.tlog"
    log = TlogWriter(path, clock=lambda: T0)
    log.write(packets()[0])
    for bad in (lambda: log.write(b""), lambda: log.write(b"\xfd", -1.0),
                lambda: log.write(b"\xfd", T0, link=4)):
        with pytest.raises(ValueError):
            bad()
    log.close()
    log.close()
    with pytest.raises(RecordingError):
        log.write(packets()[0])
    assert path.read_bytes()[:8] == struct.pack(">Q", int(T0 * 1e6))
    with pytest.raises(RecordingError, match="cannot create"):
        TlogWriter(tmp_path / "no" / "such" / "dir.tlog")


def test_mavlogdump_reads_it(tmp_path: Path):
    tool = Path(sys.executable).parent / "mavlogdump.py"  # pymavlink installs it beside python
    assert tool.is_file(), f"mavlogdump.py missing at {tool}: pymavlink is not installed as it should be"
    path = tmp_path / "dump.tlog"
    with TlogWriter(path) as log:
        for k, p in enumerate(packets()):
            log.write(p, T0 + k)
    out = subprocess.run([sys.executable, str(tool), "--dialect", "common", str(path)],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "HEARTBEAT" in out.stdout and "GLOBAL_POSITION_INT" in out.stdout


def test_a_batched_datagram_becomes_one_record_per_packet(tmp_path: Path):
    raw = packets()
    v1 = mavlink1_heartbeat()
    datagram = raw[2] + raw[1] + v1 + raw[0]
    assert split_frames(datagram) == ([raw[2], raw[1], v1, raw[0]], 0)
    assert split_frames(b"\x01\x02" + raw[0] + raw[1][:-3]) == ([raw[0]], 2 + len(raw[1]) - 3)
    path = tmp_path / "batched.tlog"
    with TlogWriter(path) as log:
        log.write(datagram, T0)
        log.write(b"junk" + raw[1], T0 + 1)
    assert (log.records, log.junk_bytes) == (5, 4)
    conn = mavutil.mavlink_connection(str(path), dialect="common")
    got = []
    while (m := conn.recv_match()) is not None:
        got.append((m.get_type(), m._timestamp))
    conn.close()
    assert [t for t, _ in got] == ["ATTITUDE", "GLOBAL_POSITION_INT", "HEARTBEAT", "HEARTBEAT",
                                   "GLOBAL_POSITION_INT"]
    assert [ts for _, ts in got] == pytest.approx([T0] * 4 + [T0 + 1], abs=4e-6)


def mavlink1_heartbeat() -> bytes:
    from pymavlink.dialects.v10 import common as mavlink1

    mav = mavlink1.MAVLink(None, srcSystem=4, srcComponent=1)
    raw = mavlink1.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3).pack(mav)
    assert raw[0] == 0xFE
    return raw


def test_a_tlog_tap_writes_each_vehicles_datagrams_both_ways_to_its_own_log(tmp_path: Path):
    raw = packets()
    out = tmp_path / "uav"
    tap = TlogTap(out, ("uav1", "uav2"), clock=lambda: T0)
    assert sorted(p.name for p in out.iterdir()) == ["uav1.tlog", "uav2.tlog"]  # at once
    tap("uav1", "rx", raw[0])
    tap("uav1", "tx", raw[1] + raw[2])  # a batched datagram: one record per packet
    tap("uav2", "rx", raw[1])
    with pytest.raises(KeyError):
        tap("uav9", "rx", raw[0])
    tap.close()
    tap.close()
    stamp = struct.pack(">Q", int(T0 * 1e6))
    assert (out / "uav1.tlog").read_bytes() == b"".join(stamp + p for p in raw)
    assert (out / "uav2.tlog").read_bytes() == stamp + raw[1]
    with pytest.raises(RecordingError):
        tap("uav1", "rx", raw[0])
