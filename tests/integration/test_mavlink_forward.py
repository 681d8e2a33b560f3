"""`groundstation plan --team uav --mavlink-out` against `sim-vehicles uav`, both real processes
on loopback, with a pymavlink ground station on the forward: it sees the whole team, its
unsigned command is refused by the planner, its commands signed with the team key reach
the vehicles and their answers come back through the forward; the team's own frames sent
back (reflected) are refused however they are signed, and every counter is in the
planner's security file."""

from __future__ import annotations

import json
import signal
import time
from pathlib import Path

import pytest
from pymavlink import mavutil
from test_uav_planner import BIN, CASE_STUDY, KEY_1, UAVS, Planner, exit_counters, key_file
from uav_helpers import connect

from groundstation.drill.supervise import free_udp_ports

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]

SPEEDUP = 5.0
#: Mission time 0 this far ahead: the planner streams hold setpoints and engages the UAVs
#: from its start, the test talks to them meanwhile and then stops the planner itself.
LEAD_S = 90.0
SYSTEMS = set(range(1, len(UAVS) + 1))
ARMED = mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED


def heartbeats(conn, until, timeout_s: float) -> dict[int, object]:
    """Latest HEARTBEAT per system id until ``until(latest)`` holds; AssertionError if not."""
    latest: dict[int, object] = {}
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        m = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
        if m is not None:
            latest[m.get_srcSystem()] = m
            if until(latest):
                return latest
    raise AssertionError(f"heartbeats seen: { {k: v.base_mode for k, v in latest.items()} }")


def acks(conn, command: int, systems: set[int], timeout_s: float) -> dict[int, int]:
    """COMMAND_ACK results of ``command`` from each of ``systems`` (those seen in time)."""
    got: dict[int, int] = {}
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and set(got) != systems:
        m = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.2)
        if m is not None and m.command == command and m.get_srcSystem() in systems:
            got[m.get_srcSystem()] = m.result
    return got


def forward_counters(output: str, url: str) -> dict[str, int]:
    lines = [ln for ln in output.splitlines() if ln.startswith(f"uav planner: forward {url}: ")]
    assert len(lines) == 1, output
    return {k: int(v) for k, v in (w.split("=") for w in lines[0].split(": ")[-1].split())}


def test_a_forward_watches_the_team_and_only_signed_commands_reach_it(tmp_path: Path, start_sim):
    key = key_file(tmp_path, KEY_1, "uav.key")
    fwd_port = free_udp_ports(1)
    gcs = connect(fwd_port)  # stock pymavlink, unsigned for now
    url = f"udpout://127.0.0.1:{fwd_port}"
    base = free_udp_ports(len(UAVS))
    t0 = time.time() + LEAD_S
    out = tmp_path / "plan"
    planner = Planner([str(BIN / "groundstation"), "plan", str(CASE_STUDY), "--team", "uav",
                       "--updates", "3", "--speedup", str(SPEEDUP), "--t0-wall", repr(t0),
                       "--mavlink-gcs", f"udpin://127.0.0.1:{base}", "--out", str(out),
                       "--signing-key", str(key), "--mavlink-out", url],
                      tmp_path / "planner.stderr")
    try:
        sim = start_sim("uav", CASE_STUDY, "--gcs", f"udpout://127.0.0.1:{base}", "--speedup",
                        str(SPEEDUP), "--t0-wall", repr(t0), "--signing-key", str(key))
        planner.wait_for("uav planner: 6 vehicles", 40)
        # the whole team, one system id per vehicle, armed by the planner
        heartbeats(gcs, lambda hb: set(hb) == SYSTEMS
                   and all(h.base_mode & ARMED for h in hb.values()), 30)

        gcs.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                  0, 0, 0, 0, 0, 0, 0)  # unsigned disarm of uav1
        later = time.monotonic() + 1.5
        hb = heartbeats(gcs, lambda _: time.monotonic() > later, 10)
        assert hb[1].base_mode & ARMED, "uav1 was disarmed by an unsigned command"

        gcs.setup_signing(KEY_1, sign_outgoing=True)
        request = mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE  # the planner never sends it
        version = float(mavutil.mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        gcs.mav.command_long_send(2, 1, request, 0, version, 0, 0, 0, 0, 0, 0)
        assert acks(gcs, request, {2}, 5) == {2: mavutil.mavlink.MAV_RESULT_ACCEPTED}
        reply = gcs.recv_match(type="AUTOPILOT_VERSION", blocking=True, timeout=5)
        assert reply is not None and reply.get_srcSystem() == 2
        gcs.mav.command_long_send(0, 1, request, 0, version, 0, 0, 0, 0, 0, 0)  # every UAV
        assert acks(gcs, request, SYSTEMS, 5) == dict.fromkeys(
            SYSTEMS, mavutil.mavlink.MAV_RESULT_ACCEPTED)

        # the team's own traffic sent back: uav1's signed heartbeat echoed as it came, and
        # a disarm signed with the team key under uav3's system id
        echo = heartbeats(gcs, lambda hb: 1 in hb, 10)[1].get_msgbuf()
        gcs.write(bytes(echo))
        impostor = mavutil.mavlink.MAVLink(None, srcSystem=3, srcComponent=1)
        impostor.signing.secret_key, impostor.signing.sign_outgoing = KEY_1, True
        impostor.signing.link_id = 3
        impostor.signing.timestamp = int((time.time() - 1420070400) * 100_000)
        disarm = mavutil.mavlink.MAVLink_command_long_message(
            3, 1, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196, 0, 0, 0, 0, 0)
        gcs.write(bytes(disarm.pack(impostor)))

        planner.proc.send_signal(signal.SIGTERM)
        assert planner.wait(30) == 130, planner.output()
        c = forward_counters(planner.output(), url)
        assert c["refused_unsigned"] >= 1 and c["relayed_back"] >= 1 + len(UAVS), c
        assert c["relayed_out"] > 0 and c["refused_bad_signature"] == 0, c
        assert c["refused_reflected"] == 2, c
        doc = json.loads((out / "security_uav.json").read_text())
        assert doc["team"] == "uav" and doc["security"]["signing"] is True
        assert doc["security"]["forwards"] == [{"url": url} | c]
        assert sorted(doc["security"]["vehicles"]) == sorted(UAVS)
        assert all(v["accepted"] > 0 and v["bad_signature"] == v["unsigned"] == 0
                   for v in doc["security"]["vehicles"].values()), doc
        sim_counters = exit_counters(sim)
        # the unsigned disarm never reached uav1 (the planner's own frames are all signed),
        # nor did the reflected frames reach any vehicle
        assert sim_counters["uav1"]["rejected_unsigned"] == 0, sim_counters
        assert all(v["foreign_sysid"] == 0 for v in sim_counters.values()), sim_counters
    finally:
        planner.kill()
        gcs.close()
    # the relayed-back requests are in the tlog, as the planner's own commands are
    log = mavutil.mavlink_connection(str(out / "uav2.tlog"), dialect="common")
    relayed = 0
    while (m := log.recv_match(type="COMMAND_LONG")) is not None:
        relayed += m.command == request
    assert relayed == 2
