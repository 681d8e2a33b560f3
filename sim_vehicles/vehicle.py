"""One simulated robot: truth, GNSS navigation estimate, modes, offboard-loss failsafe."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from groundstation.protocol.vocab import Mode
from sim_vehicles import gnss
from sim_vehicles.estimator import Estimator, EstimatorParams, EstimatorStatus
from sim_vehicles.gnss import SKY, GnssFix, GnssReceiver, GnssSignal
from sim_vehicles.kinematics import KinematicLimits, position_controller, step

#: PX4's COM_OF_LOSS_T default (s): offboard setpoints older than this trigger the failsafe.
SETPOINT_TIMEOUT_S = 1.0
#: Distance (m) at which takeoff/land count as done.
ARRIVAL_M = 0.05
#: A navigation estimate that moves this much farther in one tick than the vehicle can
#: (m) was reset (a GNSS jump, an estimator reset): a target held in the estimate's frame
#: moves with it, as PX4's position controller applies the estimator's reset deltas
#: (vehicle_local_position.delta_xy): the body stays where it is.
NAV_RESET_M = 1.0


def vec3(a: Sequence[float] | np.ndarray) -> tuple[float, float, float]:
    """A (3,) array as the wire's ``(x, y, z)`` tuple of floats."""
    x, y, z = (float(c) for c in np.asarray(a, dtype=float))
    return (x, y, z)


class SimVehicle:
    """One simulated robot, pure: time and randomness come in through :meth:`tick`.

    Attributes (read them, change them through the methods):
    ``vehicle_id``, ``team``, ``limits``, ``receiver``, ``ground`` (UGV: z = 0),
    ``position_enu_m`` / ``velocity_enu_m_s`` (TRUTH, (3,) arrays),
    ``fix`` (latest :class:`GnssFix`), ``nav_position_enu_m`` (what the vehicle
    believes: its :class:`~sim_vehicles.estimator.Estimator`'s position when it has one,
    else the fix), ``estimator`` (or None), ``home_enu_m``, ``setpoint_enu_m``, ``armed``,
    ``mode`` (:class:`Mode`), ``last_setpoint_t_s`` (None before the first),
    ``hold_enu_m`` (target in HOLD), ``failsafes`` (number of offboard-loss events).

    Offboard-loss failsafe: in OFFBOARD, when the newest setpoint is older than
    ``setpoint_timeout_s`` (PX4 COM_OF_LOSS_T, default 1 s), the vehicle
    switches to HOLD at its current navigation estimate (PX4 with
    COM_OBL_RC_ACT = Hold). Like PX4, OFFBOARD is only accepted while
    setpoints are fresh. A disarmed vehicle does not move (a disarmed UAV in
    the air is held in place: the simulator has no falling).
    """

    def __init__(self, vehicle_id: str, team: str, position_enu_m: Sequence[float],
                 limits: KinematicLimits, receiver: GnssReceiver, *, ground: bool = False,
                 setpoint_timeout_s: float = SETPOINT_TIMEOUT_S,
                 takeoff_alt_m: float | None = None,
                 estimator: EstimatorParams | None = None) -> None:
        self.vehicle_id = vehicle_id
        self.team = team
        self.limits = limits
        self.receiver = receiver
        self.ground = ground
        self.setpoint_timeout_s = float(setpoint_timeout_s)
        start = np.array(position_enu_m, dtype=float).reshape(3)
        if ground:
            start[2] = 0.0
        self.position_enu_m = start
        self.velocity_enu_m_s = np.zeros(3)
        self.fix = GnssFix(tuple(float(c) for c in start), receiver.fix_type,
                           receiver.satellites, receiver.hdop, SKY)
        self.home_enu_m = start.copy()
        self.takeoff_alt_m = float(start[2] if takeoff_alt_m is None else takeoff_alt_m)
        self.setpoint_enu_m = start.copy()
        self.hold_enu_m = start.copy()
        self.armed = False
        self.mode = Mode.HOLD
        self.last_setpoint_t_s: float | None = None
        self.failsafes = 0
        self.nav_resets = 0  # jumps of the navigation estimate the held target followed
        self.estimator = (Estimator(start, estimator, ground=ground) if estimator is not None
                          else None)

    @property
    def nav_position_enu_m(self) -> np.ndarray:
        """(3,) navigation estimate: the estimator's, else the latest GNSS fix (z = 0 on
        the ground)."""
        if self.estimator is not None:
            return self.estimator.position_enu_m.copy()
        p = np.array(self.fix.position_enu_m, dtype=float)
        if self.ground:
            p[2] = 0.0
        return p

    def estimator_status(self) -> EstimatorStatus | None:
        """The estimator's report on its GNSS aiding (None: navigating on the raw fix)."""
        return self.estimator.status() if self.estimator is not None else None

    def gps_glitch(self) -> bool:
        """MAVLink's ``ESTIMATOR_GPS_GLITCH``: the estimator rejects the fix, or the receiver
        flags a counterfeit (False without an estimator: nothing reports it)."""
        s = self.estimator_status()
        return s is not None and (s.gnss_rejected or self.fix.spoofing_state == gnss.STATE_DETECTED)

    def _flatten(self, p: np.ndarray) -> np.ndarray:
        p = np.array(p, dtype=float).reshape(3)
        if self.ground:
            p[2] = 0.0
        return p

    # Commands ---------------------------------------------------------------------------

    def set_setpoint(self, position_enu_m: Sequence[float], t_s: float) -> None:
        """Store an offboard setpoint (ENU m) received at mission time ``t_s``."""
        p = self._flatten(position_enu_m)
        if not np.all(np.isfinite(p)):
            raise ValueError(f"setpoint must be finite, got {p}")
        self.setpoint_enu_m = p
        self.last_setpoint_t_s = float(t_s)

    def rebase(self, jump_s: float) -> None:
        """The mission clock jumped by ``jump_s`` (a drill's clock adopted): shift the time
        of the last setpoint, so that a fresh one stays fresh."""
        if self.last_setpoint_t_s is not None:
            self.last_setpoint_t_s += float(jump_s)

    def setpoint_fresh(self, t_s: float) -> bool:
        return (self.last_setpoint_t_s is not None
                and t_s - self.last_setpoint_t_s <= self.setpoint_timeout_s)

    def arm(self) -> bool:
        """Arm (always accepted); a LANDED vehicle goes to HOLD on the ground."""
        self.armed = True
        if self.mode == Mode.LANDED:
            self.hold()
        return True

    def disarm(self) -> bool:
        self.armed = False
        self.velocity_enu_m_s = np.zeros(3)
        return True

    def hold(self) -> bool:
        """HOLD at the current navigation estimate."""
        self.mode = Mode.HOLD
        self.hold_enu_m = self.nav_position_enu_m
        return True

    def set_mode(self, mode: Mode | str, t_s: float) -> bool:
        """Switch mode; returns False when refused (OFFBOARD without fresh setpoints,
        TAKEOFF/LAND on a ground vehicle, unknown names)."""
        try:
            mode = Mode(mode)
        except ValueError:
            return False
        if mode == Mode.HOLD:
            return self.hold()
        if mode == Mode.OFFBOARD:
            if not self.setpoint_fresh(t_s):
                return False
            self.mode = Mode.OFFBOARD
            return True
        if self.ground:
            return False
        if mode == Mode.TAKEOFF:
            return self.takeoff(self.takeoff_alt_m)
        if mode == Mode.LAND:
            return self.land()
        return False

    def takeoff(self, altitude_m: float) -> bool:
        """Climb to ``altitude_m`` (ENU z) above the current x, y, then HOLD (UAV only)."""
        if self.ground or not self.armed:
            return False
        target = self.nav_position_enu_m
        target[2] = float(altitude_m)
        self.hold_enu_m = target
        self.mode = Mode.TAKEOFF
        return True

    def land(self) -> bool:
        """Descend to the ground (z = 0) at the current x, y, then LANDED and disarm (UAV only)."""
        if self.ground:
            return False
        target = self.nav_position_enu_m
        target[2] = 0.0
        self.hold_enu_m = target
        self.mode = Mode.LAND
        return True

    # Physics ----------------------------------------------------------------------------

    def target_enu_m(self) -> np.ndarray:
        """(3,) the position the controller is driving the navigation estimate to."""
        return self.setpoint_enu_m if self.mode == Mode.OFFBOARD else self.hold_enu_m

    def tick(self, t_s: float, dt_s: float, rng: np.random.Generator,
             counterfeit: Sequence[GnssSignal] = ()) -> None:
        """Advance by ``dt_s`` to mission time ``t_s``.

        Applies the offboard-loss failsafe at ``t_s``, drives the navigation
        estimate toward :meth:`target_enu_m` (armed only), integrates the
        truth, then takes a new GNSS fix of the new truth (``counterfeit``:
        the signals a spoofer puts on this vehicle's antenna now). With an
        estimator, the truth's acceleration plus accelerometer noise is dead-reckoned
        and the fix fused through its gate.
        """
        before = self.velocity_enu_m_s.copy()
        nav_before = self.nav_position_enu_m
        if self.mode == Mode.OFFBOARD and not self.setpoint_fresh(t_s):
            self.failsafes += 1
            self.hold()
        moving = self.armed and self.mode != Mode.LANDED
        if moving and dt_s > 0:
            nav = self.nav_position_enu_m
            accel = position_controller(nav, self.velocity_enu_m_s, self.target_enu_m(),
                                        self.limits)
            if self.ground:
                accel[2] = 0.0
            self.position_enu_m, self.velocity_enu_m_s = step(
                self.position_enu_m, self.velocity_enu_m_s, accel, self.limits, dt_s)
        else:
            self.velocity_enu_m_s = np.zeros(3)
        if self.ground:
            self.position_enu_m[2] = 0.0
            self.velocity_enu_m_s[2] = 0.0
        self.fix = self.receiver.measure(self.position_enu_m, t_s, rng, counterfeit)
        if self.estimator is not None and dt_s > 0:
            noise = self.estimator.params.accel_noise_m_s2
            accel = (self.velocity_enu_m_s - before) / dt_s + rng.normal(0.0, noise, 3)
            self.estimator.predict(accel, dt_s)
            self.estimator.fuse(np.array(self.fix.position_enu_m), self.receiver.noise_m, dt_s)
        self._follow_reset(nav_before, dt_s)
        self._finish_manoeuvre()

    def _follow_reset(self, nav_before: np.ndarray, dt_s: float) -> None:
        """A held target follows a jump of the navigation estimate (:data:`NAV_RESET_M`)."""
        jump = self.nav_position_enu_m - nav_before
        if float(np.linalg.norm(jump)) <= self.limits.max_speed_m_s * max(dt_s, 0.0) + NAV_RESET_M:
            return
        self.nav_resets += 1
        if self.mode in (Mode.HOLD, Mode.TAKEOFF, Mode.LAND, Mode.LANDED):
            self.hold_enu_m = self._flatten(self.hold_enu_m + jump)

    def _finish_manoeuvre(self) -> None:
        if self.mode not in (Mode.TAKEOFF, Mode.LAND):
            return
        if abs(self.nav_position_enu_m[2] - self.hold_enu_m[2]) > ARRIVAL_M:
            return
        if self.mode == Mode.TAKEOFF:
            self.mode = Mode.HOLD
        else:
            self.mode = Mode.LANDED
            self.disarm()
