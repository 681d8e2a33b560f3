"""A drill's child and the drill (``drill/**``): the child's ready token, the drill's clock.

A process the drill starts with ``--t0-from-drill`` opens a :class:`DrillLink` on its
session: it subscribes to ``drill/clock`` at once and declares its liveliness token
``drill/ready/<role>/<name>`` when it is ready (:meth:`DrillLink.announce_ready`). The
drill fixes mission time 0 once every child's token is there and repeats its clock, so
that a child that subscribes late (a restarted planner) still hears it.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import zenoh

from groundstation.protocol import keys
from groundstation.protocol.drill import DrillClock
from groundstation.protocol.payload import PayloadError, decode
from groundstation.transport.zenoh_link import subscribe


class DrillLink:
    """One child's side of ``drill/**`` on ``session``: ``role`` (its security role) and
    ``name`` (its team, or an adversary's source name) make its ready key.

    The first :class:`DrillClock` heard whose speedup is ``speedup`` is kept
    (:attr:`t0_wall`); one of another speedup is refused and said once through ``say``.
    Thread-safe: the clock arrives on a Zenoh thread.
    """

    def __init__(self, session: Any, role: str, name: str, speedup: float,
                 say: Callable[[str], None] = print) -> None:
        self.session, self.speedup, self.say = session, float(speedup), say
        self.key = keys.ready_key(role, name)
        self.heard = threading.Event()
        self.t0_wall: float | None = None
        self.dropped = 0  # clocks that did not decode, or of another speedup
        self._lock = threading.Lock()
        self._taken = self._said = False
        self._token: Any = None
        self._sub = subscribe(session, keys.clock_key(), self._on_clock)

    def _on_clock(self, key: str, payload: bytes) -> None:
        try:
            clock = decode(DrillClock, payload)
        except PayloadError:
            with self._lock:
                self.dropped += 1
            return
        if clock.speedup != self.speedup or not clock.t0_wall_s > 0:
            with self._lock:
                self.dropped += 1
                said, self._said = self._said, True
            if not said:
                self.say(f"refusing the drill's clock (t0 {clock.t0_wall_s}, speedup "
                         f"{clock.speedup}): this process runs at speedup {self.speedup}")
            return
        with self._lock:
            if self.t0_wall is None:
                self.t0_wall = clock.t0_wall_s
        self.heard.set()

    def announce_ready(self) -> None:
        """Declare the ready token (once)."""
        with self._lock:
            if self._token is not None:
                return
            self._token = self.session.liveliness().declare_token(self.key)

    @property
    def announced(self) -> bool:
        return self._token is not None

    def wait(self, timeout_s: float | None = None) -> float | None:
        """The drill's t0 (Unix s) once heard, waiting up to ``timeout_s``; None before."""
        self.heard.wait(timeout_s)
        return self.t0_wall

    def take(self) -> float | None:
        """The drill's t0 the first time it is asked for after it was heard, else None (for
        a loop that adopts it on its own thread)."""
        with self._lock:
            if self.t0_wall is None or self._taken:
                return None
            self._taken = True
            return self.t0_wall

    def close(self) -> None:
        """Undeclare the token and the subscription (the session stays open); idempotent."""
        for entity in (self._token, self._sub):
            if entity is None:
                continue
            try:
                entity.undeclare()
            except zenoh.ZError:
                pass  # the session was closed first
        self._token = self._sub = None
