"""The alert filter: a planner's findings (what a detector saw) raised once, cleared once, and only
what lasts (no I/O; used by :class:`groundstation.planner.defence.Watch`)."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

from groundstation.protocol import picture
from groundstation.protocol.vocab import AlertKind, Vec3

#: Mission seconds a finding must be seen in every scan before it is raised, and not seen
#: (where it could be judged) before it is cleared.
CONFIRM_S = 0.6
CLEAR_S = 2.0


@dataclass(frozen=True)
class Finding:
    """One detection: its ``kind``, ``targets`` (a vehicle, or the two ends of a link),
    the detector's ``evidence`` (finite numbers: they go on the wire) and one line of
    ``text``; a spoofed vehicle carries the position its radio ranges give
    (``estimate_enu_m``) and that estimate's expected error (``estimate_spread_m``, inf
    with fewer than 3 ranges); a robot of a team spoofed as a whole carries the team's common
    offset instead (``offset_enu_m``: its fixes minus where the cross-team ranges put them),
    and is planned shifted back, not frozen."""

    kind: AlertKind
    targets: tuple[str, ...]
    evidence: dict[str, float] = field(default_factory=dict)
    text: str = ""
    estimate_enu_m: Vec3 | None = None
    estimate_spread_m: float = float("inf")
    offset_enu_m: Vec3 | None = None

    @property
    def key(self) -> tuple[AlertKind, tuple[str, ...]]:
        """What is detected, regardless of the numbers: raised once, cleared once (a robot's
        own lie and its team's common offset are one spoof of it)."""
        return self.kind, self.targets



class Confirmer:
    """Raise once, clear once, and only what lasts. A finding is pending from the first scan
    that sees it; each later scan that could judge it is a hit or a miss, and one that could
    not (a vehicle moving too fast, a table too old) is neither. It is raised once its hits
    span ``confirm_s`` mission seconds, are at least three and at least twice its misses
    (noisy radios miss a weak lie now and then; a race between a table and a late fix gives
    a few hits and then misses); dropped when misses outnumber hits or nothing hit it for
    ``clear_s``; cleared when the scans that could judge it have not seen it for
    ``clear_s``. ``since`` holds the update each active finding was raised for."""

    def __init__(self, confirm_s: float = CONFIRM_S, clear_s: float = CLEAR_S) -> None:
        self.confirm_s, self.clear_s = confirm_s, clear_s
        self.active: dict[tuple[AlertKind, tuple[str, ...]], Finding] = {}
        self.since: dict[tuple[AlertKind, tuple[str, ...]], int] = {}
        #: first and last hit, hits, misses, the latest finding
        self.pending: dict[tuple[AlertKind, tuple[str, ...]],
                           tuple[float, float, int, int, Finding]] = {}
        self.absent: dict[tuple[AlertKind, tuple[str, ...]], float] = {}

    def update(self, findings: Iterable[Finding], t_s: float, k: int,
               judged: Callable[[Finding], bool]) -> tuple[list[Finding], list[Finding]]:
        """One scan at mission time ``t_s`` for update ``k``; ``judged(f)`` whether this
        scan could have seen ``f``. Returns (newly raised, cleared)."""
        now = {f.key: f for f in findings}
        raised, cleared = [], []
        for key, f in now.items():
            self.absent.pop(key, None)
            if key in self.active:
                self.active[key] = f
                continue
            first, last, hits, misses, _ = self.pending.get(key, (t_s, t_s, 0, 0, f))
            if t_s - last > self.clear_s:  # an old pending: start afresh
                first, hits, misses = t_s, 0, 0
            self.pending[key] = (first, t_s, hits + 1, misses, f)
        for key, (first, last, hits, misses, f) in list(self.pending.items()):
            if key not in now and judged(f):
                misses += 1
                self.pending[key] = (first, last, hits, misses, f)
            if misses > hits or t_s - last > self.clear_s:
                del self.pending[key]
            elif last - first >= self.confirm_s - 1e-9 and hits >= 3 and hits >= 2 * misses:
                self.active[key], self.since[key] = f, k
                del self.pending[key]
                raised.append(f)
        for key, f in list(self.active.items()):
            if key in now or not judged(f):
                continue
            gone_since = self.absent.setdefault(key, t_s)
            if t_s - gone_since >= self.clear_s:
                del self.active[key], self.absent[key]
                cleared.append(f)
        return raised, cleared


def alert_message(team: str, t_s: float, k: int, f: Finding, active: bool,
                  since: int) -> picture.Alert:
    """The ``Alert`` payload of ``f`` raised (``active``) or cleared at update ``k``: a
    clearance names the update it was raised for (``since``) instead of the evidence."""
    text = f.text if active else (f"{f.kind} of {'-'.join(f.targets)} no longer detected "
                                  f"(raised at k={since})")
    evidence = dict(f.evidence) if active else {"raised_update": float(since)}
    return picture.Alert(team, t_s, k, f.kind, f.targets, active, evidence, text)
