"""Mission clock: mission seconds = speedup * (Unix seconds - t0), one clock for every drill process."""

from __future__ import annotations

import time
from collections.abc import Callable

from groundstation.protocol.flags import MAX_SPEEDUP, check

__all__ = ["MAX_SPEEDUP", "PENDING_T0_LEAD_S", "MissionClock", "check_speedup"]

#: Wall seconds ahead of start-up where mission time 0 lies for a drill's child until it
#: adopts the drill's clock (``--t0-from-drill``): its mission time is then far below any
#: game time, so nothing of the game starts before the drill has fixed mission time 0.
PENDING_T0_LEAD_S = 3600.0


def check_speedup(speedup: float) -> float:
    """``speedup`` as a float if it is in (0, MAX_SPEEDUP]; ValueError naming the flag otherwise.

    The one rule for every process of a drill (simulators, planners, drill, adversaries).
    """
    return float(check("--speedup", speedup))


class MissionClock:
    """Mission time scaled from a wall clock, like ArduPilot SITL's ``--speedup``.

    Every process of a drill builds one with the same ``speedup`` and ``t0_wall``
    (the Unix time of mission time 0, passed as ``--t0-wall``), so their mission
    clocks agree across processes and, with NTP-synchronised hosts, across machines.
    Mission time is negative before ``t0_wall``.

    Parameters
    ----------
    speedup : float
        Mission seconds per wall second (> 0).
    t0_wall : float or None
        Wall time (on ``wall``'s scale; Unix seconds by default) of mission time 0;
        None: now.
    wall : callable
        Wall clock in seconds (default ``time.time``, Unix seconds; tests inject a
        fake). A step of the system clock steps the mission clock with it.
    sleep : callable
        Sleeps wall seconds (default ``time.sleep``).
    """

    def __init__(self, speedup: float = 1.0, t0_wall: float | None = None,
                 wall: Callable[[], float] = time.time,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        speedup = check_speedup(speedup)
        if t0_wall is not None and not abs(float(t0_wall)) < float("inf"):
            raise ValueError(f"t0_wall must be finite, got {t0_wall}")
        self.speedup = float(speedup)
        self._wall = wall
        self._sleep = sleep
        self.t0_wall = wall() if t0_wall is None else float(t0_wall)

    def adopt(self, t0_wall: float) -> float:
        """Take ``t0_wall`` as mission time 0 from now on (a drill's clock); returns the jump
        of the mission time, mission seconds (positive: forward)."""
        t0_wall = float(t0_wall)
        if not abs(t0_wall) < float("inf"):
            raise ValueError(f"t0_wall must be finite, got {t0_wall}")
        jump_s = (self.t0_wall - t0_wall) * self.speedup
        self.t0_wall = t0_wall
        return jump_s

    def now_s(self) -> float:
        """Mission seconds since t0."""
        return (self._wall() - self.t0_wall) * self.speedup

    def wall_at(self, mission_t_s: float) -> float:
        """Wall time at which the mission clock reads ``mission_t_s``."""
        return self.t0_wall + mission_t_s / self.speedup

    def sleep_until(self, mission_t_s: float) -> float:
        """Sleep until mission time ``mission_t_s`` (no-op if past); returns ``now_s()``."""
        delay = self.wall_at(mission_t_s) - self._wall()
        if delay > 0:
            self._sleep(delay)
        return self.now_s()
