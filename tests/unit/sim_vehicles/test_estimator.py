"""The vehicles' estimator: dead reckoning drifts as its accelerometer noise says, GNSS passes
an innovation gate, a fix that jumps or jitters is rejected and reported, a fix rejected for
the reset timeout wins (EKF2's behaviour), and the receiver flags a loud counterfeit."""

from __future__ import annotations

import numpy as np
import pytest

from groundstation.protocol.vocab import Mode
from sim_vehicles.estimator import Estimator, EstimatorParams
from sim_vehicles.gnss import STATE_DETECTED, STATE_OK, GnssReceiver, GnssSignal
from sim_vehicles.kinematics import KinematicLimits
from sim_vehicles.vehicle import SimVehicle

DT_S = 0.05  # the simulators' tick at speedup 1 (20 Hz)
PARAMS = EstimatorParams()


def flying(t_end_s: float, counterfeit=lambda t, truth: (), seed: int = 0,
           start=(0.0, 0.0, 3.0), setpoint=(20.0, 0.0, 3.0)):
    """A UAV with an estimator, armed in OFFBOARD towards ``setpoint``, ticked to ``t_end_s``;
    ``counterfeit(t, truth)`` gives the spoofer's signals at each tick. Yields each tick."""
    rng = np.random.default_rng(seed)
    v = SimVehicle("uav1", "uav", start, KinematicLimits(2.0, 2.0), GnssReceiver(0.02),
                   estimator=PARAMS)
    v.arm()
    t = 0.0
    v.set_setpoint(setpoint, t)
    assert v.set_mode(Mode.OFFBOARD, t)
    while t < t_end_s - 1e-9:
        t += DT_S
        v.set_setpoint(setpoint, t)
        v.tick(t, DT_S, rng, counterfeit(t, v.position_enu_m.copy()))
        yield t, v


def test_an_honest_flight_is_fused_and_tracks_the_truth():
    worst = 0.0
    for _, v in flying(10.0):
        status = v.estimator_status()
        error = np.abs(v.nav_position_enu_m - v.position_enu_m)[:2]
        # consistent: the error of each horizontal axis within 5 sigma of the accuracy the
        # estimator claims (P ~ 6e-7 per tick; the claim, not the fixes' 0.02 m, sets it)
        worst = max(worst, float(np.max(error)) / status.pos_horiz_accuracy_m)
        assert not status.gnss_rejected and status.pos_horiz_ratio < 1.0
    assert status.rejections == 0 and status.resets == 0
    assert worst < 5.0, worst
    assert v.fix.spoofing_state == STATE_OK


def test_a_jump_of_the_fix_is_rejected_and_reported_then_wins_after_the_timeout():
    lie = np.array([0.0, 30.0, 3.0])  # 30 m off, at the sky's power plus 3 dB: not flagged

    def spoof(t, truth):
        return (GnssSignal("spoofer", -127.0, tuple(lie + [truth[0], 0.0, 0.0])),) if t > 2.0 else ()

    seen_rejection = None
    for t, v in flying(2.0 + PARAMS.reset_timeout_s + 1.0, spoof):
        s = v.estimator_status()
        if t > 2.0 + DT_S and t < 2.0 + PARAMS.reset_timeout_s - DT_S:
            # rejected: the estimate is dead reckoning, its error within 5 sigma of the
            # accuracy it claims, far from the 30 m lie
            assert s.gnss_rejected and s.pos_horiz_ratio > 1.0, (t, s)
            error = np.abs(v.nav_position_enu_m - v.position_enu_m)[:2]
            assert np.max(error) < 5.0 * s.pos_horiz_accuracy_m < 10.0, (t, error, s)
            seen_rejection = s
        assert v.fix.spoofing_state == STATE_OK  # 3 dB is within the receiver's margin
    assert seen_rejection is not None and seen_rejection.resets == 0
    # after the timeout the estimate was reset to the lie, as EKF2 resets to GNSS
    assert s.resets == 1 and not s.gnss_rejected
    assert np.linalg.norm(v.nav_position_enu_m - v.fix.position_enu_m) < 1.0


def test_a_fix_jittering_between_two_lies_is_rejected():
    def spoof(t, truth):
        side = 1.0 if int(t / 0.5) % 2 else -1.0  # 10 m either side, every half second
        return (GnssSignal("spoofer", -127.0, tuple(truth + [0.0, 10.0 * side, 0.0])),)

    rejected = [v.estimator_status().gnss_rejected for t, v in flying(5.0, spoof)]
    assert all(rejected), rejected.index(False)


def test_the_gate_widens_while_dead_reckoning():
    """A lie just past the gate is rejected at first; as dead reckoning grows the estimate's
    variance, the same lie passes (EKF2 does the same): a gate alone is no defence."""
    def spoof(t, truth):
        return (GnssSignal("spoofer", -127.0, tuple(truth + [0.0, 4.0, 0.0])),) if t > 1.0 else ()

    fused_again = None
    for t, v in flying(1.0 + PARAMS.reset_timeout_s - 0.2, spoof):
        s = v.estimator_status()
        if 1.0 + DT_S < t < 1.2:
            assert s.gnss_rejected, t
        if t > 1.2 and not s.gnss_rejected and fused_again is None:
            fused_again = t
    assert fused_again is not None and fused_again < 1.0 + PARAMS.reset_timeout_s


def test_a_drag_slower_than_the_estimate_follows_is_fused():
    """The documented limit of an estimator: a slow drag is no innovation (the planner's
    radio ranges catch it, not the vehicle)."""
    def spoof(t, truth):
        return (GnssSignal("spoofer", -127.0, tuple(truth + [0.0, 0.05 * t, 0.0])),)

    for _, v in flying(10.0, spoof):
        assert not v.estimator_status().gnss_rejected
    assert v.nav_position_enu_m[1] - v.position_enu_m[1] > 0.3  # pulled along with the lie


def test_a_loud_counterfeit_is_flagged_by_the_receiver():
    def spoof(t, truth):
        return (GnssSignal("spoofer", -100.0, tuple(truth)),)  # 30 dB over the sky

    *_, (t, v) = flying(0.5, spoof)
    assert v.fix.spoofing_state == STATE_DETECTED and v.fix.jamming_state == STATE_OK


def test_dead_reckoning_drifts_as_the_accelerometer_noise_says():
    """Without GNSS (non-finite fixes), position error = the double integral of the white
    accelerometer noise. Reference: its exact discrete variance, sigma^2 dt^4 sum over the
    N ticks of (N - k - 1/2)^2, against 1000 independent runs."""
    n_ticks, runs = 100, 1000
    rng = np.random.default_rng(7)
    errors = np.empty(runs)
    for i in range(runs):
        est = Estimator(np.zeros(3), PARAMS)
        for _ in range(n_ticks):
            est.predict(rng.normal(0.0, PARAMS.accel_noise_m_s2, 3), DT_S)
            est.fuse(np.full(3, np.nan), 0.02, DT_S)
        errors[i] = est.position_enu_m[0]
    k = np.arange(n_ticks)
    expected_sd = PARAMS.accel_noise_m_s2 * DT_S ** 2 * np.sqrt(np.sum((n_ticks - k - 0.5) ** 2))
    # the sample sd of 1000 normal draws is within 2.2% (1 sigma) of the truth: 4 sigma
    assert np.std(errors) == pytest.approx(expected_sd, rel=0.09)
    # and the filter's own variance says the same (its process noise is the same model),
    # on top of its start: the fix's variance and 0.1 m/s of velocity over the whole time
    start = PARAMS.gps_pos_noise_m ** 2 + 0.01 * (n_ticks * DT_S) ** 2
    assert est.cov[0, 0] == pytest.approx(start + expected_sd ** 2, rel=1e-9)
    assert est.status().gnss_rejected and est.status().rejections == n_ticks


def test_a_ground_vehicle_stays_on_the_ground():
    est = Estimator(np.array([1.0, 2.0, 0.0]), PARAMS, ground=True)
    est.predict(np.array([0.0, 0.0, 9.0]), DT_S)
    assert est.fuse(np.array([1.0, 2.0, 50.0]), 0.02, DT_S)  # the fix's height is ignored
    assert est.position_enu_m[2] == 0.0 and est.status().pos_vert_ratio == 0.0


@pytest.mark.parametrize("field", ["gate_sd", "gps_pos_noise_m", "accel_noise_m_s2",
                                   "reset_timeout_s"])
@pytest.mark.parametrize("value", [0.0, -1.0, float("nan"), float("inf")])
def test_bad_tuning_is_refused(field, value):
    with pytest.raises(ValueError, match=field):
        EstimatorParams(**{field: value})


def test_estimator_status_reports_a_rejected_fix_as_px4_does():
    """ESTIMATOR_STATUS of a spoofed UAV: GPS_GLITCH and a test ratio over 1; GPS_RAW_INT
    keeps the receiver's own (lying) fix while the estimate stays on the truth."""
    from groundstation.protocol import mavlink_codec as mc
    from groundstation.protocol.mavlink_codec import C
    from sim_vehicles.uav import telemetry as ut

    def spoof(t, truth):
        return (GnssSignal("spoofer", -127.0, tuple(truth + [0.0, 30.0, 0.0])),) if t > 1.0 else ()

    origin = type("O", (), {"lat_deg": 47.0, "lon_deg": 8.0, "alt_m": 400.0})()
    for t, v in flying(2.0, spoof):
        (msg,) = ut.message(C.MAVLINK_MSG_ID_ESTIMATOR_STATUS, v, 1, t, origin, 0.0, {}, ())
        glitch = bool(msg.flags & C.ESTIMATOR_GPS_GLITCH)
        assert glitch == (t > 1.0), (t, msg.flags)  # from the first lie on
        assert (msg.pos_horiz_ratio > 1.0) == glitch
    (raw,) = ut.message(C.MAVLINK_MSG_ID_GPS_RAW_INT, v, 1, t, origin, 0.0, {}, ())
    (local,) = ut.message(C.MAVLINK_MSG_ID_LOCAL_POSITION_NED, v, 1, t, origin, 0.0, {}, ())
    fix_north = mc.enu_to_ned(np.array(v.fix.position_enu_m))[0]
    assert abs(local.x - v.position_enu_m[1]) < 1.0  # the estimate: north = ENU y
    assert abs(fix_north - v.position_enu_m[1]) > 25.0  # the raw fix: 30 m off
    assert raw.lat != mc.global_position_int(0, v.position_enu_m, (0, 0, 0), origin).lat
    # a vehicle without estimator sends none
    plain = SimVehicle("uav2", "uav", (0.0, 0.0, 3.0), KinematicLimits(2.0, 2.0),
                       GnssReceiver(0.02))
    assert ut.message(C.MAVLINK_MSG_ID_ESTIMATOR_STATUS, plain, 2, 1.0, origin, 0.0, {}, ()) == []


@pytest.mark.parametrize("estimator", [None, PARAMS])
def test_a_held_target_follows_a_jump_of_the_navigation_estimate(estimator):
    """A fix that jumps 100 m and back (or an estimator reset) moves the held target with
    it, as PX4 applies its estimator's reset deltas: the body stays where it holds."""
    rng = np.random.default_rng(3)
    v = SimVehicle("ugv1", "ugv", (5.0, 5.0, 0.0), KinematicLimits(1.0, 1.0), GnssReceiver(0.02),
                   ground=True, estimator=estimator)
    v.arm()
    v.hold()
    far = (GnssSignal("spoofer", -100.0, (105.0, 5.0, 0.0)),)
    t, worst_sd = 0.0, 0.0
    for lie in [()] * 20 + [far] * 200 + [()] * 200:  # 1 s honest, 10 s lying, 10 s honest
        t += DT_S
        v.tick(t, DT_S, rng, lie)
        # it holds within the fixes' noise; dead reckoning (while the estimator rejects the
        # lie) drifts within 5 sigma of the accuracy it claims
        if estimator is not None:
            worst_sd = max(worst_sd, v.estimator_status().pos_horiz_accuracy_m)
        drift = 5.0 * worst_sd  # what dead reckoning drifted at worst stays in the body
        assert np.linalg.norm(v.position_enu_m - [5.0, 5.0, 0.0]) < 0.5 + drift, (t, v.position_enu_m)
    assert v.nav_resets >= 2  # there and back (an estimator first rejects, then resets to it)
