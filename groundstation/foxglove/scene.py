"""The live scene of a drill or a planner's picture, fed Zenoh samples (no I/O).

A :class:`SceneModel` keeps the latest track (BELIEVED position, neighbour table) and truth
(TRUE position, drills only) of every robot, the alerts in force and what the adversary
reports doing, and builds a :class:`Frame` from them: robots, links weighted by the link
law on the believed positions, marks (spoofed, flooded, jammed) and lambda_2 believed and
true. :meth:`SceneModel.messages` renders a frame as Foxglove messages
(:mod:`groundstation.foxglove.render`). Thread-safe: Zenoh callbacks call :meth:`feed`
while a ticker calls :meth:`messages`.
"""

from __future__ import annotations

import threading
import time
from collections import Counter
from collections.abc import Callable
from typing import Any

import numpy as np

from groundstation.attack_kinds import by_action, by_alert, effects
from groundstation.believed import Observed, assemble, removed_by_alerts
from groundstation.foxglove.frame import Frame, LinkView, LogLine, RobotView
from groundstation.mission import Mission
from groundstation.model.attacks import TargetShape
from groundstation.model.faults import Faults
from groundstation.model.silence_detection import silent_weight
from groundstation.protocol import keys
from groundstation.protocol.checks import Refusals, screened
from groundstation.protocol.picture import Alert, PictureTrack, PlanRecord
from groundstation.protocol.sim import AdversaryReport, Truth

#: Links whose weight is at most this are not drawn.
MIN_DRAWN_WEIGHT = 0.05
#: Log levels :meth:`SceneModel.log` accepts (Foxglove's ``LogLevel`` names, lower case).
LEVELS = ("debug", "info", "warning", "error", "fatal")
#: Pending log lines kept between two frames (the oldest are dropped first, counted).
MAX_PENDING_LOGS = 1000


def _pair(a: str, b: str) -> tuple[str, str]:
    return (a, b) if a <= b else (b, a)


class SceneModel:
    """The scene of a mission, fed Zenoh samples.

    Parameters
    ----------
    mission : Mission
        The mission: vehicles, teams, link law, geodetic origin.

    Attributes
    ----------
    malformed : collections.Counter
        Samples that did not decode, by key space (``picture``, ``sim``); never raised.
    """

    def __init__(self, mission: Mission, *, stale_s: float = 3.0,
                 wall: Callable[[], float] = time.monotonic) -> None:
        self.mission = mission
        self.stale_s, self.wall = stale_s, wall  # an adversary silent this long has stopped
        self.spec = mission.game_spec()
        self.ids = self.spec.vehicle_ids
        self.index = {v: i for i, v in enumerate(self.ids)}
        self.team_of = dict(zip(self.ids, self.spec.team_of, strict=True))
        self.team_number = {t.name: i for i, t in enumerate(mission.teams)}
        self._fade = silent_weight(mission.radio.quality_noise)
        self.lock = threading.Lock()
        self.tracks: dict[str, PictureTrack] = {}
        self.truth: dict[str, Truth] = {}
        self.alerts: dict[tuple[str, str, tuple[str, ...]], Alert] = {}
        self.adversary: dict[str, AdversaryReport] = {}
        self.adversary_seen: dict[str, float] = {}  # source -> wall time of its last report
        self.plans: dict[str, PlanRecord] = {}
        self.malformed: Counter[str] = Counter()
        self.box = mission.box()
        self.refusals = Refusals("foxglove scene")
        self.logs_dropped = 0
        self._logs: list[LogLine] = []
        self._t_s = 0.0

    # -- input ---------------------------------------------------------------------------
    def feed(self, key: str, payload: bytes) -> None:
        """Take one Zenoh sample (any key; the ones the scene does not show are ignored).

        Malformed payloads, payloads that are not what their key may carry or say what no
        vehicle of the mission can (:func:`~groundstation.protocol.checks.check`; by reason
        in :attr:`refusals`) and vehicles outside the mission are counted in
        :attr:`malformed` by key space, never raised.
        """
        parts = key.split("/")
        kind: Any = None
        if parts[0] == keys.PICTURE and len(parts) == 4 and parts[2] == keys.TRACK:
            kind = PictureTrack
        elif parts[0] == keys.PICTURE and len(parts) == 3 and parts[2] == keys.PLAN:
            kind = PlanRecord
        elif parts[0] == keys.PICTURE and len(parts) == 3 and parts[2] == keys.ALERT:
            kind = Alert
        elif parts[0] == keys.SIM and len(parts) == 3 and parts[1] == keys.TRUTH:
            kind = Truth
        elif parts[0] == keys.SIM and len(parts) >= 3 and parts[1] == keys.ADVERSARY:
            kind = AdversaryReport
        if kind is None:
            return
        msg, why, detail = screened(kind, key, payload, self.box)
        if why is not None:  # malformed, a body that is not what its key may carry, a lie
            self.refusals.refuse(key, why, detail)
            with self.lock:
                self.malformed[parts[0]] += 1
            return
        with self.lock:
            self._take(msg, parts[0])

    def _take(self, msg: Any, space: str) -> None:
        if isinstance(msg, PictureTrack | Truth) and msg.vehicle_id not in self.index:
            self.malformed[space] += 1
            return
        self._t_s = max(self._t_s, float(msg.t_s))
        if isinstance(msg, PictureTrack):
            self.tracks[msg.vehicle_id] = msg
        elif isinstance(msg, Truth):
            self.truth[msg.vehicle_id] = msg
        elif isinstance(msg, PlanRecord):
            self.plans[msg.team] = msg
            self._log("info", f"{msg.team} update {msg.k}: {msg.status}, lambda2 "
                      f"{msg.lambda2_before:.4f} -> {msg.lambda2_expected:.4f} "
                      f"({msg.solve_ms:.0f} ms)")
        elif isinstance(msg, Alert):
            ident = (msg.team, str(msg.alert_kind), tuple(msg.targets))
            before = self.alerts.get(ident)
            self.alerts[ident] = msg
            if before is None or before.active != msg.active:
                self._log("warning" if msg.active else "info",
                          f"ALERT {msg.team} {'raised' if msg.active else 'cleared'} "
                          f"{msg.alert_kind} on {'-'.join(msg.targets)}: {msg.text}")
        elif isinstance(msg, AdversaryReport):
            before = self.adversary.get(msg.source)
            self.adversary[msg.source] = msg
            self.adversary_seen[msg.source] = self.wall()
            if before is None or before.active != msg.active or before.targets != msg.targets:
                self._log("warning" if msg.active else "info",
                          f"adversary {msg.source}: {msg.action} on {'-'.join(msg.targets)} "
                          f"{'active' if msg.active else 'stopped'} ({msg.strategy})")

    def _log(self, level: str, text: str, unix_ns: int | None = None) -> None:
        if len(self._logs) >= MAX_PENDING_LOGS:
            del self._logs[0]
            self.logs_dropped += 1
        self._logs.append(LogLine(unix_ns, level, text))

    def log(self, text: str, level: str = "info", unix_ns: int | None = None) -> None:
        """Queue a line for ``/log`` (a drill's process events); ValueError for a bad level."""
        if level not in LEVELS:
            raise ValueError(f"log level {level!r} is not one of {', '.join(LEVELS)}")
        with self.lock:
            self._log(level, str(text), unix_ns)

    # -- output --------------------------------------------------------------------------
    def _marks(self) -> tuple[dict[str, set[str]], set[tuple[str, str]]]:
        """Marks per robot and jammed pairs in force (adversary reports and alerts)."""
        marks: dict[str, set[str]] = {}
        jammed: set[tuple[str, str]] = set()
        seen = [(by_action(r.action), r.targets) for r in self._acting()]
        seen += [(by_alert(a.alert_kind), a.targets) for a in self.alerts.values() if a.active]
        for play, targets in seen:
            if play is None or len(targets) != play.target.size:
                continue
            if play.target is TargetShape.LINK:
                jammed.add(_pair(*targets))
            else:
                for v in targets:
                    marks.setdefault(v, set()).add(play.mark)
        return marks, jammed

    def _acting(self) -> list[AdversaryReport]:
        """The adversaries' reports in force: active and refreshed within ``stale_s`` (a
        killed adversary stops reporting, and its noise or counterfeit lapses with it)."""
        now = self.wall()
        return [r for src, r in self.adversary.items()
                if r.active and now - self.adversary_seen.get(src, now) <= self.stale_s]

    def _lambda2_believed(self) -> float | None:
        if not self.tracks:
            return None
        flooded = removed_by_alerts(self.alerts.values(), self.spec)  # as the drill's BELIEVED
        obs = {v: Observed(t.position_enu_m, t.neighbours, t.healthy and v not in flooded)
               for v, t in self.tracks.items()}
        view = assemble(self.spec, obs, self._fade)
        return self.spec.lambda2(view.positions_m, view.faults)

    def _lambda2_true(self) -> float | None:
        """TRUE lambda_2: truth positions, links the adversary jams cut, flooded robots and
        robots without truth removed (what the adversary reports, not what planners think)."""
        if not self.truth:
            return None
        x = np.array(self.spec.start_m, dtype=float)  # a copy: the spec's stays as it is
        removed = []
        for i, v in enumerate(self.ids):
            if v in self.truth:
                x[i] = self.truth[v].position_enu_m
            else:
                removed.append(i)
        acting = [(play.kind, [self.index[v] for v in r.targets if v in self.index])
                  for r in self._acting() if (play := by_action(r.action)) is not None]
        return self.spec.lambda2(x, effects(acting) | Faults(removed=removed))

    def frame(self) -> Frame:
        """The scene now; takes the pending log lines (each line is in one frame only)."""
        with self.lock:
            marks, jammed = self._marks()
            robots = []
            for v in self.ids:
                tr, tt = self.tracks.get(v), self.truth.get(v)
                robots.append(RobotView(
                    v, self.team_of[v], self.team_number[self.team_of[v]],
                    tuple(tr.position_enu_m) if tr else None,
                    tuple(tt.position_enu_m) if tt else None,
                    tr.healthy if tr else False, tuple(sorted(marks.get(v, ())))))
            links = self._links(jammed)
            frame = Frame(self._t_s, tuple(robots), links, self._lambda2_believed(),
                          self._lambda2_true(), tuple(self._logs))
            self._logs.clear()
        return frame

    def _links(self, jammed: set[tuple[str, str]]) -> tuple[LinkView, ...]:
        known = [v for v in self.ids if v in self.tracks]
        if len(known) < 2:
            return ()
        idx = np.array([self.index[v] for v in known])
        x = np.array([self.tracks[v].position_enu_m for v in known], dtype=float)
        full = self.spec.start_m
        full[idx] = x
        w = self.spec.weights(full)[np.ix_(idx, idx)]
        drawn = np.triu(w > MIN_DRAWN_WEIGHT, 1)  # every pair at once; jammed ones below
        col = {v: a for a, v in enumerate(known)}
        for u, v in jammed:
            if u in col and v in col and w[col[u], col[v]] > 0.0:
                a, b = sorted((col[u], col[v]))
                drawn[a, b] = True
        out = []
        for a, b in zip(*np.nonzero(drawn), strict=True):
            pair = _pair(known[a], known[b])
            out.append(LinkView(known[a], known[b], float(w[a, b]), pair in jammed,
                                self.team_of[known[a]] != self.team_of[known[b]]))
        return tuple(out)

    def messages(self, unix_ns: int) -> list[tuple[str, Any]]:
        """The frame now as ``(topic, message)`` pairs stamped ``unix_ns`` (ns since the Unix
        epoch): ``/scene``, ``/tf``, ``/location/<vehicle>``, ``/lambda2`` (a dict), ``/log``.
        See :func:`groundstation.foxglove.render.render`."""
        from groundstation.foxglove.render import render

        o = self.mission.origin
        return render(self.frame(), unix_ns, (o.lat_deg, o.lon_deg, o.alt_m))
