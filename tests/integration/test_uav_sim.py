"""The UAV simulator as a real process, driven by stock clients (MAVSDK 4 native, pymavlink)."""

from __future__ import annotations

import asyncio
import math
import os
import random
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from groundstation.model.links import LinkParams, weight
from groundstation.transport import mavlink_codec as mc
from sim_vehicles import uav

pytestmark = [pytest.mark.integration, pytest.mark.timeout(60)]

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
    script = Path(sys.executable).with_name("sim-vehicles")
    return [str(script)] if script.exists() else [sys.executable, "-m", "sim_vehicles.cli"]


def free_port_base(count: int) -> int:
    """A base port with ``count`` consecutive free UDP ports (probed by binding them)."""
    for _ in range(200):
        base = random.randint(20000, 60000)
        socks = []
        try:
            for k in range(count):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", base + k))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free UDP port range")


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

    def start(*flags: str, signing: bool = False) -> UavProcess:
        base = free_port_base(3)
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
        if proc.poll() is None:
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        proc.wait(10)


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

async def _mavsdk_flight(base: int) -> dict:
    from mavsdk import ComponentType
    from mavsdk.asyncio import Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import OffboardAsync, PositionNedYaw
    from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync

    async def first(gen, cond=lambda x: True):
        async for x in gen:
            if cond(x):
                return x

    def finite(pv):
        return all(math.isfinite(c) for c in (pv.position.north_m, pv.position.down_m))

    out: dict = {}
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as sdk:
        for k in range(3):
            await sdk.add_any_connection(f"udpin://127.0.0.1:{base + k}")
        deadline = time.monotonic() + 10
        while await sdk.system_count() < 3 and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
        systems = {await s.get_system_id(): s for s in await sdk.get_systems()}
        out["ids"] = sorted(systems)
        s2 = systems[2]
        tel, act, off = TelemetryAsync(s2), ActionAsync(s2), OffboardAsync(s2)
        start = await asyncio.wait_for(first(tel.subscribe_position_velocity_ned(), finite), 5)
        out["start_ned"] = (start.position.north_m, start.position.east_m, start.position.down_m)
        out["health_all_ok"] = await asyncio.wait_for(first(tel.subscribe_health_all_ok(),
                                                            lambda ok: ok), 5)
        await act.arm()
        target = (4.0, 3.5, -3.5)  # ENU (3.5, 4.0, 3.5)
        await off.set_position_ned(PositionNedYaw(*target, 0.0))
        await off.start()
        t0 = time.monotonic()
        out["arrived_s"] = None
        async for pv in tel.subscribe_position_velocity_ned():
            p = pv.position
            if max(abs(p.north_m - target[0]), abs(p.east_m - target[1]),
                   abs(p.down_m - target[2])) < 0.1:
                out["arrived_s"] = time.monotonic() - t0
                break
            if time.monotonic() - t0 > 15:
                break
        out["mode"] = None
        for _ in range(40):  # HEARTBEAT is 1 Hz: wait for one after the switch
            out["mode"] = await tel.flight_mode()
            if out["mode"] == FlightMode.OFFBOARD:
                break
            await asyncio.sleep(0.1)
        out["armed"] = await tel.armed()
        out["uav1"] = await asyncio.wait_for(first(
            TelemetryAsync(systems[1]).subscribe_position(),
            lambda p: math.isfinite(p.relative_altitude_m)), 5)
        await off.stop()
    return out


def test_mavsdk_flies_one_of_three_uavs(uav_sim):
    sim = uav_sim("--speedup", "5")
    out = asyncio.run(asyncio.wait_for(_mavsdk_flight(sim.base), 40))
    assert out["ids"] == [1, 2, 3]
    assert out["health_all_ok"]  # SYS_STATUS sensors, home and positions satisfy MAVSDK
    n, e, d = out["start_ned"]
    assert (n, e, d) == pytest.approx((0.5, 2.0, -3.0), abs=0.1)  # uav2's ENU (2, 0.5, 3)
    assert out["arrived_s"] is not None and out["arrived_s"] < 10
    assert out["mode"].name == "OFFBOARD" and out["armed"]
    assert out["uav1"].relative_altitude_m == pytest.approx(3.0, abs=0.1)  # untouched
    assert sim.stop() == 0


# --- pymavlink ---------------------------------------------------------------------------

def test_pymavlink_sees_streams_params_and_acks(uav_sim):
    sim = uav_sim()
    conn = connect(sim.base + 2)  # uav3
    try:
        hb = wait_for(conn, "HEARTBEAT", 5)
        assert hb.get_srcSystem() == 3 and hb.get_srcComponent() == 1
        assert hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4
        assert hb.type == mavutil.mavlink.MAV_TYPE_QUADROTOR
        assert hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        assert not hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        assert hb.custom_mode == mc.px4_custom_mode("HOLD")
        seen: dict[str, object] = {}
        tables = []
        asm = mc.NeighbourAssembler(("uav1", "uav2", "uav3", "ugv1"))
        deadline = time.monotonic() + 3
        while time.monotonic() < deadline:
            m = conn.recv_match(blocking=True, timeout=0.2)
            if m is not None:
                seen.setdefault(m.get_type(), m)
                if m.get_type() == "NAMED_VALUE_FLOAT" and (t := asm.feed(3, m)) is not None:
                    tables.append(t)
        # the radio (physics bus) hears uav2 2.12 m away; uav1 (4.03 m) is beyond rho2 = 3 m
        expected = float(weight(math.dist(START[1], START[2]), LinkParams(1.0, 3.0, 5.0)))
        assert tables and tables[-1] == {"uav2": pytest.approx(expected, rel=1e-5)}
        for kind in ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "GPS_RAW_INT", "ATTITUDE",
                     "SYS_STATUS", "EXTENDED_SYS_STATE", "HOME_POSITION", "NAMED_VALUE_FLOAT"):
            assert kind in seen, kind
        lp = seen["LOCAL_POSITION_NED"]
        assert (lp.x, lp.y, lp.z) == pytest.approx((0.0, 4.0, -2.5), abs=0.1)
        gp = seen["GLOBAL_POSITION_INT"]
        assert gp.relative_alt == pytest.approx(2500, abs=100)
        assert gp.alt == pytest.approx(490500, abs=100)
        ss = seen["SYS_STATUS"]
        for bit in ("GPS", "3D_GYRO", "3D_ACCEL", "3D_MAG"):
            flag = getattr(mavutil.mavlink, f"MAV_SYS_STATUS_SENSOR_{bit}")
            assert ss.onboard_control_sensors_health & flag
        assert ss.onboard_control_sensors_health & mavutil.mavlink.MAV_SYS_STATUS_PREARM_CHECK
        assert seen["EXTENDED_SYS_STATE"].landed_state == mavutil.mavlink.MAV_LANDED_STATE_IN_AIR
        assert seen["GPS_RAW_INT"].fix_type >= 3

        # parameters
        conn.mav.param_request_list_send(3, 1)
        values = {}
        deadline = time.monotonic() + 3
        while time.monotonic() < deadline:
            m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.2)
            if m is not None:
                values[m.param_id] = m
                if len(values) == m.param_count:
                    break
        assert {"MPC_XY_VEL_MAX", "COM_OF_LOSS_T", "MAV_SIGN_CFG"} <= set(values)
        assert values["MPC_XY_VEL_MAX"].param_value == pytest.approx(2.0)
        conn.mav.param_set_send(3, 1, b"MPC_XY_VEL_MAX", 3.5, 9)
        echo = wait_for(conn, "PARAM_VALUE", 3, lambda m: m.param_id == "MPC_XY_VEL_MAX")
        assert echo.param_value == pytest.approx(3.5)

        # commands
        assert command(conn, 3, 31999) == mavutil.mavlink.MAV_RESULT_UNSUPPORTED
        assert command(conn, 3, mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE,
                       mavutil.mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == 0
        av = wait_for(conn, "AUTOPILOT_VERSION", 3)
        assert av.capabilities & mavutil.mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        assert command(conn, 3, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                       mavutil.mavlink.MAVLINK_MSG_ID_ATTITUDE, -1) == 0
        time.sleep(0.3)
        conn.recv_match(type="ATTITUDE", blocking=False)  # drain what was in flight
        while conn.recv_match(blocking=False) is not None:
            pass
        with pytest.raises(AssertionError):
            wait_for(conn, "ATTITUDE", 1.0)
    finally:
        conn.close()
    assert sim.stop() == 0
    assert "uav3 accepted=" in sim.stdout() and "unsupported_ids={31999: 1}" in sim.stdout()


def test_offboard_loss_holds_position(uav_sim):
    sim = uav_sim("--speedup", "4")
    conn = connect(sim.base)  # uav1
    try:
        wait_for(conn, "HEARTBEAT", 5)
        assert command(conn, 1, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
        assert command(conn, 1, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, 6) == 2  # no setpoints
        for _ in range(5):
            send_setpoint(conn, 1, 1.0, 0.0, -3.0)
            time.sleep(0.05)
        assert command(conn, 1, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, 6) == 0
        modes = set()
        deadline = time.monotonic() + 3
        while mc.px4_custom_mode("OFFBOARD") not in modes and time.monotonic() < deadline:
            send_setpoint(conn, 1, 1.0, 0.0, -3.0)  # keep streaming while waiting for 1 Hz HB
            m = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.05)
            if m is not None:
                modes.add(m.custom_mode)
        assert mc.px4_custom_mode("OFFBOARD") in modes
        text = wait_for(conn, "STATUSTEXT", 4, lambda m: "offboard" in m.text)  # stopped at 1 s
        assert "holding" in text.text
        wait_for(conn, "HEARTBEAT", 3, lambda m: m.custom_mode == mc.px4_custom_mode("HOLD"))
    finally:
        conn.close()
    sim.stop()
    assert "failsafes=1" in sim.stdout().split("uav1 ")[1].splitlines()[0]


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
        time.sleep(0.5)
        hb = wait_for(gcs, "HEARTBEAT", 3)
        assert not hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        assert hb.custom_mode == mc.px4_custom_mode("HOLD")
        lp = wait_for(gcs, "LOCAL_POSITION_NED", 3)
        assert (lp.x, lp.y) == pytest.approx((0.5, 2.0), abs=0.1)  # did not move
        gcs.mav.param_request_read_send(2, 1, b"SIM_SIG_REJECT", -1)
        rej = wait_for(gcs, "PARAM_VALUE", 3, lambda m: m.param_id == "SIM_SIG_REJECT")
        assert mc.C.MAV_PARAM_TYPE_INT32 == rej.param_type
        from sim_vehicles.uav_params import from_wire
        assert from_wire(rej.param_value, rej.param_type) == 10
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
        time.sleep(0.5)
        while conn.recv_match(blocking=False) is not None:  # acks the fuzz provoked
            pass
        assert command(conn, 1, mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE,
                       mavutil.mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, timeout_s=5) == 0
        conn.mav.param_request_read_send(1, 1, b"SIM_RX_BAD", -1)
        bad = wait_for(conn, "PARAM_VALUE", 3, lambda m: m.param_id == "SIM_RX_BAD")
        from sim_vehicles.uav_params import from_wire
        assert from_wire(bad.param_value, bad.param_type) > 100
        wait_for(conn, "HEARTBEAT", 3)
    finally:
        conn.close()
    assert sim.proc.poll() is None
    assert sim.stop() == 0


def test_c2_loss_drops_frames_both_ways(uav_sim):
    sim = uav_sim("--c2-loss", "0.5", "--seed", "3")
    conn = connect(sim.base)
    try:
        wait_for(conn, "HEARTBEAT", 5)
        n, t0 = 0, time.monotonic()
        while time.monotonic() - t0 < 2.0:
            if conn.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.1):
                n += 1
        assert 3 <= n <= 17  # 10 Hz for 2 s, half of it lost
        acks = 0
        for _ in range(40):
            conn.mav.command_long_send(1, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0)
            if conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.3):
                acks += 1
        assert 1 <= acks <= 22  # each needs the command in and the ack out: about 1 in 4
    finally:
        conn.close()
    assert sim.stop() == 0
    assert "c2 loss 0.5: lost" in sim.stdout()


def test_sigterm_exits_zero_and_reports(uav_sim):
    sim = uav_sim()
    time.sleep(0.3)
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
    ]
    for argv, message in cases:
        assert uav.main(argv) == 2, argv
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, err
    with pytest.raises(SystemExit) as exc:
        uav.main([str(mission)])  # signing must be chosen explicitly
    assert exc.value.code == 2
    assert "--signing-key" in capsys.readouterr().err


def test_vehicle_addresses_port_scheme():
    addrs = uav.vehicle_addresses("udpout://127.0.0.1:14540", 3)
    assert [str(a) for a in addrs] == ["udpout://127.0.0.1:14540", "udpout://127.0.0.1:14541",
                                       "udpout://127.0.0.1:14542"]
    addrs = uav.vehicle_addresses("udpin://0.0.0.0:14550,udpout://127.0.0.1:9", 2)
    assert [a.mode for a in addrs] == ["udpin", "udpout"]


# --- physics bus (Zenoh sim/**) ------------------------------------------------------------

def test_physics_bus_truth_spoofing_jamming_and_remote_beacons(uav_sim):
    from groundstation.transport import zenoh_codec as zc
    from groundstation.transport.zenoh_link import open_session, subscribe

    sim = uav_sim()
    locators = [ln.split()[3:] for ln in sim.stdout().splitlines()
                if ln.startswith("zenoh listening on ")][0]
    session = open_session(connect=locators)
    truths: list = []
    sub = subscribe(session, "sim/truth/uav1",
                    lambda _k, payload: truths.append(zc.decode(zc.Truth, payload)))
    conn1, conn3 = connect(sim.base), connect(sim.base + 2)
    try:
        asm = mc.NeighbourAssembler(("uav1", "uav2", "uav3", "ugv1"))

        def table(conn, sysid, cond, timeout_s=4.0):
            deadline = time.monotonic() + timeout_s
            while time.monotonic() < deadline:
                m = conn.recv_match(type="NAMED_VALUE_FLOAT", blocking=True, timeout=0.2)
                if m is not None and (t := asm.feed(sysid, m)) is not None and cond(t):
                    return t
            raise AssertionError("no such neighbour table")

        table(conn3, 3, lambda t: "uav2" in t)
        # a spoofer stronger than the sky captures uav1's receiver: telemetry follows the lie
        spoof = zc.GnssSpoof("uav1", "spoofer", -100.0, (10.0, 20.0, 3.0))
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
                        zc.encode(zc.Beacon("ugv1", "ugv", 0.0, (0.0, 0.0, 2.0))))
            time.sleep(0.1)
        table(conn1, 1, lambda t: t.get("ugv1") == pytest.approx(1.0))
        # flooding uav2 (DoS) empties uav3's table
        session.put("sim/jam/jammer", zc.encode(zc.Jam(nodes=("uav2",))))
        table(conn3, 3, lambda t: t == {})
    finally:
        conn1.close()
        conn3.close()
        sub.undeclare()
        session.close()
    assert sim.stop() == 0
