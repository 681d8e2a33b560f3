"""The UAV simulator as a real process, driven by stock clients (MAVSDK 4 native, pymavlink)."""

from __future__ import annotations

import asyncio
import math
import time

import pytest
from pymavlink import mavutil
from uav_helpers import (
    START,
    command,
    connect,
    send_setpoint,
    wait_for,
)

from groundstation.model.links import LinkParams, weight
from groundstation.protocol import mavlink_codec as mc
from groundstation.protocol import mavlink_neighbours as nb

pytestmark = [pytest.mark.integration, pytest.mark.timeout(60)]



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
        def at_target(pv) -> bool:
            p = pv.position
            return max(abs(p.north_m - target[0]), abs(p.east_m - target[1]),
                       abs(p.down_m - target[2])) < 0.1

        try:  # a generous wait: the flight takes a few seconds at --speedup 5
            await asyncio.wait_for(first(tel.subscribe_position_velocity_ned(), at_target), 30)
            out["arrived"] = True
        except TimeoutError:
            out["arrived"] = False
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


@pytest.mark.timeout(120)
def test_mavsdk_flies_one_of_three_uavs(uav_sim):
    sim = uav_sim("--speedup", "5")
    out = asyncio.run(asyncio.wait_for(_mavsdk_flight(sim.base), 90))
    assert out["ids"] == [1, 2, 3]
    assert out["health_all_ok"]  # SYS_STATUS sensors, home and positions satisfy MAVSDK
    n, e, d = out["start_ned"]
    assert (n, e, d) == pytest.approx((0.5, 2.0, -3.0), abs=0.1)  # uav2's ENU (2, 0.5, 3)
    assert out["arrived"], "uav2 never reached the offboard target"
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
        asm = nb.NeighbourAssembler(("uav1", "uav2", "uav3", "ugv1"))
        deadline = time.monotonic() + 3
        while time.monotonic() < deadline:
            m = conn.recv_match(blocking=True, timeout=0.2)
            if m is not None:
                seen.setdefault(m.get_type(), m)
                if m.get_type() == "NAMED_VALUE_FLOAT" and (t := asm.feed(3, m)) is not None:
                    tables.append(t)
        # the radio (physics bus) hears uav2 2.12 m away; uav1 (4.03 m) is beyond rho2 = 3 m
        expected = float(weight(math.dist(START[1], START[2]), LinkParams(1.0, 3.0, 5.0)))
        # measured with the mission's default radio.quality_noise (0.02): within 5 sigma
        assert tables and tables[-1] == {"uav2": pytest.approx(expected, abs=0.1)}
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
        # the stream stops with the ack (frames before it were read with it): none among the
        # next 10 position reports, a stream of the same 10 Hz that ATTITUDE had
        after: list = []
        while sum(m.get_type() == "LOCAL_POSITION_NED" for m in after) < 10:
            m = conn.recv_match(blocking=True, timeout=10)
            assert m is not None, after
            after.append(m)
        assert [m for m in after if m.get_type() == "ATTITUDE"] == []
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

