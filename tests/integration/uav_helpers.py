"""Shared helpers of the UAV simulator tests: a 3-UAV mission, the process fixture, MAVLink helpers."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
from proc_helpers import kill_group
from pymavlink import mavutil

from groundstation.drill.supervise import free_udp_ports as free_port_base

MISSION = """\
name = "three-uavs"
origin = { lat_deg = 47.397742, lon_deg = 8.545594, alt_m = 488.0 }
[links.same_team]
rho1_m = 1.0
rho2_m = 3.0
alpha = 5.0
[links.cross_team]
rho1_m = 1.5
rho2_m = 5.0
alpha = 4.0
[game]
updates = 4
max_step_m = 1.0
slot_s = 2.0
tolerance = 1e-3
[[teams]]
name = "uav"
transport = "mavlink"
period = 2
offset = 0
min_separation_m = 0.6325
altitude_m = [2.0, 4.0]
positions = [[0.0, 0.0, 3.0], [2.0, 0.5, 3.0], [4.0, 0.0, 2.5]]
[[teams]]
name = "ugv"
transport = "zenoh"
period = 2
offset = 1
min_separation_m = 0.6325
altitude_m = [0.0, 0.0]
positions = [[1.0, 3.0, 0.0]]
"""
START = [(0.0, 0.0, 3.0), (2.0, 0.5, 3.0), (4.0, 0.0, 2.5)]  # ENU
KEY = bytes(range(100, 132))


def sim_command() -> list[str]:
    from proc_helpers import console_script

    return [console_script("sim-vehicles")]




class UavProcess:
    def __init__(self, proc: subprocess.Popen, out: Path, err: Path, base: int) -> None:
        self.proc, self.out_path, self.err_path, self.base = proc, out, err, base

    def stdout(self) -> str:
        return self.out_path.read_text(errors="replace")

    def stderr(self) -> str:
        return self.err_path.read_text(errors="replace")

    def stop(self) -> int:
        self.proc.send_signal(signal.SIGTERM)
        return self.proc.wait(10)


@pytest.fixture
def uav_sim(tmp_path):
    """Factory: start ``sim-vehicles uav`` (3 UAVs) with flags; killed with its group after."""
    procs: list[subprocess.Popen] = []
    mission = tmp_path / "three_uavs.toml"
    mission.write_text(MISSION)

    def start(*flags: str, signing: bool = False, base: int | None = None) -> UavProcess:
        """``base``: the GCS port of uav1 (default: a free one); uav k sends to base + k - 1."""
        base = free_port_base(3) if base is None else base
        key_flags = ["--no-signing"]
        if signing:
            key_file = tmp_path / "uav.key"
            key_file.write_text(KEY.hex() + "\n")
            key_flags = ["--signing-key", str(key_file)]
        n = len(procs)
        out, err = tmp_path / f"uav{n}.out", tmp_path / f"uav{n}.err"
        with open(out, "wb") as fo, open(err, "wb") as fe:
            proc = subprocess.Popen(
                [*sim_command(), "uav", str(mission), "--gcs", f"udpout://127.0.0.1:{base}",
                 *key_flags, *flags], stdout=fo, stderr=fe, start_new_session=True)
        procs.append(proc)
        p = UavProcess(proc, out, err, base)
        deadline = time.monotonic() + 20
        while "sim-vehicles uav: team uav" not in p.stdout():
            if proc.poll() is not None or time.monotonic() > deadline:
                raise AssertionError(f"simulator did not start: {p.stdout()} {p.stderr()}")
            time.sleep(0.05)
        return p

    yield start
    for proc in procs:
        kill_group(proc)


def connect(port: int, key: bytes | None = None) -> mavutil.mavfile:
    os.environ["MAVLINK20"] = "1"  # pymavlink's switch to MAVLink 2 (signing needs it)
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255,
                                      source_component=190, dialect="common")
    if key is not None:
        conn.setup_signing(key, sign_outgoing=True)
    return conn


def wait_for(conn, kind, timeout_s=5.0, cond=lambda m: True):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        m = conn.recv_match(type=kind, blocking=True, timeout=0.2)
        if m is not None and cond(m):
            return m
    raise AssertionError(f"no {kind} within {timeout_s} s")


def command(conn, sysid, cmd, *params, timeout_s=3.0):
    p = list(params) + [0.0] * (7 - len(params))
    conn.mav.command_long_send(sysid, 1, cmd, 0, *p)
    return wait_for(conn, "COMMAND_ACK", timeout_s, lambda m: m.command == cmd).result


def send_setpoint(conn, sysid, north, east, down):
    mask = 0b0000_1101_1111_1000  # position only (ignore velocity, acceleration, yaw rate)
    conn.mav.set_position_target_local_ned_send(0, sysid, 1, mavutil.mavlink.MAV_FRAME_LOCAL_NED,
                                                mask, north, east, down, 0, 0, 0, 0, 0, 0, 0, 0)


# --- MAVSDK 4 (native) ---------------------------------------------------------------------
