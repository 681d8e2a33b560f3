"""A simulator started by a drill (``--t0-from-drill``): its ready token, the drill's clock."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from groundstation.protocol.clock import MissionClock
from groundstation.transport.drill_link import DrillLink


class DrillStart:
    """Announce the process ready and adopt the drill's clock, both on the tick thread.

    Until the drill's clock is heard the process runs on a provisional one (mission time 0
    an hour ahead, :data:`~groundstation.protocol.clock.PENDING_T0_LEAD_S`). :meth:`tick`,
    called after every tick, declares the ready token once ``ready()`` holds and adopts the
    clock once heard: ``rebase(jump_s)`` then shifts what the process keeps in mission time.
    """

    def __init__(self, session: Any, role: str, name: str, clock: MissionClock, prog: str,
                 ready: Callable[[], bool], rebase: Callable[[float], None]) -> None:
        self.clock, self.prog, self._ready, self._rebase = clock, prog, ready, rebase
        self.link = DrillLink(session, role, name, clock.speedup, say=self.say)
        self.pending = True  # until the drill's clock is adopted

    def say(self, text: str) -> None:
        print(f"{self.prog}: {text}", flush=True)

    def adopt(self) -> float:
        """Adopt the drill's clock if it was heard since; returns the jump (0.0 otherwise)."""
        t0 = self.link.take()
        if t0 is None:
            return 0.0
        jump_s = self.clock.adopt(t0)
        self._rebase(jump_s)
        self.pending = False
        self.say(f"mission clock from the drill: t0 {t0:.3f} (mission t = "
                 f"{self.clock.now_s():.2f} s)")
        return jump_s

    def announce(self) -> None:
        """Declare the ready token once ``ready()`` holds."""
        if not self.link.announced and self._ready():
            self.link.announce_ready()
            self.say(f"ready, announced on {self.link.key}")

    def close(self) -> None:
        self.link.close()
