"""A vehicle's navigation estimate: dead reckoning on its own motion sensing, with GNSS fused
through an innovation gate, as PX4's EKF2 and ArduPilot's EKF3 do it (pure).

The state is position and velocity per axis (the same 2x2 covariance on every axis: the
model is isotropic). Each tick predicts with the vehicle's measured acceleration (its TRUE
acceleration plus white accelerometer noise, so dead reckoning drifts as a real IMU's
does), then fuses the GNSS fix when its innovation passes the gate:

- the fix's variance is its receiver's noise, floored at ``gps_pos_noise_m`` (PX4
  ``EKF2_GPS_P_NOISE``, 0.5 m): a receiver's own accuracy claim is never trusted below it;
- the test ratio of an axis is ``innovation^2 / (gate_sd^2 * S)``, ``S`` the innovation
  variance (PX4 reports the largest horizontal one as ``ESTIMATOR_STATUS.pos_horiz_ratio``);
  above 1 the fix is rejected (``EKF2_GPS_GATE``, 5 standard deviations);
- a fix rejected without a break for ``reset_timeout_s`` (EKF2's 7 s) resets the estimate
  to it, as EKF2 does when GNSS is its only position aiding: a counterfeit that keeps
  disagreeing wins in the end, and the reset is counted (``resets``).

A fix that jumps or jitters away from what the vehicle's own motion says is rejected;
one dragged slower than the estimate can follow is fused (a real EKF is no defence against
it: the radio ranges are, in the planner).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class EstimatorParams:
    """The estimator's tuning, with PX4 EKF2's defaults.

    Attributes
    ----------
    gate_sd : float
        Innovation gate of a GNSS fix, in standard deviations (``EKF2_GPS_GATE``).
    gps_pos_noise_m : float
        Floor of a fix's 1-sigma per axis, metres (``EKF2_GPS_P_NOISE``).
    accel_noise_m_s2 : float
        Accelerometer white noise, 1-sigma per axis, m/s^2 (``EKF2_ACC_NOISE``).
    reset_timeout_s : float
        Seconds of rejected fixes after which the estimate is reset to the fix.
    """

    gate_sd: float = 5.0
    gps_pos_noise_m: float = 0.5
    accel_noise_m_s2: float = 0.35
    reset_timeout_s: float = 7.0

    def __post_init__(self) -> None:
        for name in ("gate_sd", "gps_pos_noise_m", "accel_noise_m_s2", "reset_timeout_s"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"estimator {name} must be a finite number > 0, got {value}")


@dataclass(frozen=True)
class EstimatorStatus:
    """What the estimator says about its GNSS aiding (ESTIMATOR_STATUS's fields).

    ``pos_horiz_ratio`` / ``pos_vert_ratio``: the test ratios of the last fix (above 1:
    rejected); ``gnss_rejected``: the last fix was rejected; ``rejected_s``: seconds of
    rejection without a break; ``pos_horiz_accuracy_m``: 1-sigma of the horizontal
    position estimate; ``rejections`` and ``resets``: counts since start.
    """

    pos_horiz_ratio: float
    pos_vert_ratio: float
    gnss_rejected: bool
    rejected_s: float
    pos_horiz_accuracy_m: float
    rejections: int
    resets: int


class Estimator:
    """Position and velocity of one vehicle, from its motion sensing and its GNSS fixes."""

    def __init__(self, position_enu_m: np.ndarray, params: EstimatorParams | None = None,
                 *, ground: bool = False) -> None:
        params = params if params is not None else EstimatorParams()
        self.params = params
        self.ground = ground
        self.position_enu_m = np.array(position_enu_m, dtype=float).reshape(3)
        self.velocity_enu_m_s = np.zeros(3)
        r = params.gps_pos_noise_m ** 2
        self.cov = np.array([[r, 0.0], [0.0, 0.01]])  # [[pos, pos-vel], [pos-vel, vel]] per axis
        self.ratio = np.zeros(3)
        self.rejected = False
        self.rejected_s = 0.0
        self.rejections = 0
        self.resets = 0

    def predict(self, accel_enu_m_s2: np.ndarray, dt_s: float) -> None:
        """Dead reckoning over ``dt_s`` with the measured acceleration (noise included)."""
        if dt_s <= 0:
            return
        a = np.asarray(accel_enu_m_s2, dtype=float).reshape(3)
        if self.ground:
            a = a.copy()
            a[2] = 0.0
        self.position_enu_m = self.position_enu_m + self.velocity_enu_m_s * dt_s + 0.5 * a * dt_s ** 2
        self.velocity_enu_m_s = self.velocity_enu_m_s + a * dt_s
        f = np.array([[1.0, dt_s], [0.0, 1.0]])
        g = np.array([0.5 * dt_s ** 2, dt_s])
        self.cov = f @ self.cov @ f.T + np.outer(g, g) * self.params.accel_noise_m_s2 ** 2
        if self.ground:
            self.position_enu_m[2] = 0.0
            self.velocity_enu_m_s[2] = 0.0

    def fuse(self, fix_enu_m: np.ndarray, fix_noise_m: float, dt_s: float) -> bool:
        """Fuse one GNSS fix through the gate; returns whether it was fused.

        ``dt_s`` is the time since the previous fix (it counts towards the reset timeout
        while fixes are rejected).
        """
        p = self.params
        z = np.asarray(fix_enu_m, dtype=float).reshape(3)
        axes = 2 if self.ground else 3
        if not np.all(np.isfinite(z[:axes])):
            self._reject(dt_s)
            return False
        r = max(float(fix_noise_m), p.gps_pos_noise_m) ** 2
        s = self.cov[0, 0] + r
        innovation = z - self.position_enu_m
        self.ratio = innovation ** 2 / (p.gate_sd ** 2 * s)
        if self.ground:
            self.ratio[2] = 0.0
        if np.max(self.ratio[:axes]) > 1.0:
            self._reject(dt_s)
            if self.rejected_s >= p.reset_timeout_s:
                self._reset(z, r)
                return True
            return False
        k = self.cov[:, 0] / s
        self.position_enu_m = self.position_enu_m + k[0] * innovation
        self.velocity_enu_m_s = self.velocity_enu_m_s + k[1] * innovation
        self.cov = self.cov - np.outer(k, self.cov[0, :])
        if self.ground:
            self.position_enu_m[2] = 0.0
            self.velocity_enu_m_s[2] = 0.0
        self.rejected, self.rejected_s = False, 0.0
        return True

    def _reject(self, dt_s: float) -> None:
        self.rejections += 1
        self.rejected_s = self.rejected_s + max(dt_s, 0.0) if self.rejected else max(dt_s, 0.0)
        self.rejected = True

    def _reset(self, z: np.ndarray, r: float) -> None:
        """EKF2's GNSS fusion timeout: the estimate jumps to the fix it kept rejecting."""
        self.position_enu_m = z.copy()
        if self.ground:
            self.position_enu_m[2] = 0.0
        self.cov = np.array([[r, 0.0], [0.0, self.cov[1, 1]]])
        self.resets += 1
        self.rejected, self.rejected_s = False, 0.0
        self.ratio = np.zeros(3)

    def status(self) -> EstimatorStatus:
        """The estimator's report (see :class:`EstimatorStatus`)."""
        return EstimatorStatus(
            pos_horiz_ratio=float(np.max(self.ratio[:2])), pos_vert_ratio=float(self.ratio[2]),
            gnss_rejected=self.rejected, rejected_s=self.rejected_s,
            pos_horiz_accuracy_m=float(np.sqrt(self.cov[0, 0])),
            rejections=self.rejections, resets=self.resets)
