"""A planner's view of the network from its own telemetry and the other teams' picture (no I/O):
what it observes, what it detects in it (spoofing, jamming, flooding) and the view it plans on."""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field, replace

import numpy as np

from groundstation.model.detection import detect_flooding, detect_jamming, detect_spoofing, expected_links
from groundstation.model.spec import GameSpec
from groundstation.protocol.payload import PayloadError
from groundstation.protocol.picture import Alert, PictureTrack, PlanRecord, decode_picture
from groundstation.protocol.vocab import AlertKind, Vec3

#: Alerts a :class:`PictureFeed` keeps (the oldest are dropped first).
MAX_ALERTS = 512
#: Mission seconds after which a vehicle's telemetry is too old to judge or to judge by: its
#: neighbour table no longer matches the others' fixes (a silent simulator is no attack).
FRESH_S = 1.0
#: Metres a vehicle may move before a neighbour table taken earlier stops describing it.
MOVED_M = 0.1


@dataclass(frozen=True)
class Observed:
    """One vehicle as a planner knows it: where, whom it hears, whether it is alive, how old
    that is (``age_s``, mission seconds) and whether its neighbour table still describes the
    positions (``current``: taken after the last move of it or of anyone it hears)."""

    position_enu_m: tuple[float, float, float]
    neighbours: Mapping[str, float]
    alive: bool
    age_s: float = 0.0
    current: bool = True


@dataclass(frozen=True)
class View:
    """The network as the planner believes it: inputs of a best response.

    ``positions_m`` (n, 3) in the spec's vehicle order (unknown vehicles at their
    start), ``cut_links`` pairs the model links but no vehicle reports hearing,
    ``removed`` vehicles dead or never seen, ``frozen`` vehicles planned as unable to
    move (spoofed). Its lambda_2 (what the planner believes) is
    ``spec.lambda2(view.positions_m, view.cut_links, view.removed)``.
    """

    positions_m: np.ndarray
    cut_links: tuple[tuple[int, int], ...]
    removed: tuple[int, ...]
    unknown: tuple[str, ...]
    frozen: tuple[int, ...] = ()


def assemble(spec: GameSpec, observed: Mapping[str, Observed]) -> View:
    """Build the :class:`View` from what is known of each vehicle.

    A link (i, j) counts when either end reports hearing the other (a radio link
    is one channel; a one-sided report is a lost beacon, not a cut), with the model
    weight computed from the reported positions; links the model has but no one
    hears are cut (weight 0), as are all links of dead or unknown vehicles, which
    are removed from the network (the paper's node removal).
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
            if j in gone or w[i, j] <= 0.0:
                continue
            heard = ids[j] in observed[ids[i]].neighbours or ids[i] in observed[ids[j]].neighbours
            if not heard:
                cut.append((i, j))
    return View(x, tuple(cut), tuple(removed), tuple(unknown))


@dataclass(frozen=True)
class Finding:
    """One detection: its ``kind``, ``targets`` (a vehicle, or the two ends of a link),
    the detector's ``evidence`` and one line of ``text``; a spoofed vehicle carries the
    position its radio ranges give (``estimate_enu_m``)."""

    kind: AlertKind
    targets: tuple[str, ...]
    evidence: dict[str, float] = field(default_factory=dict)
    text: str = ""
    estimate_enu_m: Vec3 | None = None

    @property
    def key(self) -> tuple[AlertKind, tuple[str, ...]]:
        """What is detected, regardless of the numbers: raised once, cleared once."""
        return self.kind, self.targets


#: ``detector(spec, positions_m (n, 3), quality (n, n), c2_alive (n,), ignore, dated, noise)``
#: -> findings; ``quality[i, j]`` is how well receiver i hears transmitter j (0: not);
#: ``ignore`` vehicles neither judged nor used, ``dated`` ones whose table is no range.
Detector = Callable[[GameSpec, np.ndarray, np.ndarray, np.ndarray, tuple[int, ...],
                     tuple[int, ...], float], list[Finding]]


def quality_matrix(spec: GameSpec, observed: Mapping[str, Observed]) -> np.ndarray:
    """(n, n) link qualities as the vehicles report them: ``Q[i, j]`` how well vehicle i
    hears vehicle j (its neighbour table), 0 when not heard or i is unknown."""
    ids = spec.vehicle_ids
    col = {v: j for j, v in enumerate(ids)}
    q = np.zeros((len(ids), len(ids)))
    for i, v in enumerate(ids):
        o = observed.get(v)
        for u, quality in (o.neighbours.items() if o is not None else ()):
            if u in col and u != v:
                q[i, col[u]] = float(quality)
    return q


def detect_attacks(spec: GameSpec, positions_m: np.ndarray, quality: np.ndarray,
                   alive: np.ndarray, ignore: tuple[int, ...], dated: tuple[int, ...],
                   noise: float) -> list[Finding]:
    """The model's detectors (:mod:`groundstation.model.detection`) as a :data:`Detector`.

    Flooding first (C2 up, mesh silent both ways, links predicted), then spoofing among
    the others whose tables are current (not ``dated``: fix against radio ranges, GNSS noise
    the largest team's), then jamming among the rest (a link of model weight >= 0.1 that
    neither end hears, by at least one current table).
    """
    ids, team = spec.vehicle_ids, spec.team_array
    x = np.asarray(positions_m, dtype=float)
    expected = expected_links(x, team, spec.links)
    flooded = detect_flooding(quality, alive, expected)
    out = [Finding(AlertKind.FLOODING, (ids[i],),
                   {"silent_links": float(expected[i].sum())},
                   f"{ids[i]} answers on C2 but hears no one and no one hears it "
                   f"({int(expected[i].sum())} predicted links silent): planned as removed")
           for i in flooded]
    skip = set(ignore) | set(flooded)
    spoofs = detect_spoofing(x, quality, team, spec.links, noise, ignore=skip | set(dated),
                             fix_noise_m=max(spec.gnss_noise_m, default=0.02))
    for sv in spoofs:
        v, est = ids[sv.index], np.array(sv.estimate_enu_m)
        err = float(np.linalg.norm(x[sv.index] - est))
        ev = {"residual_m": sv.residual_m, "threshold_m": sv.threshold_m, "fix_error_m": err,
              "ranges": float(len(sv.ranges)), "disagreeing_links": float(len(sv.disagreeing))}
        ev.update({f"range_{ids[j]}_m": r for j, r in sv.ranges})
        out.append(Finding(AlertKind.SPOOFING, (v,), ev,
                           f"{v}'s fix is {err:.2f} m from where {len(sv.ranges)} radio ranges "
                           f"put it (residual {sv.residual_m:.2f} m > {sv.threshold_m:.2f} m): "
                           "frozen at the radio estimate", sv.estimate_enu_m))
    w = spec.weights(x)
    d = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=2)
    for i, j in detect_jamming(x, quality, team, spec.links,
                               ignore=skip | {sv.index for sv in spoofs}):
        if i in dated and j in dated:  # both tables may predate the link: no evidence
            continue
        out.append(Finding(AlertKind.JAMMING, (ids[i], ids[j]),
                           {"model_weight": float(w[i, j]), "distance_m": float(d[i, j])},
                           f"link {ids[i]}-{ids[j]}: model weight {w[i, j]:.2f} at "
                           f"{d[i, j]:.2f} m but neither end hears the other: cut"))
    return out


def scan(spec: GameSpec, observed: Mapping[str, Observed], detector: Detector,
         quality_noise: float, fresh_s: float = FRESH_S) -> list[Finding]:
    """Run ``detector`` on the network as observed: reported positions (:func:`assemble`),
    the reported qualities (:func:`quality_matrix`), C2 liveness; dead and unknown
    vehicles, and those heard last more than ``fresh_s`` ago, are neither examined nor used;
    a table that is not ``current`` is no range (``dated``)."""
    seen, ids = assemble(spec, observed), spec.vehicle_ids
    old = {i for i, v in enumerate(ids) if v in observed and observed[v].age_s > fresh_s}
    dated = tuple(i for i, v in enumerate(ids) if v in observed and not observed[v].current)
    alive = np.array([v in observed and observed[v].alive and i not in old
                      for i, v in enumerate(ids)])
    return detector(spec, seen.positions_m, quality_matrix(spec, observed), alive,
                    tuple(sorted(set(seen.removed) | old)), dated, quality_noise)


def defend(spec: GameSpec, observed: Mapping[str, Observed], findings: Iterable[Finding]) -> View:
    """The :class:`View` to plan on once ``findings`` are accounted for, as the paper plays
    each attack: a spoofed vehicle is placed at its radio estimate and frozen, a flooded
    one removed, a jammed link cut (on top of :func:`assemble`'s cut of unheard links)."""
    ids = spec.vehicle_ids
    obs = dict(observed)
    frozen, jammed = [], []
    for f in findings:
        if f.kind is AlertKind.SPOOFING and f.targets[0] in obs:
            if f.estimate_enu_m is not None:
                obs[f.targets[0]] = replace(obs[f.targets[0]], position_enu_m=f.estimate_enu_m)
            frozen.append(ids.index(f.targets[0]))
        elif f.kind is AlertKind.FLOODING and f.targets[0] in obs:
            obs[f.targets[0]] = replace(obs[f.targets[0]], alive=False)
        elif f.kind is AlertKind.JAMMING:
            jammed.append(tuple(sorted((ids.index(f.targets[0]), ids.index(f.targets[1])))))
    view = assemble(spec, obs)
    gone = set(view.removed)
    cut = sorted(set(view.cut_links) | {p for p in jammed if not gone & set(p)})
    return replace(view, cut_links=tuple(cut), frozen=tuple(sorted(set(frozen) - gone)))


class TableAges:
    """Whether each vehicle's neighbour table still describes the positions: a link may
    deliver a fix every 0.1 s and a table every few seconds (under C2 loss a table needs all
    of its datagrams), and the picture relays both late. A table is current from when its
    content changes until its vehicle or any vehicle it hears moves more than ``MOVED_M``
    (an unchanged table of a network at rest stays current); a vehicle heard before its
    position is known (its picture not yet arrived) is measured from where it is first seen,
    else its later moves would never date the table. Thread-safe."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.changed: dict[str, tuple[dict[str, float], dict[str, Vec3]]] = {}

    def update(self, observed: Mapping[str, Observed]) -> dict[str, Observed]:
        """Note every observed table; returns the observations with ``current`` set."""
        out = dict(observed)
        with self.lock:
            for v, o in observed.items():
                table = dict(o.neighbours)
                here = {u: observed[u].position_enu_m for u in (v, *table) if u in observed}
                last = self.changed.get(v)
                if last is None or last[0] != table:
                    self.changed[v] = (table, here)
                    continue
                for u, p in here.items():  # first seen since the change (the picture
                    last[1].setdefault(u, p)  # relays late): where it was is where it is
                moved = any(float(np.linalg.norm(np.subtract(p, last[1][u]))) > MOVED_M
                            for u, p in here.items())
                out[v] = replace(o, current=not moved)
        return out


class AlertBook:
    """Raise once, clear once: the detections in force, by :attr:`Finding.key`, with the
    update each was raised in (``since``)."""

    def __init__(self) -> None:
        self.active: dict[tuple[AlertKind, tuple[str, ...]], Finding] = {}
        self.since: dict[tuple[AlertKind, tuple[str, ...]], int] = {}

    def update(self, findings: Iterable[Finding], k: int) -> tuple[list[Finding], list[Finding]]:
        """Record update ``k``'s ``findings``; returns (newly raised, cleared since last time)."""
        now = {f.key: f for f in findings}
        raised = [f for key, f in now.items() if key not in self.active]
        cleared = [f for key, f in self.active.items() if key not in now]
        for f in raised:
            self.since[f.key] = k
        self.active = now
        return raised, cleared



class PictureFeed:
    """The common picture as heard on ``picture/**``: each vehicle's latest track with the
    (injected) wall time it arrived, each plan record by (team, k); malformed samples are
    dropped and counted. Thread-safe: Zenoh callbacks feed :meth:`on_sample`.

    ``ignore_team``: a planner ignores its own team's picture (it has the telemetry).
    Alerts are kept in arrival order, the latest ``max_alerts``.
    """

    def __init__(self, wall: Callable[[], float] = time.monotonic,
                 ignore_team: str | None = None, max_alerts: int = MAX_ALERTS) -> None:
        self.wall, self.ignore_team = wall, ignore_team
        self.lock = threading.Lock()
        self.tracks: dict[str, tuple[PictureTrack, float]] = {}
        self.plans: dict[tuple[str, int], PlanRecord] = {}
        self.alerts: deque[Alert] = deque(maxlen=max_alerts)
        self.team_seen: dict[str, float] = {}
        self.dropped = 0

    def on_sample(self, key: str, payload: bytes) -> None:
        try:
            msg = decode_picture(payload)
        except PayloadError:
            with self.lock:
                self.dropped += 1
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

    def snapshot(self) -> tuple[dict[str, tuple[PictureTrack, float]], dict[str, float]]:
        """Copies of the tracks (with arrival times) and of the latest arrival per team."""
        with self.lock:
            return dict(self.tracks), dict(self.team_seen)

    def alert_log(self) -> list[Alert]:
        """A copy of the alerts heard, oldest first."""
        with self.lock:
            return list(self.alerts)
