"""The offboard-loss failsafe fires after the same MISSION timeout in both simulators (speedup 4).

PX4 SITL in lockstep runs COM_OF_LOSS_T on simulation time; so do both simulators. Every
process reads one clock (``--t0-wall``), so the client stamps its last setpoint in
mission seconds and compares it with the simulator's own mission-time stamps.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil
from uav_helpers import command, connect, send_setpoint, wait_for

from groundstation.mission import load_mission
from groundstation.protocol import mavlink_codec as mc
from groundstation.protocol.clock import MissionClock
from groundstation.protocol.payload import decode, encode
from groundstation.protocol.swarm import Command, Setpoint, VehicleState

pytestmark = [pytest.mark.integration, pytest.mark.timeout(60)]

CASE_STUDY = Path(__file__).resolve().parents[2] / "missions" / "paper_case_study.toml"
UGV1_START = load_mission(CASE_STUDY).team("ugv").positions_enu_m[0]
SPEEDUP = 4.0
TIMEOUT_S = 1.0  # the default --setpoint-timeout, mission seconds
#: How late (mission s) the failsafe may be seen: scheduling, ticks, telemetry periods. A
#: wall-second timeout would fire SPEEDUP * TIMEOUT_S = 4 mission seconds after the setpoint.
LATE_S = 2.0
#: How early (mission s) before the timeout the last OFFBOARD report may be.
EARLY_S = 0.5


def check_failsafe(t_sent: float, t_last_offboard: float, t_first_hold: float) -> None:
    """The vehicle reported OFFBOARD until about the timeout, then HOLD, on mission time."""
    assert t_last_offboard < t_first_hold
    assert t_first_hold > t_sent + TIMEOUT_S - 0.002  # never before the timeout (ms stamps)
    assert t_last_offboard >= t_sent + TIMEOUT_S - EARLY_S  # still offboard until close to it
    assert t_first_hold < t_sent + TIMEOUT_S + LATE_S  # mission seconds, not wall seconds


def test_ugv_failsafe_after_the_mission_timeout(start_sim, zenoh_client):
    t0 = time.time() - 10.0
    clock = MissionClock(SPEEDUP, t0)
    sim = start_sim("ugv", CASE_STUDY, "--speedup", str(SPEEDUP), "--t0-wall", repr(t0))
    client = zenoh_client(sim.locators)
    reports: list[tuple[float, str]] = []
    changed = threading.Condition()

    def on_state(sample) -> None:
        s = decode(VehicleState, sample.payload.to_bytes())
        with changed:
            reports.append((s.t_s, s.mode))
            changed.notify_all()

    def wait(predicate, what: str, timeout_s: float = 15.0) -> None:
        with changed:
            assert changed.wait_for(lambda: predicate(reports), timeout_s), what

    sub = client.declare_subscriber("swarm/ugv/ugv1/state", on_state)
    target = tuple(float(c) for c in np.add(UGV1_START, (1.0, 0.5, 0.0)))
    last_sent = [0.0]
    stop = threading.Event()

    def stream() -> None:
        while not stop.is_set():
            last_sent[0] = clock.now_s()
            client.put("swarm/ugv/ugv1/setpoint", encode(Setpoint(target, 0.0)))
            stop.wait(0.02)

    streamer = threading.Thread(target=stream, daemon=True)
    try:
        wait(lambda r: r, "ugv1 state")
        client.put("swarm/ugv/ugv1/cmd", encode(Command("arm", 0.0)))
        streamer.start()
        deadline = time.monotonic() + 30
        while reports[-1][1] != "offboard":  # refused until a setpoint landed: ask again
            assert time.monotonic() < deadline, reports[-1]
            client.put("swarm/ugv/ugv1/cmd", encode(Command("offboard", 0.0)))
            seen = len(reports)
            wait(lambda r, seen=seen: len(r) > seen, "a fresh state")
    finally:
        stop.set()
        if streamer.is_alive():
            streamer.join()
    t_sent = last_sent[0]
    n = len(reports)
    wait(lambda r: any(mode == "hold" for _, mode in r[n:]), "the failsafe HOLD")
    sub.undeclare()
    i = next(k for k in range(n, len(reports)) if reports[k][1] == "hold")
    t_last_offboard = max(t for t, mode in reports[:i] if mode == "offboard")
    check_failsafe(t_sent, t_last_offboard, reports[i][0])
    assert sim.terminate() == 0


def test_uav_failsafe_after_the_mission_timeout(uav_sim):
    t0 = time.time() - 10.0
    clock = MissionClock(SPEEDUP, t0)
    sim = uav_sim("--speedup", str(SPEEDUP), "--t0-wall", repr(t0))
    conn = connect(sim.base)  # uav1
    try:
        wait_for(conn, "HEARTBEAT", 5)
        lpn = mavutil.mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED
        set_interval = mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
        assert command(conn, 1, set_interval, lpn, 20_000) == 0  # 50 Hz: fine mission stamps
        assert command(conn, 1, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
        for _ in range(3):
            send_setpoint(conn, 1, 1.0, 0.0, -3.0)
            time.sleep(0.02)
        assert command(conn, 1, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, 6) == 0
        deadline = time.monotonic() + 10
        while True:  # keep streaming until a heartbeat says OFFBOARD
            t_sent = clock.now_s()
            send_setpoint(conn, 1, 1.0, 0.0, -3.0)
            hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.02)
            if hb is not None and hb.custom_mode == mc.px4_custom_mode("OFFBOARD"):
                break
            assert time.monotonic() < deadline, "uav1 never reported OFFBOARD"
        # setpoints stop: read the position stream (mission-time stamps) and the failsafe text
        t_before = t_after = None  # stamps of the last position before the notice, the first after
        noticed = False
        deadline = time.monotonic() + 15
        while t_after is None:
            assert time.monotonic() < deadline, "no failsafe"
            m = conn.recv_match(type=["LOCAL_POSITION_NED", "STATUSTEXT"], blocking=True,
                                timeout=0.2)
            if m is None:
                continue
            if m.get_type() == "STATUSTEXT":
                noticed = noticed or "offboard" in m.text
            elif noticed:
                t_after = m.time_boot_ms / 1000
            else:
                t_before = m.time_boot_ms / 1000
        assert t_before is not None
        hb = wait_for(conn, "HEARTBEAT", 5)
        assert hb.custom_mode == mc.px4_custom_mode("HOLD")
    finally:
        conn.close()
    check_failsafe(t_sent, t_before, t_after)
    assert sim.stop() == 0
    assert "failsafes=1" in sim.stdout().split("uav1 ")[1].splitlines()[0]
