"""A drill's start: wait until every child has announced itself ready, then fix mission time 0.

Each child is started with ``--t0-from-drill`` and declares its liveliness token
``drill/ready/<role>/<name>`` once it is ready (a simulator after its first tick, a planner
once it hears every own vehicle, an adversary once it hears every TRUE position). The drill
waits for all of them (:func:`wait_ready`), fixes mission time 0 a short margin ahead and
publishes it on ``drill/clock`` again and again (:class:`ClockBeacon`), so that a child that
subscribes late, a restarted planner, adopts it too.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import zenoh

from groundstation.drill.supervise import Child
from groundstation.protocol import keys
from groundstation.protocol.drill import DrillClock
from groundstation.protocol.payload import encode

#: Wall seconds every child gets to announce itself ready, and more per robot of the mission
#: (a planner of a 100 + 100 swarm opens a socket per UAV and compiles a bigger SDP).
READY_TIMEOUT_S = 60.0
READY_TIMEOUT_S_PER_ROBOT = 0.1
#: Wall seconds from "every child ready" to mission time 0: each child hears the clock and
#: adopts it (a planner at once, a simulator at its next tick, tens of milliseconds), and the
#: planners' setpoint streams run long enough for a vehicle to accept OFFBOARD before the
#: game (with 1 s at speedup 3 and 20% C2 loss, a UAV refused it for over 2 s).
CLOCK_MARGIN_S = 1.5
#: Wall seconds between two publications of the clock (a restarted planner waits at most this).
CLOCK_PERIOD_S = 0.2


def ready_timeout_for(robots: int, timeout_s: float | None) -> float:
    """``--ready-timeout``, or :data:`READY_TIMEOUT_S` plus the allowance per robot."""
    return timeout_s if timeout_s is not None else READY_TIMEOUT_S + READY_TIMEOUT_S_PER_ROBOT * robots


def fix_t0(now_wall_s: float, launched_wall_s: float, warmup_s: float | None) -> float:
    """Mission time 0 (Unix s) once every child is ready at ``now_wall_s``: the margin
    ahead, and never before ``launched_wall_s + warmup_s`` (``--warmup``, a minimum)."""
    t0 = now_wall_s + CLOCK_MARGIN_S
    return max(t0, launched_wall_s + warmup_s) if warmup_s is not None else t0


class ReadyBoard:
    """The ready tokens on ``drill/ready/*/*`` (a liveliness subscriber with history): when
    each key was first seen, wall seconds of ``wall``. Thread-safe."""

    def __init__(self, session: Any, wall: Callable[[], float] = time.monotonic) -> None:
        self.wall = wall
        self._lock = threading.Lock()
        self._seen: dict[str, float] = {}
        self._sub = session.liveliness().declare_subscriber(keys.ready_tokens(), self._on_token,
                                                            history=True)

    def _on_token(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            with self._lock:
                self._seen.setdefault(str(sample.key_expr), self.wall())

    def seen_at(self, key: str) -> float | None:
        with self._lock:
            return self._seen.get(key)

    def close(self) -> None:
        try:
            self._sub.undeclare()
        except zenoh.ZError:
            pass  # the session was closed first


@dataclass(frozen=True)
class Readiness:
    """How the children got ready: wall seconds from launch per child (``ready_s``), or
    ``failure``: one line naming the child (or children) and the log; ``interrupted``."""

    ready_s: dict[str, float] = field(default_factory=dict)
    failure: str | None = None
    interrupted: bool = False


def wait_ready(children: Sequence[Child], board: ReadyBoard, timeout_s: float,
               stop: threading.Event, launched: float, poll_s: float = 0.05) -> Readiness:
    """Wait until every child's ready token is seen (``launched``: the board's wall time at
    launch). A child that exits meanwhile (ready or not) fails at once; one that is not
    ready after ``timeout_s`` fails then."""
    ready_s: dict[str, float] = {}
    deadline = launched + timeout_s
    while True:
        for c in children:
            at = board.seen_at(c.ready_key) if c.ready_key else None
            if at is not None:
                ready_s.setdefault(c.name, at - launched)
            if (code := c.poll()) is not None:
                when = "before every process was" if c.name in ready_s else "before it was"
                return Readiness(ready_s, f"{c.name} exited with code {code} {when} ready "
                                          f"(log {c.log})")
        if len(ready_s) == len(children):
            return Readiness(ready_s)
        if stop.is_set():
            return Readiness(ready_s, interrupted=True)
        if board.wall() >= deadline:
            late = [f"{c.name} (log {c.log})" for c in children if c.name not in ready_s]
            return Readiness(ready_s, f"not ready after {timeout_s:g} s: {', '.join(late)}")
        stop.wait(poll_s)


class ClockBeacon:
    """Publishes the drill's clock on ``drill/clock``: :meth:`tick` every loop of the drill,
    which puts it at once and then every :data:`CLOCK_PERIOD_S` wall seconds."""

    def __init__(self, session: Any, t0_wall_s: float, speedup: float,
                 wall: Callable[[], float] = time.monotonic) -> None:
        self.wall = wall
        self.payload = encode(DrillClock(t0_wall_s, speedup))
        self._pub = session.declare_publisher(keys.clock_key())
        self._next = -float("inf")
        self.sent = 0

    def tick(self) -> None:
        now = self.wall()
        if now >= self._next:
            self._pub.put(self.payload)
            self.sent += 1
            self._next = now + CLOCK_PERIOD_S

    def close(self) -> None:
        try:
            self._pub.undeclare()
        except zenoh.ZError:
            pass
