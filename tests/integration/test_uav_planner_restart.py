"""A UAV planner killed and started again flies on: `sim-vehicles uav --signing-state` refuses
streams older than what it accepted, and the new planner's stream, stamped from the wall
clock, is newer. Real processes on loopback; the UAVs are watched through the planner's
forward and, while no planner runs, on the planner's own port."""

from __future__ import annotations

import json
import socket
import time
from pathlib import Path

import pytest
from pymavlink import mavutil
from test_uav_planner import BIN, CASE_STUDY, KEY_1, UAVS, Planner, exit_counters, key_file
from uav_helpers import connect

from groundstation.drill.supervise import free_udp_ports
from groundstation.protocol import mavlink_codec as mc

pytestmark = [pytest.mark.integration, pytest.mark.timeout(180)]

SPEEDUP = 5.0
LEAD_S = 120.0  # mission time 0 far ahead: the planners only engage and hold
OFFBOARD, HOLD = mc.px4_custom_mode("OFFBOARD"), mc.px4_custom_mode("HOLD")


def planner(tmp_path: Path, n: int, key: Path, base: int, t0: float, url: str) -> Planner:
    return Planner([str(BIN / "groundstation"), "plan", str(CASE_STUDY), "--team", "uav",
                    "--updates", "3", "--speedup", str(SPEEDUP), "--t0-wall", repr(t0),
                    "--mavlink-gcs", f"udpin://127.0.0.1:{base}", "--out",
                    str(tmp_path / f"plan{n}"), "--signing-key", str(key),
                    "--mavlink-out", url], tmp_path / f"planner{n}.stderr")


def uav1_mode(conn, mode: int, timeout_s: float) -> None:
    """Wait for a HEARTBEAT of uav1 in PX4 ``mode``; AssertionError after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        m = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
        if m is not None and m.get_srcSystem() == 1 and m.custom_mode == mode:
            return
    raise AssertionError(f"uav1 never reported mode {mode:#x}")


def test_a_restarted_planner_is_accepted_by_a_simulator_keeping_its_signing_state(
        tmp_path: Path, start_sim):
    key = key_file(tmp_path, KEY_1, "uav.key")
    state, report = tmp_path / "signing.json", tmp_path / "report.json"
    fwd_port = free_udp_ports(1)
    gcs = connect(fwd_port)
    url = f"udpout://127.0.0.1:{fwd_port}"
    base = free_udp_ports(len(UAVS))
    t0 = time.time() + LEAD_S
    first = second = None
    try:
        sim = start_sim("uav", CASE_STUDY, "--gcs", f"udpout://127.0.0.1:{base}", "--speedup",
                        str(SPEEDUP), "--t0-wall", repr(t0), "--signing-key", str(key),
                        "--signing-state", str(state), "--report", str(report))
        first = planner(tmp_path, 1, key, base, t0, url)
        uav1_mode(gcs, OFFBOARD, 40)  # engaged by the first planner
        first.kill()
        # no planner: uav1's own frames on the planner's port, until offboard loss holds it
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as port:
            port.bind(("127.0.0.1", base))
            port.settimeout(1.0)
            mav = mavutil.mavlink.MAVLink(None)
            deadline = time.monotonic() + 30
            held = False
            while not held:
                assert time.monotonic() < deadline, "uav1 never fell back to HOLD"
                try:
                    data = port.recv(65535)
                except TimeoutError:
                    continue
                held = any(m.get_type() == "HEARTBEAT" and m.custom_mode == HOLD
                           for m in mav.parse_buffer(data) or [])
        second = planner(tmp_path, 2, key, base, t0, url)
        uav1_mode(gcs, OFFBOARD, 40)  # engaged again: the new planner's stream was accepted
        counters = exit_counters(sim)
    finally:
        for p in (first, second):
            if p is not None:
                p.kill()
        gcs.close()
    refused = {k: json.loads(report.read_text())["security"][k]
               for k in ("replayed", "stale_stream", "bad_signature", "unsigned")}
    assert refused == dict.fromkeys(refused, 0), refused
    assert counters["uav1"]["failsafes"] >= 1, counters
    assert set(json.loads(state.read_text())["signing_timestamps"]) == set(UAVS)
