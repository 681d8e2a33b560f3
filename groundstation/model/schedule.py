"""Who plays which update (team schedules) and when attacks are in force (attack specs)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

from groundstation.model.attacks import AttackKind, TargetShape, attack_model

WORST: Literal["worst"] = "worst"


@dataclass(frozen=True)
class TeamSchedule:
    """A team plays every ``period`` slots from 0-based slot ``offset`` on."""

    period: int
    offset: int = 0

    def __post_init__(self) -> None:
        if self.period < 1 or self.offset < 0:
            raise ValueError(f"schedule needs period >= 1 and offset >= 0, got {self.period}, "
                             f"{self.offset}")

    def plays_in(self, slot: int) -> bool:
        """True if the team plays in 0-based update slot ``slot``."""
        return slot >= self.offset and (slot - self.offset) % self.period == 0


def round_slots(schedules: Sequence[TeamSchedule]) -> int:
    """Slots in which every team plays once: the lcm of the periods."""
    return math.lcm(*(s.period for s in schedules))


def playing_team(schedules: Sequence[TeamSchedule], k: int) -> int | None:
    """Index of the team that plays 1-based update ``k``, or None for an idle slot."""
    for i, s in enumerate(schedules):
        if s.plays_in(k - 1):
            return i
    return None


def shared_slot(schedules: Sequence[TeamSchedule]) -> tuple[int, tuple[int, ...]] | None:
    """The first 0-based slot in which two or more teams would play, with those teams."""
    horizon = round_slots(schedules) + max(s.offset for s in schedules)
    for slot in range(horizon):
        playing = tuple(i for i, s in enumerate(schedules) if s.plays_in(slot))
        if len(playing) > 1:
            return slot, playing
    return None


def attack_window(start_update: int, duration_updates: int | None, k: int) -> bool:
    """True if an attack from ``start_update`` lasting ``duration_updates`` (None: to the
    end) is in force during 1-based update ``k``."""
    if k < start_update:
        return False
    return duration_updates is None or k < start_update + duration_updates


Target = int | tuple[int, int] | Literal["worst"]


@dataclass(frozen=True)
class AttackSpec:
    """An attack as asked for: kind, first update (1-based), duration (None: to the end) and
    target: vehicle index (gps, dos), index pair (jam) or ``"worst"`` (the paper's choice)."""

    kind: AttackKind
    start_update: int
    duration_updates: int | None = None
    target: Target = WORST

    def __post_init__(self) -> None:
        object.__setattr__(self, "kind", attack_model(self.kind).kind)
        if self.start_update < 1:
            raise ValueError(f"attack start_update must be >= 1, got {self.start_update}")
        if self.duration_updates is not None and self.duration_updates < 1:
            raise ValueError(f"attack duration_updates must be >= 1 or None, got "
                             f"{self.duration_updates}")
        t = self.target
        if t == WORST:
            return
        if attack_model(self.kind).target is TargetShape.LINK:
            ok, want = (isinstance(t, tuple) and len(t) == 2 and t[0] != t[1]
                        and min(t) >= 0), "two vehicle indices"
        else:
            ok, want = isinstance(t, int) and not isinstance(t, bool) and t >= 0, "a vehicle index"
        if not ok:
            raise ValueError(f"{self.kind} attack target must be 'worst' or {want}, got {t!r}")

    def active_at(self, k: int) -> bool:
        """True during 1-based update ``k``."""
        return attack_window(self.start_update, self.duration_updates, k)
