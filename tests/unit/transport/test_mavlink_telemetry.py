"""The planner-side telemetry fold, fed with a simulated UAV's bytes (no sockets)."""

from __future__ import annotations

import numpy as np
import pytest

from groundstation.mission import Origin
from groundstation.protocol import mavlink_codec as mc
from groundstation.protocol.mavlink_codec import C
from groundstation.transport.mavlink_telemetry import TelemetryAssembler
from sim_vehicles.gnss import GnssReceiver
from sim_vehicles.kinematics import KinematicLimits
from sim_vehicles.uav.protocol import UavEndpoint
from sim_vehicles.vehicle import SimVehicle

ORIGIN = Origin(47.397742, 8.545594, 488.0)
MISSION_IDS = ("uav1", "uav2", "ugv1")


def make_uav():
    v = SimVehicle("uav2", "uav", (2.0, 0.5, 3.0), KinematicLimits(2.0, 2.0),
                   GnssReceiver(noise_m=0.0))
    return v, UavEndpoint(v, 2, mc.MavlinkCodec(2, 1), ORIGIN, MISSION_IDS)


def feed_for(asm, ep, v, seconds, t=0.0, dt=0.05, neighbours=None):
    gcs = mc.MavlinkCodec(245, 190)
    rng = np.random.default_rng(0)
    for _ in range(int(seconds / dt)):
        t += dt
        v.tick(t, dt, rng)
        for f in ep.telemetry(t, t, lambda: neighbours or {}):
            for r in gcs.parse(f):
                asm.feed(r)
    return t


def test_fold_of_a_simulated_uav():
    v, ep = make_uav()
    asm = TelemetryAssembler(("uav1", "uav2"), MISSION_IDS)
    assert asm.state("uav2").position_enu_m is None
    feed_for(asm, ep, v, 2.5, neighbours={"ugv1": 0.25})
    s = asm.state("uav2")
    assert s.system_id == 2 == asm.system_id("uav2")
    assert s.position_enu_m == pytest.approx((2.0, 0.5, 3.0))
    assert s.mode == "hold" and not s.armed and s.heartbeats >= 2
    assert s.landed_state == C.MAV_LANDED_STATE_IN_AIR
    assert s.neighbours == {"ugv1": 0.25}
    assert s.fix_type == 6 and s.satellites == 16
    assert asm.state("uav1").heartbeats == 0


def test_landing_reads_as_landed_and_acks_are_kept():
    v, ep = make_uav()
    asm = TelemetryAssembler(("uav1", "uav2"), MISSION_IDS)
    gcs = mc.MavlinkCodec(245, 190)
    for cmd in (mc.command_long(2, C.MAV_CMD_COMPONENT_ARM_DISARM, 1),
                mc.command_long(2, C.MAV_CMD_NAV_LAND)):
        for f in ep.handle(gcs.encode(cmd), 0.0, 0.0):
            for r in gcs.parse(f):
                asm.feed(r)
    assert asm.acks["uav2"] == [(400, 0), (21, 0)]
    feed_for(asm, ep, v, 6.0)
    assert asm.state("uav2").mode == "landed" and not asm.state("uav2").armed


def test_strangers_are_counted():
    asm = TelemetryAssembler(("uav1",), MISSION_IDS)
    other = mc.MavlinkCodec(9, 1)
    [r] = mc.MavlinkCodec(255, 190).parse(other.encode(mc.gcs_heartbeat()))
    assert asm.feed(r) is None and asm.strangers == {(9, 1): 1}


def test_track_mode_ready_is_hold_unless_disarmed_on_the_ground():
    from groundstation.transport.mavlink_telemetry import track_mode

    assert track_mode("READY", True, C.MAV_LANDED_STATE_IN_AIR) == "hold"
    assert track_mode("READY", False, C.MAV_LANDED_STATE_IN_AIR) == "hold"
    assert track_mode("READY", True, C.MAV_LANDED_STATE_ON_GROUND) == "hold"
    assert track_mode("READY", False, C.MAV_LANDED_STATE_ON_GROUND) == "landed"
    assert track_mode("OFFBOARD", True, C.MAV_LANDED_STATE_IN_AIR) == "offboard"
    assert track_mode("MISSION", True, C.MAV_LANDED_STATE_IN_AIR) == "other"
    assert track_mode(None, False, C.MAV_LANDED_STATE_UNDEFINED) == "other"


def test_a_vehicle_with_an_estimator_reports_a_rejected_fix_in_estimator_status():
    """A simulated UAV with an estimator, its receiver captured 30 m off: the fold reads
    ESTIMATOR_STATUS's GPS_GLITCH and test ratio; without an estimator none is sent."""
    from sim_vehicles.estimator import EstimatorParams
    from sim_vehicles.gnss import GnssSignal

    v = SimVehicle("uav2", "uav", (2.0, 0.5, 3.0), KinematicLimits(2.0, 2.0),
                   GnssReceiver(noise_m=0.02), estimator=EstimatorParams())
    ep = UavEndpoint(v, 2, mc.MavlinkCodec(2, 1), ORIGIN, MISSION_IDS)
    asm = TelemetryAssembler(("uav1", "uav2"), MISSION_IDS)
    t = feed_for(asm, ep, v, 2.5)
    assert not asm.state("uav2").gps_glitch and asm.state("uav2").pos_horiz_ratio < 1.0
    gcs, rng = mc.MavlinkCodec(245, 190), np.random.default_rng(1)
    lie = (GnssSignal("spoofer", -127.0, (2.0, 30.5, 3.0)),)
    for _ in range(50):  # 2.5 s of a lie: ESTIMATOR_STATUS goes at 1 Hz
        t += 0.05
        v.tick(t, 0.05, rng, lie)
        for f in ep.telemetry(t, t, dict):
            for r in gcs.parse(f):
                asm.feed(r)
    s = asm.state("uav2")
    assert s.gps_glitch and s.pos_horiz_ratio > 1.0
    plain_v, plain_ep = make_uav()
    plain = TelemetryAssembler(("uav1", "uav2"), MISSION_IDS)
    feed_for(plain, plain_ep, plain_v, 2.5)
    assert not plain.state("uav2").gps_glitch and plain.state("uav2").pos_horiz_ratio == 0.0
