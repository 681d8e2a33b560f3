"""Payload of a drill's start ``drill/**``: the mission clock it fixes for its children (pure).

Each child of a drill started with ``--t0-from-drill`` declares the liveliness token
``drill/ready/<role>/<name>`` once it is ready; when every child is, the drill fixes
mission time 0 a little ahead and publishes it as a :class:`DrillClock` on
``drill/clock``, again and again, so that a child that subscribes late adopts it too.
"""

from __future__ import annotations

from dataclasses import dataclass

from groundstation.protocol import keys
from groundstation.protocol.payload import NUM, register


@dataclass(frozen=True)
class DrillClock:
    """The mission clock of a drill (`drill/clock`), fixed once every child was ready.

    `t0_wall_s` is the Unix time of mission time 0 (mission t = (Unix t - t0_wall_s) x
    `speedup`); `speedup` mission seconds per wall second, the drill's `--speedup`. A
    child adopts the first clock it hears whose speedup is its own.
    """

    t0_wall_s: float
    speedup: float

    KIND = "clock"


register(DrillClock, {"t0_wall_s": NUM, "speedup": NUM}, key=keys.clock_key())
