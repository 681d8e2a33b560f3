"""A planner's view of the network from its own telemetry and the other teams' picture (no I/O):
what it observes and the view it plans on (what it detects in it: :mod:`groundstation.planner.defence`)."""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass

import numpy as np

from groundstation.attack_kinds import by_alert, effect_of
from groundstation.model.faults import Faults, union
from groundstation.model.spec import GameSpec
from groundstation.protocol.checks import WORLD, Box, Refusals, check
from groundstation.protocol.payload import PayloadError
from groundstation.protocol.picture import Alert, PictureTrack, PlanRecord, decode_picture

#: Alerts a :class:`PictureFeed` keeps (the oldest are dropped first).
MAX_ALERTS = 512
#: Evidence of a spoofing alert raised for a whole team's common offset (metres): its robots
#: are planned shifted back, not frozen (:func:`alerted` leaves them be).
TEAM_OFFSET_EVIDENCE = "team_offset_m"


@dataclass(frozen=True)
class Observed:
    """One vehicle as a planner knows it: where, whom it hears, whether it is alive and how
    old that is (``age_s``, mission seconds); ``velocity_enu_m_s`` is what the vehicle reports
    of its motion (its inertial navigation: own vehicles only, None for the picture's)."""

    position_enu_m: tuple[float, float, float]
    neighbours: Mapping[str, float]
    alive: bool
    age_s: float = 0.0
    velocity_enu_m_s: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class View:
    """The network as the planner believes it: inputs of a best response.

    ``positions_m`` (n, 3) in the spec's vehicle order (unknown vehicles at their
    start); ``faults`` what the planner counts done to the network: ``cut_links`` the
    model links no vehicle reports hearing (and links found jammed), ``removed`` vehicles
    dead, never seen or found flooded, ``frozen`` vehicles planned as unable to move (found
    spoofed). Its lambda_2 (what the planner believes) is
    ``spec.lambda2(view.positions_m, view.faults)``.
    """

    positions_m: np.ndarray
    faults: Faults
    unknown: tuple[str, ...]


def assemble(spec: GameSpec, observed: Mapping[str, Observed], fade_weight: float = 0.0) -> View:
    """Build the :class:`View` from what is known of each vehicle.

    A link (i, j) counts when either end reports hearing the other (a radio link
    is one channel; a one-sided report is a lost beacon, not a cut), with the model
    weight computed from the reported positions; links the model has but no one
    hears are cut (weight 0), as are all links of dead or unknown vehicles, which
    are removed from the network (the paper's node removal). A link whose model weight is
    below ``fade_weight`` is kept at its model weight even when no one hears it: noisy
    radios miss a link that weak by chance (see ``groundstation.model.silence_detection.silent_weight``),
    and it is there all the same.
    """
    ids = spec.vehicle_ids
    x = spec.start_m
    removed, unknown = [], []
    for i, v in enumerate(ids):
        o = observed.get(v)
        if o is None:
            unknown.append(v)
            removed.append(i)
            continue
        x[i] = o.position_enu_m
        if not o.alive:
            removed.append(i)
    w = spec.weights(x)
    gone = set(removed)
    cut = []
    n = len(ids)
    for i in range(n):
        if i in gone:
            continue
        for j in range(i + 1, n):
            if j in gone or w[i, j] <= 0.0 or w[i, j] < fade_weight:
                continue
            heard = ids[j] in observed[ids[i]].neighbours or ids[i] in observed[ids[j]].neighbours
            if not heard:
                cut.append((i, j))
    return View(x, Faults(cut_links=cut, removed=removed), tuple(unknown))


def alerted(alerts: Iterable[Alert], spec: GameSpec) -> Faults:
    """What the alerts in force say is done to the network, each by its attack kind's effect
    (a spoofed vehicle frozen, a flooded one removed, a jammed link cut): the latest alert of
    each team about each target (``alerts`` oldest first) was raised, not cleared. A team's
    common offset (:data:`TEAM_OFFSET_EVIDENCE`) does nothing: its planner publishes its
    robots shifted back and keeps moving them."""
    latest: dict[tuple[str, str, tuple[str, ...]], bool] = {}
    for a in alerts:
        team_wide = a.active and TEAM_OFFSET_EVIDENCE in a.evidence
        latest[(a.team, a.alert_kind, tuple(a.targets))] = a.active and not team_wide
    ids = spec.vehicle_ids
    found = []
    for (_, alert, targets), on in latest.items():
        play = by_alert(alert)
        if on and play is not None and all(v in ids for v in targets):
            found.append(effect_of(play.kind, [ids.index(v) for v in targets]))
    return union(found)


def removed_by_alerts(alerts: Iterable[Alert], spec: GameSpec) -> set[str]:
    """Vehicles an alert in force takes off the network (flooding today; :func:`alerted`)."""
    return {spec.vehicle_ids[i] for i in alerted(alerts, spec).removed}


class PictureFeed:
    """The common picture as heard on ``picture/**``: each vehicle's latest track with the
    (injected) wall time it arrived, each plan record by (team, k); malformed samples are
    dropped and counted (``dropped``), and so are well-formed ones whose body is not what their
    key may carry (:func:`~groundstation.protocol.picture.speaks_for`: another team's or
    vehicle's) or says what no vehicle can (a position outside ``box``, a negative age:
    :func:`~groundstation.protocol.checks.check`), counted in ``refused``; ``refusals`` (a
    :class:`~groundstation.protocol.checks.Refusals`, a Counter) counts both by reason.
    Thread-safe: Zenoh callbacks feed :meth:`on_sample`.

    ``ignore_team``: a planner ignores its own team's picture (it has the telemetry).
    Alerts are kept in arrival order, the latest ``max_alerts``.
    """

    def __init__(self, wall: Callable[[], float] = time.monotonic,
                 ignore_team: str | None = None, max_alerts: int = MAX_ALERTS,
                 box: Box = WORLD) -> None:
        self.wall, self.ignore_team, self.box = wall, ignore_team, box
        self.lock = threading.Lock()
        self.tracks: dict[str, tuple[PictureTrack, float]] = {}
        self.plans: dict[tuple[str, int], PlanRecord] = {}
        self.alerts: deque[Alert] = deque(maxlen=max_alerts)
        self.team_seen: dict[str, float] = {}
        self.dropped = 0  # malformed
        self.refused = 0  # well formed, but not what their key may carry, or implausible
        self.refusals = Refusals("picture feed")

    def on_sample(self, key: str, payload: bytes) -> None:
        try:
            msg = decode_picture(payload)
        except PayloadError as exc:
            self.refusals.refuse(key, "picture malformed", str(exc))
            with self.lock:
                self.dropped += 1
            return
        why = check(key, msg, self.box)  # a body that claims another key, team or vehicle, or
        if why is not None:  # a value no vehicle can have
            self.refusals.refuse(key, why)
            with self.lock:
                self.refused += 1
            return
        if msg.team == self.ignore_team:
            return
        with self.lock:
            if isinstance(msg, PictureTrack):
                now = self.wall()
                self.tracks[msg.vehicle_id] = (msg, now)
                self.team_seen[msg.team] = now
            elif isinstance(msg, Alert):
                self.alerts.append(msg)
            else:
                self.plans[(msg.team, msg.k)] = msg

    def problems(self) -> list[str]:
        """One line per reason payloads were refused (:meth:`Refusals.lines`)."""
        return self.refusals.lines()

    def snapshot(self) -> tuple[dict[str, tuple[PictureTrack, float]], dict[str, float]]:
        """Copies of the tracks (with arrival times) and of the latest arrival per team."""
        with self.lock:
            return dict(self.tracks), dict(self.team_seen)

    def alert_log(self) -> list[Alert]:
        """A copy of the alerts heard, oldest first."""
        with self.lock:
            return list(self.alerts)
