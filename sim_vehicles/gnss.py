"""GNSS receiver model: noisy fixes from the sky signal, captured by a stronger counterfeit."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

#: ``source`` of the genuine satellite signal.
SKY = "sky"
#: MAVLink GPS_FIX_TYPE values used here.
FIX_3D = 3
FIX_RTK_FIXED = 6
#: Receivers with noise at or below this (m, 1-sigma per axis) report RTK fixed.
RTK_NOISE_M = 0.1
#: MAVLink GPS_SPOOFING_STATE / GPS_JAMMING_STATE values a receiver reports.
STATE_OK, STATE_DETECTED = 1, 3
#: A counterfeit this much stronger than the sky (dB) shows as a jump of the carrier-to-noise
#: ratio, which receivers with spoofing detection flag (u-blox UBX-SEC-SIG "spoofing
#: indicated"); one within the margin, matched to the sky's power, passes unflagged.
SPOOF_POWER_MARGIN_DB = 6.0


@dataclass(frozen=True)
class GnssSignal:
    """A GNSS signal at the receiver: who sends it, its power (dBm), the position it claims.

    The genuine sky signal claims the receiver's true position; a counterfeit
    (spoofer) claims whatever ``position_enu_m`` it likes (ENU metres).
    """

    source: str
    power_dbm: float
    position_enu_m: tuple[float, float, float]


@dataclass(frozen=True)
class GnssFix:
    """A position fix as the receiver reports it.

    ``fix_type`` follows MAVLink GPS_FIX_TYPE: 3 = 3D fix, 6 = RTK fixed
    (receivers with ``noise_m <= RTK_NOISE_M``, the mission default 0.02 m).
    ``source`` names the signal the receiver is locked on: ``"sky"`` or a
    counterfeit's source; the vehicle itself cannot tell (telemetry must not
    carry it), only the simulator and its tests can. ``spoofing_state`` and
    ``jamming_state`` are what the receiver itself reports (MAVLink
    GPS_SPOOFING_STATE / GPS_JAMMING_STATE: 1 OK, 3 detected): spoofing is detected
    only when the counterfeit is more than :data:`SPOOF_POWER_MARGIN_DB` stronger than
    the sky; the adversary jams radio links, not GNSS, so jamming stays OK.
    """

    position_enu_m: tuple[float, float, float]
    fix_type: int
    satellites: int
    hdop: float
    source: str
    spoofing_state: int = STATE_OK
    jamming_state: int = STATE_OK


@dataclass(frozen=True)
class GnssReceiver:
    """Receiver model: white noise ``noise_m`` (1-sigma, per axis, m); sky power in dBm.

    A counterfeit strictly stronger than the sky signal (and than any other
    counterfeit) captures the receiver. A good spoofer mimics the sky's
    constellation, so satellites, HDOP and fix type do not change on capture.
    """

    noise_m: float = 0.02
    sky_power_dbm: float = -130.0
    satellites: int = 16
    hdop: float = 0.6

    def __post_init__(self) -> None:
        if not self.noise_m >= 0:
            raise ValueError(f"noise_m must be >= 0, got {self.noise_m}")

    @property
    def fix_type(self) -> int:
        return FIX_RTK_FIXED if self.noise_m <= RTK_NOISE_M else FIX_3D

    def locked_signal(self, true_position_enu_m: np.ndarray,
                      counterfeit: Sequence[GnssSignal] = ()) -> GnssSignal:
        """The strongest signal present (the sky on ties)."""
        best = GnssSignal(SKY, self.sky_power_dbm,
                          tuple(float(c) for c in np.asarray(true_position_enu_m, dtype=float)))
        for s in counterfeit:
            if s.power_dbm > best.power_dbm:
                best = s
        return best

    def measure(self, true_position_enu_m: np.ndarray, t_s: float, rng: np.random.Generator,
                counterfeit: Sequence[GnssSignal] = ()) -> GnssFix:
        """One fix at mission time ``t_s``.

        Parameters
        ----------
        true_position_enu_m : numpy.ndarray
            (3,) true antenna position, ENU metres.
        t_s : float
            Mission time in seconds (the white-noise model does not depend on it;
            it is an argument so that correlated models can replace this one).
        rng : numpy.random.Generator
            Source of the measurement noise.
        counterfeit : sequence of GnssSignal
            Counterfeit signals at the receiver, possibly empty.

        Returns
        -------
        GnssFix
            The locked signal's claimed position plus N(0, noise_m^2) per axis.
        """
        del t_s
        locked = self.locked_signal(true_position_enu_m, counterfeit)
        claimed = np.asarray(locked.position_enu_m, dtype=float)
        noisy = claimed + rng.normal(0.0, self.noise_m, 3) if self.noise_m > 0 else claimed
        flagged = (locked.source != SKY
                   and locked.power_dbm > self.sky_power_dbm + SPOOF_POWER_MARGIN_DB)
        return GnssFix(tuple(float(c) for c in noisy), self.fix_type, self.satellites,
                       self.hdop, locked.source,
                       spoofing_state=STATE_DETECTED if flagged else STATE_OK)
