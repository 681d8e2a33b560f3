"""Own vehicles whose fix no vehicle can have, or that jumped as no vehicle moves: named as
spoofed, planned where they are (no I/O).

A fix outside the mission's box or not finite (:mod:`groundstation.planner.plausible`) is
no position at all: a receiver captured by a counterfeit far away, or a broken one. The
vehicle itself is still there, and its radio still hears its neighbours. So instead of
dropping it from the plan (its neighbours would plan as if it had gone, while it holds
where it is, in the true network), the planner keeps it frozen (no setpoints: it falls to
HOLD and holds) where its radio ranges put it, multilaterated from its neighbours' fixes
(at its last believable fix while fewer than 3 ranges are on the law's slope: until its
offboard loss, it drove on its lie), with the neighbour table it reports now, and raises a
spoofing alert naming it, cleared once its fixes have been believable again for
``CLEAR_S``. Its own links judge no one (they range from a place its fix does not say).

A fix that jumped farther from where the previous fix and the vehicle's inertial velocity
put it than any motion explains (:data:`JUMP_M` plus what the vehicle's acceleration may
add between the two) is a counterfeit taking over, or flipping between lies: the vehicle
is treated the same way at once, without waiting for its ranges to disagree (a lie that
comes and goes never lasts long enough for them). It is believed again only once its fix
has agreed with where its radio ranges put it (within :data:`JUMP_M`) for ``CLEAR_S``: the
lie that stays after a jump is still a lie. A vehicle whose own estimator rejects its fix (a
PX4-like vehicle's ESTIMATOR_STATUS ``ESTIMATOR_GPS_GLITCH``: its innovation gate, or its
receiver's spoofing flag) is treated the same way, and is not believed again while the
flag stands: it navigates on dead reckoning, and resets to the lie once its estimator gives
up rejecting it. A vehicle stamps its fixes on its own clock
(``Track.extra`` ``time_s``; else the receive times are used) and fixes further apart than
:data:`JUMP_WINDOW_S` are not compared.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import replace

import numpy as np

from groundstation.believed import Observed
from groundstation.model.spec import GameSpec
from groundstation.model.spoof_detection import law_range, multilaterate
from groundstation.planner.alerts import CLEAR_S, Finding
from groundstation.planner.plausible import Bounds, finite, screen
from groundstation.protocol.vocab import AlertKind
from groundstation.transport.team_link import Track

log = logging.getLogger(__name__)

#: Metres a fix may land from where its predecessor and the inertial velocity put it: GNSS
#: noise is centimetres, and a vehicle's estimator resets on a jump of this size
#: (sim_vehicles.vehicle.NAV_RESET_M).
JUMP_M = 1.0
#: Mission seconds beyond which two fixes are not compared (the velocity, sampled at both
#: ends, says too little about the path between).
JUMP_WINDOW_S = 1.0


class Untrusted:
    """The last believable track of each own vehicle, and which ones lie now."""

    def __init__(self, bounds: Bounds, max_accel_m_s2: float = 2.0, speedup: float = 1.0) -> None:
        self.bounds = bounds
        self.max_accel_m_s2, self.speedup = max_accel_m_s2, speedup
        self.prev: dict[str, tuple[float, np.ndarray, np.ndarray]] = {}  # time, fix, velocity
        self.jumped: set[str] = set()  # lying because a fix jumped (released by the ranges)
        self.last: dict[str, Track] = {}
        self.lying: dict[str, str] = {}  # vehicle -> why its fix is no position
        self.believed_since: dict[str, float] = {}  # mission s a lying vehicle was believed again
        self.alerted: set[str] = set()
        self.published: set = set()  # (kind, targets) alerted by either and not cleared
        self.where: dict[str, tuple[float, float, float]] = {}  # radio estimate of a liar

    def screen(self, tracks: dict[str, Track], t_s: float) -> tuple[dict[str, Track], list[str]]:
        """Each track screened; a vehicle whose fix is no position stands in at its last
        believable fix (with its current neighbour table and mode). Returns the tracks
        and one line per refusal."""
        out, refused = {}, []
        for v, tr in tracks.items():
            kept, why = screen(tr, self.bounds)
            if why is not None:
                refused.append(f"{v}: implausible telemetry {'ignored' if kept is None else 'cleaned'}: "
                               f"{why}")
            jump = (self._jump(v, kept) or self._rejected(kept)) if kept is not None else None
            if jump is not None:  # a detection (its alert names it), not a refused value
                if v not in self.jumped:
                    log.info("%s: its fix %s", v, jump)
                self.lying[v] = jump
                self.jumped.add(v)
                self.believed_since.pop(v, None)
            self._note(v, kept)
            if kept is not None and v in self.jumped:
                if self._agrees(v, kept) and self._rejected(kept) is None:
                    self.believed_since.setdefault(v, t_s)
                else:
                    self.believed_since.pop(v, None)
                out[v] = self._stand_in(v, kept)
                continue
            if kept is not None:
                out[v] = kept
                self.last[v] = kept
                if v in self.lying:
                    self.believed_since.setdefault(v, t_s)
                continue
            if v in self.last and "position" in (why or ""):
                self.lying[v] = why or ""
                self.jumped.discard(v)
                self.believed_since.pop(v, None)
                out[v] = self._stand_in(v, tr)
        return out, refused

    def _stand_in(self, v: str, tr: Track) -> Track:
        """``v`` at its last believable fix, with the table, mode and time of ``tr``."""
        table = {k: float(q) for k, q in tr.neighbours.items()
                 if k in self.bounds.vehicles and finite((q,)) and 0.0 <= q <= 1.0}
        return replace(self.last[v], neighbours=table, mode=tr.mode, armed=tr.armed,
                       received_s=tr.received_s, velocity_enu_m_s=(0.0, 0.0, 0.0))

    def _time_s(self, tr: Track) -> float:
        t = tr.extra.get("time_s", tr.extra.get("t_s")) if tr.extra else None
        return float(t) if t is not None and finite((t,)) else tr.received_s * self.speedup

    def _jump(self, v: str, tr: Track) -> str | None:
        """Why ``tr``'s fix jumped unlike ``v``'s inertial motion since its previous fix, or
        None (no previous fix of ``v`` within :data:`JUMP_WINDOW_S`, or no jump)."""
        prev = self.prev.get(v)
        if prev is None or v not in self.last:
            return None
        dt = self._time_s(tr) - prev[0]
        if not 0.0 < dt <= JUMP_WINDOW_S:
            return None
        vel = np.array(tr.velocity_enu_m_s, dtype=float)
        expected = prev[1] + 0.5 * (prev[2] + vel) * dt
        off = float(np.linalg.norm(np.array(tr.position_enu_m, dtype=float) - expected))
        allowed = JUMP_M + 0.5 * self.max_accel_m_s2 * dt**2
        return (f"jumped {off:.1f} m in {dt:.2f} s unlike its inertial motion "
                f"(at most {allowed:.1f} m)") if off > allowed else None

    @staticmethod
    def _rejected(tr: Track) -> str | None:
        """Why the vehicle's own estimator rejects its GNSS fix (MAVLink ESTIMATOR_STATUS
        with ``ESTIMATOR_GPS_GLITCH``: its innovation gate, or its receiver's spoofing flag),
        or None; a vehicle that sends no estimator status says nothing either way."""
        extra = tr.extra or {}
        if extra.get("gps_glitch", 0.0) < 0.5:
            return None
        ratio = extra.get("pos_horiz_ratio", 0.0)
        return f"is rejected by its own estimator (GPS glitch, innovation test ratio {ratio:.1f})"

    def _note(self, v: str, tr: Track | None) -> None:
        if tr is None:
            return
        t = self._time_s(tr)
        if v in self.prev and self.prev[v][0] == t:
            return
        self.prev[v] = (t, np.array(tr.position_enu_m, dtype=float),
                        np.array(tr.velocity_enu_m_s, dtype=float))

    def _agrees(self, v: str, tr: Track) -> bool:
        """Whether ``v``'s fix lies within :data:`JUMP_M` of where its ranges put it."""
        where = self.where.get(v)
        return where is not None and float(np.linalg.norm(
            np.array(tr.position_enu_m, dtype=float) - np.array(where))) <= JUMP_M

    held = property(lambda self: self.in_force())  # the findings in force

    def in_force(self) -> list[Finding]:
        """A spoofing finding per lying vehicle, frozen at its last believable fix."""
        return [self._finding(v) for v in self.lying]

    def changes(self, t_s: float) -> tuple[list[Finding], list[Finding]]:
        """(to raise, to clear) now: each lying vehicle once, cleared once it has been
        believed again for :data:`CLEAR_S`; each returned once."""
        cleared = [v for v, since in self.believed_since.items() if t_s - since >= CLEAR_S]
        gone = [self._finding(v) for v in cleared]
        for v in cleared:
            del self.lying[v], self.believed_since[v]
            self.alerted.discard(v)
            if v in self.jumped:  # believed again: its fix is where its ranges put it
                self.jumped.discard(v)
                self.where.pop(v, None)
        new = [f for f in self.in_force() if f.targets[0] not in self.alerted]
        self.alerted |= {f.targets[0] for f in new}
        return new, gone

    def locate(self, spec: GameSpec, observed: Mapping[str, Observed]) -> None:
        """Multilaterate each lying vehicle from its ranges on the law's slope (quality
        within (0.05, 0.95)) to its neighbours' observed positions; 3 or more are needed."""
        ids, team = spec.vehicle_ids, spec.team_array
        for v in self.lying:
            if v not in observed:
                continue
            i, mine = ids.index(v), observed[v]
            anchors, qualities, js = [], [], []
            for u, q in mine.neighbours.items():
                if u in observed and u not in self.lying and u in ids and 0.05 < q < 0.95:
                    anchors.append(observed[u].position_enu_m)
                    qualities.append(q)
                    js.append(ids.index(u))
            if len(js) < 3:
                self.where.pop(v, None)
                continue
            r = np.array([law_range(q, spec.links.same_team if team[i] == team[j]
                                    else spec.links.cross_team) for q, j in zip(qualities, js,
                                                                                 strict=True)])
            x0 = np.array(self.last[v].position_enu_m)
            x = multilaterate(np.array(anchors), r, x0)
            self.where[v] = (float(x[0]), float(x[1]), float(x0[2]) if abs(x0[2]) < 1e-9
                             else float(x[2]))  # a ground robot stays on the ground

    def merged(self, spec: GameSpec, observed: Mapping[str, Observed], active: list[Finding],
               raised: list[Finding], cleared: list[Finding],
               t_s: float) -> tuple[list[Finding], list[Finding], list[Finding]]:
        """The Watch's (findings in force, raised, cleared) with these (each liar located
        first: :meth:`locate`): one alert per (kind, targets) whoever found it, the Watch's
        finding preferred."""
        self.locate(spec, observed)
        new, gone = self.changes(t_s)
        keys = {f.key for f in active}
        held = [f for f in self.in_force() if f.key not in keys]
        held_keys = {f.key for f in self.in_force()}
        raised = [f for f in raised if f.key not in held_keys or f.key not in self.published]
        raised += [f for f in new if f.key not in keys and f.key not in self.published]
        cleared = [f for f in cleared if f.key not in held_keys]
        cleared += [f for f in gone if f.key not in keys]
        self.published |= {f.key for f in raised}
        self.published -= {f.key for f in cleared}
        return active + held, raised, cleared

    def _finding(self, v: str) -> Finding:
        where = self.where.get(v, self.last[v].position_enu_m)
        why = self.lying.get(v, "believable again")
        said = f"{v}'s fix {why}" if v in self.jumped else f"{v}'s fix is no position ({why})"
        return Finding(AlertKind.SPOOFING, (v,), {"jumped" if v in self.jumped else "implausible": 1.0},
                       f"{said}: frozen where its radio ranges put it", tuple(where), 0.0)
