"""UAV simulator robustness: signing, fuzzed frames, C2 loss, signals, bad arguments, the physics bus."""

from __future__ import annotations

import math
import os
import random
import socket
import time

import pytest
from pymavlink import mavutil
from uav_helpers import (
    KEY,
    MISSION,
    START,
    command,
    connect,
    free_port_base,
    send_setpoint,
    wait_for,
)

from groundstation.protocol import mavlink_codec as mc
from groundstation.protocol import mavlink_neighbours as nb
from sim_vehicles.uav import sim as uav

pytestmark = [pytest.mark.integration, pytest.mark.timeout(60)]



def test_signing_rejects_unsigned_and_accepts_signed(uav_sim):
    sim = uav_sim("--speedup", "5", signing=True)
    gcs = connect(sim.base + 1, KEY)  # uav2, signed client
    try:
        hb = wait_for(gcs, "HEARTBEAT", 5)
        assert hb._signed  # telemetry is signed and verifies with the team key
        assert gcs.mav.signing.goodsig_count > 0 and gcs.mav.signing.badsig_count == 0
        sim_addr = next(iter(gcs.clients))  # the simulator's socket
        attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        forger = mc.MavlinkCodec(255, 190)  # unsigned
        wrong = mc.MavlinkCodec(255, 190, key=bytes(32))
        mask = 0b0000_1101_1111_1000
        for codec in (forger, wrong):
            arm = codec.build("COMMAND_LONG", target_system=2, target_component=1,
                              command=400, confirmation=0, param1=1, param2=0, param3=0,
                              param4=0, param5=0, param6=0, param7=0)
            sp = codec.build("SET_POSITION_TARGET_LOCAL_NED", time_boot_ms=0, target_system=2,
                             target_component=1, coordinate_frame=1, type_mask=mask, x=5.0,
                             y=5.0, z=-3.0, vx=0, vy=0, vz=0, afx=0, afy=0, afz=0, yaw=0,
                             yaw_rate=0)
            mode = codec.build("COMMAND_LONG", target_system=2, target_component=1, command=176,
                               confirmation=0, param1=1, param2=6, param3=0, param4=0,
                               param5=0, param6=0, param7=0)
            for frame in (arm, sp, sp, mode, sp):
                attacker.sendto(codec.encode(frame, time.time()), sim_addr)
                time.sleep(0.02)
        attacker.close()
        from sim_vehicles.uav.params import from_wire

        def rejected() -> int:
            gcs.mav.param_request_read_send(2, 1, b"SIM_SIG_REJECT", -1)
            rej = wait_for(gcs, "PARAM_VALUE", 3, lambda m: m.param_id == "SIM_SIG_REJECT")
            assert mc.C.MAV_PARAM_TYPE_INT32 == rej.param_type
            return from_wire(rej.param_value, rej.param_type)

        # every forged frame was read (and refused) before the vehicle's state is looked at
        deadline = time.monotonic() + 30
        while (n := rejected()) < 10:
            assert time.monotonic() < deadline, n
            time.sleep(0.05)
        assert n == 10
        hb = wait_for(gcs, "HEARTBEAT", 3)
        assert not hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        assert hb.custom_mode == mc.px4_custom_mode("HOLD")
        lp = wait_for(gcs, "LOCAL_POSITION_NED", 3)
        assert (lp.x, lp.y) == pytest.approx((0.5, 2.0), abs=0.1)  # did not move
        # the team's signed commands are obeyed
        assert command(gcs, 2, 400, 1) == 0
        for _ in range(5):
            send_setpoint(gcs, 2, 2.0, 2.0, -3.0)
            time.sleep(0.05)
        assert command(gcs, 2, 176, 1, 6) == 0
        deadline = time.monotonic() + 8
        while time.monotonic() < deadline:
            send_setpoint(gcs, 2, 2.0, 2.0, -3.0)
            lp = wait_for(gcs, "LOCAL_POSITION_NED", 2)
            if abs(lp.x - 2.0) < 0.1 and abs(lp.y - 2.0) < 0.1:
                break
        assert (lp.x, lp.y, lp.z) == pytest.approx((2.0, 2.0, -3.0), abs=0.1)
    finally:
        gcs.close()
    assert sim.stop() == 0
    line = sim.stdout().split("uav2 ")[1].splitlines()[0]
    assert "rejected_unsigned=5" in line and "rejected_bad_signature=5" in line


def test_fuzzed_frames_are_dropped_and_it_keeps_answering(uav_sim):
    sim = uav_sim()
    conn = connect(sim.base)
    try:
        wait_for(conn, "HEARTBEAT", 5)
        target = next(iter(conn.clients))
        rng = random.Random(7)
        codec = mc.MavlinkCodec(255, 190)
        valid = [codec.encode(codec.build(
            "COMMAND_LONG", target_system=1, target_component=1, command=rng.choice(
                [400, 176, 511, 512, 22, 21]), confirmation=0,
            param1=rng.uniform(-1e9, 1e9), param2=rng.choice([float("nan"), 1e38, -1, 6]),
            param3=rng.uniform(-5, 5), param4=0, param5=0, param6=0,
            param7=rng.choice([float("inf"), 0.0, 5.0]))) for _ in range(50)]
        fuzz = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for _ in range(1500):
            f = bytearray(rng.choice(valid))
            kind = rng.randrange(4)
            if kind == 0:
                f = f[:rng.randrange(len(f))]
            elif kind == 1:
                f[rng.randrange(len(f))] = rng.randrange(256)
            elif kind == 2:
                f = bytearray(rng.randbytes(rng.randrange(1, 300)))
            else:
                f = bytearray(b"\xfd") + f[1:]  # valid frame, possibly odd values
            fuzz.sendto(bytes(f), target)
        fuzz.close()
        # the simulator reads its socket in order: once the AUTOPILOT_VERSION asked for after
        # the fuzz is here (no fuzzed frame asks for it), every fuzzed frame has been read.
        # 1,500 datagrams at once can fill its receive buffer, and a datagram that finds it
        # full is lost (UDP): the request is sent again each second until the answer comes
        deadline = time.monotonic() + 30
        while True:
            conn.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                       mavutil.mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                       0, 0, 0, 0, 0, 0)
            try:
                wait_for(conn, "AUTOPILOT_VERSION", 1.0)
                break
            except AssertionError:
                assert time.monotonic() < deadline, "no AUTOPILOT_VERSION within 30 s of the fuzz"
        while conn.recv_match(blocking=False) is not None:  # acks the fuzz provoked
            pass
        assert command(conn, 1, mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE,
                       mavutil.mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, timeout_s=5) == 0
        conn.mav.param_request_read_send(1, 1, b"SIM_RX_BAD", -1)
        bad = wait_for(conn, "PARAM_VALUE", 3, lambda m: m.param_id == "SIM_RX_BAD")
        from sim_vehicles.uav.params import from_wire
        assert from_wire(bad.param_value, bad.param_type) > 100
        wait_for(conn, "HEARTBEAT", 3)
    finally:
        conn.close()
    assert sim.proc.poll() is None
    assert sim.stop() == 0


def _counters(stdout: str, vehicle: str) -> dict[str, int]:
    """The simulator's exit counters of ``vehicle`` (``name=value`` words of its line)."""
    [line] = [ln for ln in stdout.splitlines() if ln.startswith(f"sim-vehicles uav: {vehicle} ")]
    return {k: int(v) for k, v in (w.split("=", 1) for w in line.split()[3:] if "=" in w)
            if v.isdigit()}


def test_c2_loss_drops_frames_both_ways(uav_sim):
    p, n_commands = 0.5, 300
    base = free_port_base(3)
    os.environ["MAVLINK20"] = "1"
    mavutil.set_dialect("common")
    mav = mavutil.mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", base))  # uav1's GCS, bound before the simulator sends anything
    received = {"frames": 0, "acks": 0}
    sim_addr = None

    def drain(timeout_s: float) -> None:
        nonlocal sim_addr
        gcs.settimeout(timeout_s)
        try:
            while True:
                data, sim_addr = gcs.recvfrom(65536)
                for m in mav.parse_buffer(data) or []:
                    assert m.get_srcSystem() == 1
                    received["frames"] += 1
                    received["acks"] += m.get_type() == "COMMAND_ACK"
                gcs.settimeout(0.0)
        except (BlockingIOError, TimeoutError):
            pass

    try:
        sim = uav_sim("--c2-loss", str(p), "--seed", "3", base=base)
        drain(5.0)
        assert sim_addr is not None, "no telemetry from uav1"
        for _ in range(n_commands):
            gcs.sendto(mav.command_long_encode(1, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0).pack(mav),
                       sim_addr)
            drain(0.01)
        assert sim.stop() == 0
        drain(0.5)  # what was in flight when it stopped
    finally:
        gcs.close()
    c = _counters(sim.stdout(), "uav1")
    # exact: every datagram sent arrived (loopback) and was either lost or handled
    assert c["datagrams_in"] == n_commands
    assert c["commands"] == c["unsupported"] == n_commands - c["lost_in"]
    # exact: the GCS got every frame the simulator's radio let through, no other
    assert c["send_errors"] == 0
    assert received["frames"] == c["frames_out"] - c["lost_out"]
    assert 0 < received["acks"] <= c["commands"]
    # the losses follow the seeded Bernoulli(p) law: within 5 standard deviations
    for lost, n in ((c["lost_in"], n_commands), (c["lost_out"], c["frames_out"])):
        assert n > 100
        assert abs(lost - p * n) <= 5 * math.sqrt(n * p * (1 - p)), (lost, n)
    assert "sim-vehicles uav: c2 loss 0.5: lost " in sim.stdout()


def test_sigterm_exits_zero_and_reports(uav_sim):
    sim = uav_sim()
    conn = connect(sim.base)
    try:
        wait_for(conn, "HEARTBEAT", 10)  # it is up and flying its vehicles
    finally:
        conn.close()
    assert sim.stop() == 0
    out = sim.stdout()
    for k in (1, 2, 3):
        assert f"uav{k} accepted=" in out
    assert "Traceback" not in sim.stderr()


# --- argument errors (in-process: main() returns 2 with one line) -------------------------

def test_bad_arguments_exit_2(tmp_path, capsys):
    mission = tmp_path / "m.toml"
    mission.write_text(MISSION)
    bad_key = tmp_path / "bad.key"
    bad_key.write_text("nothex")
    cases = [
        ([str(tmp_path / "missing.toml"), "--no-signing"], "cannot read"),
        ([str(mission), "--signing-key", str(bad_key)], "64 hex"),
        ([str(mission), "--no-signing", "--team", "ugv"], "not mavlink"),
        ([str(mission), "--no-signing", "--gcs", "tcp://x:1"], "udpin://"),
        ([str(mission), "--no-signing", "--gcs", "udpout://127.0.0.1:1,udpout://127.0.0.1:2"],
         "2 addresses for 3 vehicles"),
        ([str(mission), "--no-signing", "--speedup", "0"], "--speedup"),
        ([str(mission), "--no-signing", "--c2-loss", "1.5"], "--c2-loss"),
        ([str(mission), "--no-signing", "--setpoint-timeout", "0"], "--setpoint-timeout"),
        ([str(mission), "--no-signing", "--seed", "-1"], "--seed"),
        ([str(mission), "--no-signing", "--speedup", "fast"], "--speedup"),
    ]
    for argv, message in cases:
        assert uav.main(argv) == 2, argv
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, err
    assert uav.main([str(mission)]) == 2  # signing must be chosen explicitly
    err = capsys.readouterr().err
    assert "--signing-key" in err and err.count("\n") == 1, err


def test_vehicle_addresses_port_scheme():
    addrs = uav.vehicle_addresses("udpout://127.0.0.1:14540", 3)
    assert [str(a) for a in addrs] == ["udpout://127.0.0.1:14540", "udpout://127.0.0.1:14541",
                                       "udpout://127.0.0.1:14542"]
    addrs = uav.vehicle_addresses("udpin://0.0.0.0:14550,udpout://127.0.0.1:9", 2)
    assert [a.mode for a in addrs] == ["udpin", "udpout"]


# --- physics bus (Zenoh sim/**) ------------------------------------------------------------

def test_physics_bus_truth_spoofing_jamming_and_remote_beacons(uav_sim):
    from groundstation.protocol import payload as zc
    from groundstation.protocol import sim as zsim
    from groundstation.transport.zenoh_link import open_session, subscribe

    sim = uav_sim()
    locators = [ln.split()[3:] for ln in sim.stdout().splitlines()
                if ln.startswith("zenoh listening on ")][0]
    session = open_session(connect=locators)
    truths: list = []
    sub = subscribe(session, "sim/truth/uav1",
                    lambda _k, payload: truths.append(zc.decode(zsim.Truth, payload)))
    conn1, conn3 = connect(sim.base), connect(sim.base + 2)
    try:
        asm = nb.NeighbourAssembler(("uav1", "uav2", "uav3", "ugv1"))

        def table(conn, sysid, cond, timeout_s=4.0):
            deadline = time.monotonic() + timeout_s
            while time.monotonic() < deadline:
                m = conn.recv_match(type="NAMED_VALUE_FLOAT", blocking=True, timeout=0.2)
                if m is not None and (t := asm.feed(sysid, m)) is not None and cond(t):
                    return t
            raise AssertionError("no such neighbour table")

        table(conn3, 3, lambda t: "uav2" in t)
        # a spoofer stronger than the sky captures uav1's receiver: telemetry follows the lie
        spoof = zsim.GnssSpoof("uav1", "spoofer", -100.0, (10.0, 20.0, 3.0))
        for _ in range(3):
            session.put("sim/gnss/uav1", zc.encode(spoof))
            time.sleep(0.1)
        lp = wait_for(conn1, "LOCAL_POSITION_NED", 4, lambda m: abs(m.x - 20.0) < 0.2)
        assert (lp.x, lp.y, lp.z) == pytest.approx((20.0, 10.0, -3.0), abs=0.2)
        deadline = time.monotonic() + 3
        while not truths and time.monotonic() < deadline:
            time.sleep(0.05)
        assert truths and truths[-1].position_enu_m == pytest.approx(START[0], abs=1e-6)
        # a remote beacon (e.g. a UGV from the ugv simulator) 1 m from uav1 is heard
        for _ in range(3):
            session.put("sim/beacon/ugv1",
                        zc.encode(zsim.Beacon("ugv1", "ugv", 0.0, (0.0, 0.0, 2.0))))
            time.sleep(0.1)
        # at full strength (1 m < rho1), measured with the default radio.quality_noise of
        # 0.02 and clipped at 1: within 5 sigma below 1
        table(conn1, 1, lambda t: "ugv1" in t and 1.0 - 5 * 0.02 <= t["ugv1"] <= 1.0)
        # flooding uav2 (DoS) empties uav3's table
        session.put("sim/jam/jammer", zc.encode(zsim.Jam(nodes=("uav2",))))
        table(conn3, 3, lambda t: t == {})
    finally:
        conn1.close()
        conn3.close()
        sub.undeclare()
        session.close()
    assert sim.stop() == 0
