"""Point-mass kinematics and the position controller."""

import numpy as np
import pytest

from sim_vehicles.kinematics import KinematicLimits, position_controller, step, velocity_command

LIMITS = KinematicLimits(max_speed_m_s=2.0, max_accel_m_s2=2.0)


def test_step_integrates_and_clips():
    x, v = step(np.zeros(3), np.zeros(3), np.array([10.0, 0.0, 0.0]), LIMITS, 0.5)
    assert v == pytest.approx([1.0, 0.0, 0.0])  # accel clipped to 2 m/s^2
    assert x == pytest.approx([0.5, 0.0, 0.0])
    x, v = step(np.zeros(3), np.array([3.0, 4.0, 0.0]), np.zeros(3), LIMITS, 1.0)
    assert np.linalg.norm(v) == pytest.approx(2.0)
    assert v == pytest.approx([1.2, 1.6, 0.0])
    with pytest.raises(ValueError):
        step(np.zeros(3), np.zeros(3), np.zeros(3), LIMITS, -0.1)


def test_limits_must_be_positive():
    with pytest.raises(ValueError):
        KinematicLimits(0.0, 1.0)


@pytest.mark.parametrize("target", [[10.0, 3.0, 0.0], [0.3, -0.2, 0.1], [-4.0, 0.0, 2.0]])
def test_controller_reaches_setpoint_within_bounds(target):
    sp = np.array(target)
    x, v = np.zeros(3), np.zeros(3)
    dt = 0.02
    direction = sp / np.linalg.norm(sp)
    overshoot = 0.0
    prev_v = v
    for _ in range(int(20 / dt)):
        a = position_controller(x, v, sp, LIMITS)
        assert np.linalg.norm(a) <= LIMITS.max_accel_m_s2 + 1e-9
        x, v = step(x, v, a, LIMITS, dt)
        assert np.linalg.norm(v) <= LIMITS.max_speed_m_s + 1e-9
        assert np.linalg.norm(v - prev_v) / dt <= LIMITS.max_accel_m_s2 + 1e-6
        prev_v = v
        overshoot = max(overshoot, float(np.dot(x - sp, direction)))
    assert np.linalg.norm(x - sp) < 0.01
    assert overshoot < 0.03


def test_long_move_uses_full_speed_and_takes_expected_time():
    sp = np.array([20.0, 0.0, 0.0])
    x, v, t, dt = np.zeros(3), np.zeros(3), 0.0, 0.02
    peak = 0.0
    while np.linalg.norm(x - sp) > 0.05 and t < 60:
        x, v = step(x, v, position_controller(x, v, sp, LIMITS), LIMITS, dt)
        peak = max(peak, float(np.linalg.norm(v)))
        t += dt
    assert peak == pytest.approx(2.0, abs=1e-6)
    assert 10.0 < t < 16.0  # 20 m at 2 m/s plus acceleration and braking


def test_velocity_command_zero_at_setpoint():
    assert velocity_command(np.zeros(3), LIMITS) == pytest.approx([0.0, 0.0, 0.0])
    assert position_controller(np.ones(3), np.zeros(3), np.ones(3), LIMITS) == pytest.approx(
        [0.0, 0.0, 0.0])
