"""Point-mass kinematics (x' = v, v' = a) with speed/accel limits and a position controller."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Velocity-tracking time constant of the controller's inner loop (s).
TAU_S = 0.25
#: Position gain of the outer loop near the setpoint (1/s): critically damped with TAU_S.
POSITION_GAIN_1_S = 1.0 / (4.0 * TAU_S)


@dataclass(frozen=True)
class KinematicLimits:
    """Limits of a point-mass vehicle: speed norm (m/s) and acceleration norm (m/s^2)."""

    max_speed_m_s: float
    max_accel_m_s2: float

    def __post_init__(self) -> None:
        if not (self.max_speed_m_s > 0 and self.max_accel_m_s2 > 0):
            raise ValueError(f"limits must be > 0, got {self.max_speed_m_s}, {self.max_accel_m_s2}")


def _clip_norm(v: np.ndarray, limit: float) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v * (limit / n) if n > limit else v


def step(position_enu_m: np.ndarray, velocity_enu_m_s: np.ndarray, accel_cmd_m_s2: np.ndarray,
         limits: KinematicLimits, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Advance a point mass by one time step (semi-implicit Euler).

    Parameters
    ----------
    position_enu_m : numpy.ndarray
        (3,) position, ENU metres.
    velocity_enu_m_s : numpy.ndarray
        (3,) velocity, ENU m/s.
    accel_cmd_m_s2 : numpy.ndarray
        (3,) commanded acceleration; its norm is clipped to ``limits.max_accel_m_s2``.
    limits : KinematicLimits
        Speed and acceleration bounds.
    dt_s : float
        Time step in seconds, >= 0.

    Returns
    -------
    tuple of numpy.ndarray
        New ``(position, velocity)``, each (3,); the speed norm is clipped to
        ``limits.max_speed_m_s`` before the position is integrated.
    """
    if dt_s < 0:
        raise ValueError(f"dt_s must be >= 0, got {dt_s}")
    a = _clip_norm(np.asarray(accel_cmd_m_s2, dtype=float), limits.max_accel_m_s2)
    v = _clip_norm(np.asarray(velocity_enu_m_s, dtype=float) + a * dt_s, limits.max_speed_m_s)
    x = np.asarray(position_enu_m, dtype=float) + v * dt_s
    return x, v


def velocity_command(error_m: np.ndarray, limits: KinematicLimits) -> np.ndarray:
    """Velocity command (3,) toward a position error (3,): sqrt profile, speed-limited.

    The speed is ``min(max_speed, sqrt(2 * a_brake * d))`` with a braking
    acceleration of half the limit (margin for the first-order inner loop);
    near the setpoint it is linear, ``POSITION_GAIN_1_S * d``, which with the
    inner loop's ``TAU_S`` makes a critically damped approach (no overshoot).
    """
    e = np.asarray(error_m, dtype=float)
    d = float(np.linalg.norm(e))
    if d < 1e-9:
        return np.zeros(3)
    a_brake = 0.5 * limits.max_accel_m_s2
    speed = min(limits.max_speed_m_s, np.sqrt(2.0 * a_brake * d),
                POSITION_GAIN_1_S * d)
    return e / d * speed


def position_controller(nav_position_enu_m: np.ndarray, velocity_enu_m_s: np.ndarray,
                        setpoint_enu_m: np.ndarray, limits: KinematicLimits) -> np.ndarray:
    """Acceleration command (3,) driving the navigation estimate to a setpoint.

    Parameters
    ----------
    nav_position_enu_m : numpy.ndarray
        (3,) position the vehicle believes it is at (its GNSS fix), ENU metres.
    velocity_enu_m_s : numpy.ndarray
        (3,) current velocity, ENU m/s.
    setpoint_enu_m : numpy.ndarray
        (3,) target position, ENU metres.
    limits : KinematicLimits
        Speed and acceleration bounds.

    Returns
    -------
    numpy.ndarray
        (3,) acceleration ``(v_cmd - v) / TAU_S`` with norm at most
        ``limits.max_accel_m_s2``, where ``v_cmd`` follows
        :func:`velocity_command`; it stops within a few cm of the setpoint.
    """
    e = np.asarray(setpoint_enu_m, dtype=float) - np.asarray(nav_position_enu_m, dtype=float)
    v_cmd = velocity_command(e, limits)
    a = (v_cmd - np.asarray(velocity_enu_m_s, dtype=float)) / TAU_S
    return _clip_norm(a, limits.max_accel_m_s2)
