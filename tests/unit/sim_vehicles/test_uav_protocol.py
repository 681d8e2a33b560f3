"""The UAV's MAVLink endpoint without sockets: commands, modes, setpoints, params, stream rates."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from groundstation.mission import Origin
from groundstation.protocol import mavlink_codec as mc
from groundstation.protocol import mavlink_neighbours as nb
from groundstation.protocol.mavlink_codec import C
from sim_vehicles.gnss import GnssReceiver
from sim_vehicles.kinematics import KinematicLimits
from sim_vehicles.uav import params as up
from sim_vehicles.uav.protocol import UavEndpoint
from sim_vehicles.vehicle import Mode, SimVehicle

ORIGIN = Origin(47.397742, 8.545594, 488.0)
IDS = ("uav1", "uav2", "ugv1")
POS_ONLY = 0b0000_1101_1111_1000
VEL_ONLY = 0b0000_1101_1100_0111
NAN = float("nan")


class Rig:
    def __init__(self, setpoint_timeout_s: float = 1.0) -> None:
        self.vehicle = SimVehicle("uav2", "uav", (2.0, 0.5, 3.0), KinematicLimits(2.0, 2.0),
                                  GnssReceiver(noise_m=0.0), setpoint_timeout_s=setpoint_timeout_s)
        self.ep = UavEndpoint(self.vehicle, 2, mc.MavlinkCodec(2, 1), ORIGIN, IDS)
        self.gcs = mc.MavlinkCodec(245, 190)
        self.rng = np.random.default_rng(0)
        self.t = 0.0

    def send(self, name: str, **fields) -> list:
        frame = self.gcs.encode(self.gcs.build(name, **fields))
        return [r.message for f in self.ep.handle(frame, self.t, self.t)
                for r in self.gcs.parse(f)]

    def command(self, cmd: int, *p: float, target: int = 2) -> list:
        p = list(p) + [NAN] * (7 - len(p))  # MAVSDK sends unused params as NaN
        return self.send("COMMAND_LONG", target_system=target, target_component=1, command=cmd,
                         confirmation=0, param1=p[0], param2=p[1], param3=p[2], param4=p[3],
                         param5=p[4], param6=p[5], param7=p[6])

    def ack(self, cmd: int, *p: float) -> int:
        [ack] = [m for m in self.command(cmd, *p) if m.get_type() == "COMMAND_ACK"]
        assert ack.command == cmd and ack.target_system == 245
        return ack.result

    def setpoint(self, ned=(0.0, 0.0, 0.0), vel=(0.0, 0.0, 0.0), mask=POS_ONLY, frame=1):
        return self.send("SET_POSITION_TARGET_LOCAL_NED", time_boot_ms=0, target_system=2,
                         target_component=1, coordinate_frame=frame, type_mask=mask,
                         x=ned[0], y=ned[1], z=ned[2], vx=vel[0], vy=vel[1], vz=vel[2], afx=0,
                         afy=0, afz=0, yaw=0.5, yaw_rate=0)

    def run(self, seconds: float, dt: float = 0.02, stream_setpoint=None) -> list:
        out = []
        for _ in range(int(round(seconds / dt))):
            self.t += dt
            if stream_setpoint is not None:
                self.setpoint(stream_setpoint)
            self.vehicle.tick(self.t, dt, self.rng)
            out += [r.message for f in self.ep.telemetry(self.t, self.t, lambda: {"uav1": 0.5})
                    for r in self.gcs.parse(f)]
        return out


def kinds(msgs, name):
    return [m for m in msgs if m.get_type() == name]


def test_arm_and_disarm_like_px4():
    rig = Rig()
    assert rig.ack(C.MAV_CMD_COMPONENT_ARM_DISARM, 1) == C.MAV_RESULT_ACCEPTED
    assert rig.vehicle.armed
    assert rig.ack(C.MAV_CMD_COMPONENT_ARM_DISARM, 0) == C.MAV_RESULT_DENIED  # in the air
    assert rig.ack(C.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196) == C.MAV_RESULT_ACCEPTED
    assert not rig.vehicle.armed
    assert rig.ack(C.MAV_CMD_COMPONENT_ARM_DISARM, NAN) == C.MAV_RESULT_DENIED


def test_offboard_needs_setpoints_then_flies_and_falls_back_to_hold():
    rig = Rig()
    rig.ack(C.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert rig.ack(C.MAV_CMD_DO_SET_MODE, 1, 6, 0) == C.MAV_RESULT_DENIED
    rig.setpoint((1.5, 2.5, -3.0))  # NED: north 1.5, east 2.5
    assert rig.vehicle.setpoint_enu_m == pytest.approx([2.5, 1.5, 3.0])
    assert rig.ack(C.MAV_CMD_DO_SET_MODE, 1, 6, 0) == C.MAV_RESULT_ACCEPTED
    msgs = rig.run(4.0, stream_setpoint=(1.5, 2.5, -3.0))
    assert rig.vehicle.position_enu_m == pytest.approx([2.5, 1.5, 3.0], abs=0.05)
    hb = kinds(msgs, "HEARTBEAT")[-1]
    assert hb.custom_mode == mc.px4_custom_mode("OFFBOARD")
    assert hb.base_mode & C.MAV_MODE_FLAG_SAFETY_ARMED
    msgs = rig.run(1.5)  # setpoints stop: offboard loss after COM_OF_LOSS_T = 1 s
    assert rig.vehicle.mode == Mode.HOLD
    assert any("offboard" in m.text for m in kinds(msgs, "STATUSTEXT"))
    assert kinds(msgs, "HEARTBEAT")[-1].custom_mode == mc.px4_custom_mode("HOLD")


def test_com_of_loss_t_is_read_and_written_in_mission_seconds():
    rig = Rig(setpoint_timeout_s=2.5)  # --setpoint-timeout 2.5
    [pv] = rig.send("PARAM_REQUEST_READ", target_system=2, target_component=1,
                    param_id=b"COM_OF_LOSS_T", param_index=-1)
    assert pv.param_value == pytest.approx(2.5)
    [echo] = rig.send("PARAM_SET", target_system=2, target_component=1,
                      param_id=b"COM_OF_LOSS_T", param_value=0.5, param_type=up.REAL32)
    assert echo.param_value == pytest.approx(0.5)
    # the new value is the failsafe's timeout on the vehicle's (mission) clock
    rig.ack(C.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    rig.setpoint((0.5, 2.0, -3.0))
    assert rig.ack(C.MAV_CMD_DO_SET_MODE, 1, 6, 0) == C.MAV_RESULT_ACCEPTED
    rig.run(0.4)
    assert rig.vehicle.mode == Mode.OFFBOARD
    rig.run(0.2)  # 0.6 s after the last setpoint
    assert rig.vehicle.mode == Mode.HOLD and rig.vehicle.failsafes == 1


def test_velocity_setpoint_becomes_a_carrot_and_bad_setpoints_are_counted():
    rig = Rig()
    rig.setpoint(vel=(1.0, 0.0, 0.0), mask=VEL_ONLY)
    # 1 m/s north -> a target 1 m north of the current estimate (gain 1/s)
    assert rig.vehicle.setpoint_enu_m == pytest.approx([2.0, 1.5, 3.0])
    rig.setpoint((1.0, 1.0, -3.0), frame=C.MAV_FRAME_BODY_NED)
    rig.setpoint((NAN, 1.0, -3.0))
    assert rig.ep.counters.bad_setpoints == 2 and rig.ep.counters.setpoints == 1


def test_hold_takeoff_land_and_landed_state():
    rig = Rig()
    rig.ack(C.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert rig.ack(C.MAV_CMD_NAV_LAND) == C.MAV_RESULT_ACCEPTED
    msgs = rig.run(5.0)
    assert rig.vehicle.mode == Mode.LANDED and not rig.vehicle.armed
    assert kinds(msgs, "EXTENDED_SYS_STATE")[-1].landed_state == C.MAV_LANDED_STATE_ON_GROUND
    assert rig.ack(C.MAV_CMD_NAV_TAKEOFF) == C.MAV_RESULT_DENIED  # disarmed
    rig.ack(C.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert rig.ack(C.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, 488.0 + 2.0) == 0
    msgs = rig.run(4.0)
    assert rig.vehicle.position_enu_m[2] == pytest.approx(2.0, abs=0.06)
    assert rig.vehicle.mode == Mode.HOLD
    states = [m.landed_state for m in kinds(msgs + rig.run(1.1), "EXTENDED_SYS_STATE")]
    assert C.MAV_LANDED_STATE_TAKEOFF in states and states[-1] == C.MAV_LANDED_STATE_IN_AIR
    assert rig.ack(C.MAV_CMD_DO_SET_MODE, 1, 4, 3) == C.MAV_RESULT_ACCEPTED  # AUTO.LOITER
    assert rig.ack(C.MAV_CMD_DO_SET_MODE, 1, 4, 5) == C.MAV_RESULT_UNSUPPORTED  # RTL
    assert rig.ack(C.MAV_CMD_DO_SET_MODE, 0, 6, 0) == C.MAV_RESULT_UNSUPPORTED  # not custom


def test_unknown_commands_are_answered_and_others_commands_ignored():
    rig = Rig()
    assert rig.ack(31999) == C.MAV_RESULT_UNSUPPORTED
    assert rig.ep.counters.unsupported_ids == {31999: 1}
    assert rig.command(C.MAV_CMD_COMPONENT_ARM_DISARM, 1, target=7) == []
    assert not rig.vehicle.armed
    [ack] = rig.send("COMMAND_INT", target_system=2, target_component=1, frame=0, command=31998,
                     current=0, autocontinue=0, param1=0, param2=0, param3=0, param4=0, x=0,
                     y=0, z=0)
    assert ack.result == C.MAV_RESULT_UNSUPPORTED


def test_request_message_and_message_interval():
    rig = Rig()
    msgs = rig.command(C.MAV_CMD_REQUEST_MESSAGE, C.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert [m.get_type() for m in msgs] == ["COMMAND_ACK", "AUTOPILOT_VERSION"]
    assert msgs[1].capabilities & C.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    msgs = rig.command(C.MAV_CMD_REQUEST_MESSAGE, C.MAVLINK_MSG_ID_HOME_POSITION)
    home = msgs[1]
    assert (home.x, home.y, home.z) == pytest.approx((0.5, 2.0, -3.0))
    assert home.altitude == 491000
    assert rig.ack(C.MAV_CMD_REQUEST_MESSAGE, 9999) == C.MAV_RESULT_UNSUPPORTED
    msgs = rig.run(2.0)
    assert len(kinds(msgs, "LOCAL_POSITION_NED")) == pytest.approx(20, abs=1)
    assert len(kinds(msgs, "HEARTBEAT")) == pytest.approx(2, abs=1)
    assert rig.ack(C.MAV_CMD_SET_MESSAGE_INTERVAL, C.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                   20_000) == C.MAV_RESULT_ACCEPTED  # 50 Hz
    assert rig.ack(C.MAV_CMD_SET_MESSAGE_INTERVAL, C.MAVLINK_MSG_ID_ATTITUDE, -1) == 0
    msgs = rig.run(2.0, dt=0.01)
    assert len(kinds(msgs, "LOCAL_POSITION_NED")) == pytest.approx(100, abs=2)
    assert kinds(msgs, "ATTITUDE") == []
    assert rig.ack(C.MAV_CMD_SET_MESSAGE_INTERVAL, C.MAVLINK_MSG_ID_ATTITUDE, 0) == 0  # default
    assert len(kinds(rig.run(1.0), "ATTITUDE")) == pytest.approx(10, abs=1)
    [_, mi] = rig.command(C.MAV_CMD_GET_MESSAGE_INTERVAL, C.MAVLINK_MSG_ID_LOCAL_POSITION_NED)
    assert mi.interval_us == 20_000
    assert rig.ack(C.MAV_CMD_SET_MESSAGE_INTERVAL, C.MAVLINK_MSG_ID_SCALED_IMU) == 3


def test_telemetry_frames_and_neighbours():
    rig = Rig()
    msgs = rig.run(1.0)
    lp = kinds(msgs, "LOCAL_POSITION_NED")[-1]
    assert (lp.x, lp.y, lp.z) == pytest.approx((0.5, 2.0, -3.0))
    gp = kinds(msgs, "GLOBAL_POSITION_INT")[-1]
    assert mc.enu_from_global_position_int(gp, ORIGIN) == pytest.approx((2.0, 0.5, 3.0), abs=0.01)
    asm = nb.NeighbourAssembler(IDS)
    tables = [t for m in kinds(msgs, "NAMED_VALUE_FLOAT") if (t := asm.feed(2, m)) is not None]
    assert tables and tables[-1] == {"uav1": 0.5}
    hb = kinds(msgs, "HEARTBEAT")[0]
    assert (hb.type, hb.autopilot, hb.system_status) == (C.MAV_TYPE_QUADROTOR,
                                                         C.MAV_AUTOPILOT_PX4, C.MAV_STATE_STANDBY)


def test_params_list_set_and_errors():
    rig = Rig()
    values = rig.send("PARAM_REQUEST_LIST", target_system=2, target_component=1)
    assert len(values) == len(up.SPECS) and {m.param_count for m in values} == {len(up.SPECS)}
    assert [m.param_index for m in values] == list(range(len(up.SPECS)))
    sysid = [m for m in values if m.param_id == "MAV_SYS_ID"][0]
    assert sysid.param_type == up.INT32 and up.from_wire(sysid.param_value, up.INT32) == 2
    [pv] = rig.send("PARAM_SET", target_system=2, target_component=1,
                    param_id=b"MPC_XY_VEL_MAX", param_value=5.0, param_type=up.REAL32)
    assert pv.param_value == 5.0 and rig.vehicle.limits.max_speed_m_s == 5.0
    err, pv = rig.send("PARAM_SET", target_system=2, target_component=1,
                       param_id=b"MPC_XY_VEL_MAX", param_value=-1.0, param_type=up.REAL32)
    assert err.error == C.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE and pv.param_value == 5.0
    err, _ = rig.send("PARAM_SET", target_system=2, target_component=1, param_id=b"MAV_SYS_ID",
                      param_value=up.to_wire(9, up.INT32), param_type=up.INT32)
    assert err.error == C.MAV_PARAM_ERROR_READ_ONLY
    [err] = rig.send("PARAM_REQUEST_READ", target_system=2, target_component=1,
                     param_id=b"NOPE", param_index=-1)
    assert err.get_type() == "PARAM_ERROR" and err.error == C.MAV_PARAM_ERROR_DOES_NOT_EXIST
    [pv] = rig.send("PARAM_REQUEST_READ", target_system=2, target_component=1, param_id=b"",
                    param_index=0)
    assert pv.param_id == up.SPECS[0].name


@pytest.mark.parametrize("value", [0, 1, 7, 255, 2**31 - 1])
def test_int_params_are_bytewise(value):
    wire = up.to_wire(value, up.INT32)
    assert up.from_wire(wire, up.INT32) == value


def test_takeoff_to_an_absurd_altitude_is_denied():
    rig = Rig()
    rig.ack(C.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert rig.ack(C.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 1e30) == C.MAV_RESULT_DENIED
    assert rig.ack(C.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 400.0) == C.MAV_RESULT_DENIED


_ANY = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=32),
                 st.sampled_from([0.0, 1.0, 4.0, 6.0, 21196.0, 148.0, 242.0, 32.0]))
_CMDS = st.sampled_from([400, 22, 21, 17, 176, 512, 520, 410, 511, 510, 31999])


@settings(max_examples=200, deadline=None)
@given(st.lists(st.one_of(
    st.tuples(st.just("COMMAND_LONG"), _CMDS, st.lists(_ANY, min_size=7, max_size=7)),
    st.tuples(st.just("SETPOINT"), st.integers(0, 4095), st.lists(_ANY, min_size=7, max_size=7)),
    st.tuples(st.just("PARAM_SET"), st.sampled_from([s.name for s in up.SPECS] + ["X"]),
              st.lists(_ANY, min_size=1, max_size=1)),
    st.tuples(st.just("PARAM_REQUEST_READ"), st.integers(-1, 40), st.just([]))), max_size=8))
def test_endpoint_survives_any_field_values(actions):
    rig = Rig()
    for kind, arg, vals in actions:
        if kind == "COMMAND_LONG":
            msgs = rig.command(arg, *vals)
            assert [m.get_type() for m in msgs][:1] == ["COMMAND_ACK"]  # always answered
        elif kind == "SETPOINT":
            rig.send("SET_POSITION_TARGET_LOCAL_NED", time_boot_ms=0, target_system=2,
                     target_component=1, coordinate_frame=1, type_mask=arg, x=vals[0],
                     y=vals[1], z=vals[2], vx=vals[3], vy=vals[4], vz=vals[5], afx=0, afy=0,
                     afz=0, yaw=vals[6], yaw_rate=0)
        elif kind == "PARAM_SET":
            assert rig.send("PARAM_SET", target_system=2, target_component=1,
                            param_id=arg.encode(), param_value=vals[0], param_type=up.REAL32)
        else:
            assert len(rig.send("PARAM_REQUEST_READ", target_system=2, target_component=1,
                                param_id=b"", param_index=arg)) == 1
        rig.run(0.06)
    assert np.all(np.isfinite(rig.vehicle.position_enu_m))
    assert rig.ep.counters.handler_errors == 0


def test_empty_mission_list_and_timesync():
    rig = Rig()
    [count] = rig.send("MISSION_REQUEST_LIST", target_system=2, target_component=1,
                       mission_type=C.MAV_MISSION_TYPE_FENCE)
    assert (count.count, count.mission_type, count.target_system) == (0, 1, 245)
    rig.t = 12.5
    [ts] = rig.send("TIMESYNC", tc1=0, ts1=777)
    assert (ts.tc1, ts.ts1) == (12_500_000_000, 777)
    assert rig.send("TIMESYNC", tc1=5, ts1=777) == []  # a reply to someone else's request
    [pong] = rig.send("PING", time_usec=99, seq=4, target_system=0, target_component=0)
    assert (pong.time_usec, pong.seq, pong.target_system, pong.target_component) == (
        99, 4, 245, 190)


def test_a_fix_far_outside_the_world_does_not_break_telemetry():
    from sim_vehicles.gnss import GnssSignal
    rig = Rig()
    lie = GnssSignal("spoofer", -50.0, (1e300, -1e300, 1e30))
    rig.vehicle.tick(0.1, 0.1, rig.rng, [lie])
    msgs = [r.message for f in rig.ep.telemetry(10.0, 10.0, dict) for r in rig.gcs.parse(f)]
    assert "HEARTBEAT" in {m.get_type() for m in msgs}
    assert rig.ep.counters.telemetry_errors > 0  # the unpackable streams were skipped
