"""SimVehicle: following setpoints, offboard acceptance, offboard-loss failsafe, ground z."""

import numpy as np
import pytest

from sim_vehicles.gnss import GnssReceiver, GnssSignal
from sim_vehicles.kinematics import KinematicLimits
from sim_vehicles.vehicle import Mode, SimVehicle

LIMITS = KinematicLimits(2.0, 2.0)
DT = 0.05


def ugv(noise_m=0.0):
    return SimVehicle("ugv1", "ugv", (1.0, 3.5, 0.0), LIMITS, GnssReceiver(noise_m), ground=True)


def uav():
    return SimVehicle("uav1", "uav", (0.0, 0.0, 3.0), LIMITS, GnssReceiver(0.0))


def run(v, t0, t1, rng, setpoint=None, counterfeit=()):
    t = t0
    while t < t1 - 1e-9:
        t += DT
        if setpoint is not None:
            v.set_setpoint(setpoint, t)
        v.tick(t, DT, rng, counterfeit)
    return t


def test_starts_disarmed_in_hold_at_mission_position():
    v = uav()
    assert v.mode == Mode.HOLD and not v.armed
    assert v.position_enu_m == pytest.approx([0.0, 0.0, 3.0])
    run(v, 0.0, 1.0, np.random.default_rng(0), setpoint=(5.0, 0.0, 3.0))
    assert v.position_enu_m == pytest.approx([0.0, 0.0, 3.0])  # disarmed: does not move


def test_offboard_needs_fresh_setpoints_then_follows_them():
    v = ugv(noise_m=0.02)
    rng = np.random.default_rng(1)
    assert v.arm()
    assert not v.set_mode("offboard", 0.0)  # no setpoint yet: refused, like PX4
    v.set_setpoint((4.0, 5.0, 2.0), 0.0)
    assert v.set_mode(Mode.OFFBOARD, 0.5)
    run(v, 0.5, 6.0, rng, setpoint=(4.0, 5.0, 2.0))
    assert v.mode == Mode.OFFBOARD and v.failsafes == 0
    assert v.position_enu_m == pytest.approx([4.0, 5.0, 0.0], abs=0.08)  # ground: z = 0
    assert v.setpoint_enu_m[2] == 0.0


def test_failsafe_holds_after_setpoint_loss():
    v = ugv()
    rng = np.random.default_rng(2)
    v.arm()
    v.set_setpoint((9.0, 3.5, 0.0), 0.0)
    v.set_mode("offboard", 0.0)
    t = run(v, 0.0, 1.5, rng, setpoint=(9.0, 3.5, 0.0))
    where = v.position_enu_m.copy()
    t = run(v, t, t + v.setpoint_timeout_s - 2 * DT, rng)  # setpoints stop
    assert v.mode == Mode.OFFBOARD
    t = run(v, t, t + 3 * DT, rng)
    assert v.mode == Mode.HOLD and v.failsafes == 1
    hold = v.hold_enu_m.copy()
    assert where[0] < hold[0] < 9.0  # held where it was, not at the setpoint
    run(v, t, t + 5.0, rng)
    assert v.mode == Mode.HOLD
    assert v.position_enu_m == pytest.approx(hold, abs=0.02)
    assert np.linalg.norm(v.velocity_enu_m_s) < 0.01


def test_spoofed_vehicle_is_frozen_by_capture_and_hold():
    v = ugv()
    rng = np.random.default_rng(3)
    v.arm()
    target = (6.0, 3.5, 0.0)
    v.set_setpoint(target, 0.0)
    v.set_mode("offboard", 0.0)
    spoof = [GnssSignal("spoofer", -100.0, target)]  # claims the victim is at its setpoint
    t = run(v, 0.0, DT, rng, setpoint=target, counterfeit=spoof)  # captured after this tick
    assert v.fix.source == "spoofer"
    captured_at = v.position_enu_m.copy()
    assert captured_at == pytest.approx([1.0, 3.5, 0.0], abs=0.01)
    run(v, t, 4.0, rng, setpoint=target, counterfeit=spoof)
    assert v.nav_position_enu_m == pytest.approx(target)
    # physically stays put: it only coasts to a stop from the first tick's speed
    assert np.linalg.norm(v.position_enu_m - captured_at) < 0.04
    assert np.linalg.norm(v.velocity_enu_m_s) < 1e-3
    run(v, 4.0, 10.0, rng, setpoint=target)  # spoofer gone: it drives to the setpoint
    assert v.fix.source == "sky"
    assert v.position_enu_m == pytest.approx(target, abs=0.02)


def test_uav_takeoff_land_and_disarm():
    v = uav()
    rng = np.random.default_rng(4)
    assert not v.takeoff(4.0)  # disarmed
    v.arm()
    assert v.takeoff(4.0) and v.mode == Mode.TAKEOFF
    run(v, 0.0, 5.0, rng)
    assert v.mode == Mode.HOLD and v.position_enu_m[2] == pytest.approx(4.0, abs=0.05)
    assert v.set_mode("land", 5.0) and v.mode == Mode.LAND
    run(v, 5.0, 15.0, rng)
    assert v.mode == Mode.LANDED and not v.armed
    assert v.position_enu_m[2] == pytest.approx(0.0, abs=0.05)


def test_ground_vehicle_refuses_air_modes_and_unknown_modes():
    v = ugv()
    v.arm()
    assert not v.set_mode("takeoff", 0.0)
    assert not v.set_mode("land", 0.0)
    assert not v.set_mode("acro", 0.0)
    assert v.set_mode("hold", 0.0) and v.mode == Mode.HOLD


def test_non_finite_setpoint_rejected():
    with pytest.raises(ValueError):
        ugv().set_setpoint((float("nan"), 0.0, 0.0), 0.0)
