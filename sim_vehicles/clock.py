"""Re-export of :class:`groundstation.clock.MissionClock` (its home), for older imports."""

from groundstation.clock import MissionClock

__all__ = ["MissionClock"]
