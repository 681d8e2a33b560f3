"""What a planner detects in its telemetry and how it plans around it (no I/O).

Detection runs on the network as observed (:mod:`groundstation.view`): reported fixes,
neighbour tables and C2 liveness, never the simulators' truth. Telemetry arrives late and
at different rates (a fix every 0.1 s, a UAV's table every 0.5 wall s, the other team's
through its planner), so two rules keep a busy machine from raising false alarms:

- a table is evidence about a pair only when it arrived at least ``SETTLE_S`` mission
  seconds after both ends last moved as seen (:class:`Settling`): a table taken while a
  robot moved describes positions nobody reported;
- a finding is raised only once every scan over ``CONFIRM_S`` mission seconds has seen it,
  and cleared only once ``CLEAR_S`` of scans that could judge it have not
  (:class:`Confirmer`): a race between a fresh table and a late fix lasts one lag, an
  attack lasts.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field, replace

import numpy as np

from groundstation.model.detection import (
    MIN_SLOPED_LINKS,
    detect_flooding,
    detect_jamming,
    detect_spoofing,
    expected_links,
)
from groundstation.model.spec import GameSpec
from groundstation.protocol.vocab import AlertKind, Vec3
from groundstation.view import Observed, View, assemble

#: Mission seconds after which a vehicle's telemetry is too old to judge or to judge by: its
#: neighbour table no longer matches the others' fixes (a silent simulator is no attack).
FRESH_S = 1.0
#: Metres a vehicle may move (as reported) before the tables taken earlier stop describing it.
MOVED_M = 0.1
#: Mission seconds between a pair's last reported move and a table that may judge it.
SETTLE_S = 0.5
#: Wall seconds of delay a busy host adds to each (at speedup s, ``s`` times as many mission
#: seconds), added to SETTLE_S, STILL_S, CONFIRM_S and CLEAR_S.
WALL_LAG_S = 0.1
#: Mission seconds of stillness after which a noise-free table that did not change is evidence.
STILL_S = 3.0
#: Mission seconds a finding must be seen in every scan before it is raised, and not seen
#: (where it could be judged) before it is cleared.
CONFIRM_S = 1.0
CLEAR_S = 2.0
#: A spoofed vehicle is planned at its radio estimate only when that is better than this
#: (metres of expected error); else at its last fix, frozen all the same.
ESTIMATE_SPREAD_M = 0.5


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


#: ``detector(spec, positions_m (n, 3), quality (n, n), known (n, n), c2_alive (n,), ignore,
#: noise)`` -> findings; ``quality[i, j]`` is how well receiver i hears transmitter j (0:
#: not), ``known[i, j]`` whether i's table is evidence about the pair (i, j) (see
#: :class:`Settling`); ``ignore`` vehicles are neither judged nor used.
Detector = Callable[[GameSpec, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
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
                   known: np.ndarray, alive: np.ndarray, ignore: tuple[int, ...],
                   noise: float) -> list[Finding]:
    """The model's detectors (:mod:`groundstation.model.detection`) as a :data:`Detector`.

    Only pairs some ``known`` table speaks for are evidence. Flooding first (C2 up, mesh
    silent both ways, a known link predicted), then spoofing among the others (fix against
    the known tables' radio ranges, GNSS noise the largest team's), then jamming among the
    rest (a link of model weight >= 0.1 that neither end hears, by at least one known table).
    """
    ids, team = spec.vehicle_ids, spec.team_array
    x = np.asarray(positions_m, dtype=float)
    k = np.asarray(known, dtype=bool)
    either = k | k.T
    expected = expected_links(x, team, spec.links) & either
    flooded = detect_flooding(quality, alive, expected)
    out = [Finding(AlertKind.FLOODING, (ids[i],),
                   {"silent_links": float(expected[i].sum())},
                   f"{ids[i]} answers on C2 but hears no one and no one hears it "
                   f"({int(expected[i].sum())} predicted links silent): planned as removed")
           for i in flooded]
    skip = set(ignore) | set(flooded)
    spoofs = detect_spoofing(x, np.where(k, quality, 0.0), team, spec.links, noise, ignore=skip,
                             fix_noise_m=max(spec.gnss_noise_m, default=0.02))
    for sv in spoofs:
        v, est = ids[sv.index], np.array(sv.estimate_enu_m)
        err = float(np.linalg.norm(x[sv.index] - est))
        ev = {"residual_m": sv.residual_m, "threshold_m": sv.threshold_m, "fix_error_m": err,
              "estimate_spread_m": sv.estimate_spread_m, "ranges": float(len(sv.ranges)),
              "disagreeing_links": float(len(sv.disagreeing))}
        ev.update({f"range_{ids[j]}_m": r for j, r in sv.ranges})
        out.append(Finding(AlertKind.SPOOFING, (v,), ev,
                           f"{v}'s fix is {err:.2f} m from where {len(sv.ranges)} radio ranges "
                           f"put it (residual {sv.residual_m:.2f} m > {sv.threshold_m:.2f} m): "
                           "frozen", sv.estimate_enu_m))
    w = spec.weights(x)
    d = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=2)
    for i, j in detect_jamming(x, quality, team, spec.links,
                               ignore=skip | {sv.index for sv in spoofs}):
        if not either[i, j]:  # neither table may describe the link yet: no evidence
            continue
        out.append(Finding(AlertKind.JAMMING, (ids[i], ids[j]),
                           {"model_weight": float(w[i, j]), "distance_m": float(d[i, j])},
                           f"link {ids[i]}-{ids[j]}: model weight {w[i, j]:.2f} at "
                           f"{d[i, j]:.2f} m but neither end hears the other: cut"))
    return out


@dataclass(frozen=True)
class Evidence:
    """What one scan could judge: ``known`` (n, n) table-pair evidence, ``judged`` vehicles
    (alive, fresh, not removed) and the findings."""

    known: np.ndarray
    judged: frozenset[int]
    findings: list[Finding]


def scan(spec: GameSpec, observed: Mapping[str, Observed], known: np.ndarray | None,
         detector: Detector, quality_noise: float, fresh_s: float = FRESH_S) -> Evidence:
    """Run ``detector`` on the network as observed: reported positions (:func:`assemble`),
    the reported qualities (:func:`quality_matrix`), C2 liveness; dead and unknown
    vehicles, and those heard last more than ``fresh_s`` ago, are neither examined nor used.
    ``known`` (default: every table) says which table speaks for which pair."""
    seen, ids = assemble(spec, observed), spec.vehicle_ids
    n = len(ids)
    old = {i for i, v in enumerate(ids) if v in observed and observed[v].age_s > fresh_s}
    gone = set(seen.removed) | old
    k = np.ones((n, n), dtype=bool) if known is None else np.asarray(known, dtype=bool).copy()
    np.fill_diagonal(k, False)
    for i in gone:
        k[i, :] = k[:, i] = False
    alive = np.array([v in observed and observed[v].alive and i not in old
                      for i, v in enumerate(ids)])
    findings = detector(spec, seen.positions_m, quality_matrix(spec, observed), k, alive,
                        tuple(sorted(gone)), quality_noise)
    return Evidence(k, frozenset(i for i in range(n) if i not in gone), findings)


def defend(spec: GameSpec, observed: Mapping[str, Observed], findings: Iterable[Finding]) -> View:
    """The :class:`View` to plan on once ``findings`` are accounted for, as the paper plays
    each attack: a spoofed vehicle is frozen (placed at its radio estimate when that is
    better than ``ESTIMATE_SPREAD_M``), a flooded one removed, a jammed link cut (on top of
    :func:`assemble`'s cut of unheard links)."""
    ids = spec.vehicle_ids
    obs = dict(observed)
    frozen, jammed = [], []
    for f in findings:
        if f.kind is AlertKind.SPOOFING and f.targets[0] in obs:
            if f.estimate_enu_m is not None and (
                    f.evidence.get("estimate_spread_m", 0.0) <= ESTIMATE_SPREAD_M):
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


class Settling:
    """Which table speaks for which pair: ``known[i, j]`` when vehicle i's table arrived
    (its content last changed) ``settle_s`` mission seconds or more after both i and j last
    moved more than ``moved_m`` as reported. Noisy radios change every table, so a table's
    arrival is when it was measured, give or take its link's lag, and a table that stops
    changing is not being refreshed (a lost datagram, C2 trouble); the reported positions lag
    too, which ``settle_s`` covers. Radios without noise (``noisy`` False) change their
    tables only when something moves: there a pair also counts as known once both ends have
    been still for ``still_s``. Times are the caller's mission seconds. Thread-safe."""

    def __init__(self, ids: tuple[str, ...], settle_s: float = SETTLE_S,
                 moved_m: float = MOVED_M, noisy: bool = True,
                 still_s: float | None = None) -> None:
        self.ids, self.settle_s, self.moved_m = tuple(ids), settle_s, moved_m
        self.noisy = noisy
        self.still_s = 4.0 * settle_s if still_s is None else still_s
        self.lock = threading.Lock()
        self.anchor: dict[str, tuple[Vec3, float]] = {}  # position and time of the last move
        self.table: dict[str, tuple[dict[str, float], float]] = {}  # content and its arrival

    def update(self, observed: Mapping[str, Observed], t_s: float) -> np.ndarray:
        """Note the observations at mission time ``t_s``; returns ``known`` (n, n)."""
        n = len(self.ids)
        moved = np.full(n, np.inf)
        arrived = np.full(n, -np.inf)
        with self.lock:
            for i, v in enumerate(self.ids):
                o = observed.get(v)
                if o is None:
                    continue
                last = self.anchor.get(v)
                if last is None or float(np.linalg.norm(
                        np.subtract(o.position_enu_m, last[0]))) > self.moved_m:
                    self.anchor[v] = last = (tuple(o.position_enu_m), t_s)
                table = dict(o.neighbours)
                if v not in self.table or self.table[v][0] != table:
                    self.table[v] = (table, t_s)
                moved[i], arrived[i] = last[1], self.table[v][1]
        both = np.maximum(moved[:, None], moved[None, :])
        known = arrived[:, None] >= both + self.settle_s
        if not self.noisy:
            known |= np.isfinite(arrived)[:, None] & (t_s >= both + self.still_s)
        np.fill_diagonal(known, False)
        return known


class Confirmer:
    """Raise once, clear once, and only what lasts. A finding is pending from the first scan
    that sees it; each later scan that could judge it is a hit or a miss, and one that could
    not (a vehicle moving, a table too old) ends the pending (a race between a table and a
    late fix shows as a finding until the move is seen). It is raised once it has been
    pending ``confirm_s`` mission seconds with at least two hits and twice as many hits as
    misses (noisy radios miss a weak lie now and then); dropped when misses outnumber hits;
    cleared when the scans that could judge it have not seen it for ``clear_s``. ``since``
    holds the update each active finding was raised for."""

    def __init__(self, confirm_s: float = CONFIRM_S, clear_s: float = CLEAR_S) -> None:
        self.confirm_s, self.clear_s = confirm_s, clear_s
        self.active: dict[tuple[AlertKind, tuple[str, ...]], Finding] = {}
        self.since: dict[tuple[AlertKind, tuple[str, ...]], int] = {}
        self.pending: dict[tuple[AlertKind, tuple[str, ...]], tuple[float, int, int, Finding]] = {}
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
            first, hits, misses, _ = self.pending.get(key, (t_s, 0, 0, f))
            self.pending[key] = (first, hits + 1, misses, f)
        for key, (first, hits, misses, f) in list(self.pending.items()):
            if key not in now:
                if not judged(f):
                    del self.pending[key]
                    continue
                misses += 1
                self.pending[key] = (first, hits, misses, f)
            if misses > hits:
                del self.pending[key]
            elif t_s - first >= self.confirm_s and hits >= 2 and hits >= 2 * misses:
                f = now.get(key, f)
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


class Watch:
    """A planner's detection: :class:`Settling`, :func:`scan` with its ``detector`` and a
    :class:`Confirmer`, fed with observations at any rate; :attr:`active` is what the next
    plan accounts for. Thread-safe (the planner scans from its streamer and at its slots)."""

    def __init__(self, spec: GameSpec, detector: Detector, quality_noise: float,
                 speedup: float = 1.0) -> None:
        self.spec, self.detector, self.quality_noise = spec, detector, quality_noise
        lag_s = WALL_LAG_S * speedup  # a busy host's delays are wall time
        self.settling = Settling(spec.vehicle_ids, SETTLE_S + lag_s, noisy=quality_noise > 0,
                                 still_s=STILL_S + 2.0 * lag_s)
        self.book = Confirmer(CONFIRM_S + lag_s, CLEAR_S + lag_s)
        self.lock = threading.Lock()

    def scan(self, observed: Mapping[str, Observed], t_s: float,
             k: int) -> tuple[list[Finding], list[Finding]]:
        """Scan the observations at mission time ``t_s`` (alerts raised now are for update
        ``k``); returns (newly raised, cleared)."""
        with self.lock:
            known = self.settling.update(observed, t_s)
            ev = scan(self.spec, observed, known, self.detector, self.quality_noise)
            ids = self.spec.vehicle_ids

            def judged(f: Finding) -> bool:
                idx = [ids.index(v) for v in f.targets if v in ids]
                if len(idx) != len(f.targets) or not set(idx) <= ev.judged:
                    return False
                if f.kind is AlertKind.SPOOFING:
                    either = ev.known[idx[0]] | ev.known[:, idx[0]]
                    return int(either.sum()) >= MIN_SLOPED_LINKS
                if f.kind is AlertKind.JAMMING:
                    return bool(ev.known[idx[0], idx[1]] or ev.known[idx[1], idx[0]])
                return True

            return self.book.update(ev.findings, t_s, k, judged)

    @property
    def active(self) -> list[Finding]:
        """The findings in force (raised and not cleared)."""
        with self.lock:
            return list(self.book.active.values())

    def raised_for(self, f: Finding, default: int) -> int:
        """The update a cleared ``f`` had been raised for (``default`` if unknown); forgets it."""
        with self.lock:
            return self.book.since.pop(f.key, default)
