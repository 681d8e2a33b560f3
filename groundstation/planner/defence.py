"""What a planner detects in its telemetry and how it plans around it (no I/O).

Detection runs on the network as observed (:mod:`groundstation.believed`): reported fixes,
neighbour tables and C2 liveness, never the simulators' truth. Telemetry arrives late and
at different rates (a fix every 0.1 s, a UAV's table every 0.5 wall s, the other team's
through its planner), so two rules keep a busy machine from raising false alarms:

- a pair's consistency interval is widened by how far its two ends moved over the lag
  between a table and a fix (:class:`Motion`), and a noisy table that stopped changing is
  no evidence: a table taken while a robot moved describes positions nobody reported;
- a finding is raised only once every scan over ``CONFIRM_S`` mission seconds has seen it,
  and cleared only once ``CLEAR_S`` of scans that could judge it have not
  (:class:`Confirmer`): a race between a fresh table and a late fix lasts one lag, an
  attack lasts.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, replace

import numpy as np

from groundstation.attack_kinds import by_alert, effects
from groundstation.believed import Observed, View, assemble
from groundstation.model.attacks import TargetShape
from groundstation.model.silence_detection import (
    detect_flooding,
    detect_jamming,
    expected_links,
    silent_weight,
)
from groundstation.model.spec import GameSpec
from groundstation.model.spoof_detection import MIN_SLOPED_LINKS, detect_spoofing
from groundstation.planner.alerts import CLEAR_S, CONFIRM_S, Confirmer, Finding
from groundstation.planner.drift_watch import DriftWatch
from groundstation.planner.motion import PAIR_LAG_S, REFRESH_S, Motion
from groundstation.planner.team_spoof import TeamWatch, shifted
from groundstation.planner.team_spoof import (
    in_fix_frame as in_fix_frame,  # the setpoints' frame, for the planner process
)
from groundstation.protocol.vocab import AlertKind, Vec3

#: Mission seconds after which a vehicle's telemetry is too old to judge or to judge by: its
#: neighbour table no longer matches the others' fixes (a silent simulator is no attack).
FRESH_S = 1.0
#: Wall seconds of delay a busy host adds (at speedup s, ``s`` times as many mission
#: seconds), added to PAIR_LAG_S, CONFIRM_S and CLEAR_S; REFRESH_S gets one wall second
#: more (a UAV sends its table at 2 wall Hz).
WALL_LAG_S = 0.05
REFRESH_WALL_S = 1.0
#: A pair with more slack than this (metres) says nothing about a spoof in this scan.
JUDGE_SLACK_M = 0.25
#: A spoofed vehicle is planned at its radio estimate only when that is better than this
#: (metres of expected error); else at its last fix, frozen all the same.
ESTIMATE_SPREAD_M = 0.5


#: ``detector(spec, positions_m (n, 3), quality (n, n), known (n, n), slack_m (n, n),
#: c2_alive (n,), ignore, noise)`` -> findings; ``quality[i, j]`` is how well receiver i
#: hears transmitter j (0: not), ``known[i, j]`` whether i's table is evidence about the pair
#: (i, j), ``slack_m`` how far a pair may have moved since (see :class:`Motion`); ``ignore``
#: vehicles are neither judged nor used.
Detector = Callable[[GameSpec, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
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
                   known: np.ndarray, slack_m: np.ndarray, alive: np.ndarray,
                   ignore: tuple[int, ...], noise: float) -> list[Finding]:
    """The model's detectors (:mod:`groundstation.model.spoof_detection`) as a :data:`Detector`.

    Only pairs some ``known`` table speaks for are evidence, each with its ``slack_m``.
    Flooding first (C2 up, mesh silent both ways, a known link predicted even ``slack_m``
    farther apart), then spoofing among the others (fix against the known tables' radio
    ranges, GNSS noise the largest team's), then jamming among the rest (a link of model
    weight at ``slack_m`` farther of at least ``silent_weight(noise)`` that neither end
    hears, by a known table).
    """
    ids, team = spec.vehicle_ids, spec.team_array
    x = np.asarray(positions_m, dtype=float)
    k = np.asarray(known, dtype=bool)
    either = k | k.T
    slack_m = np.maximum(slack_m, np.asarray(slack_m).T)  # one interval per pair: the wider
    floor = silent_weight(noise)
    expected = expected_links(x, team, spec.links, floor, slack_m) & either
    flooded = detect_flooding(quality, alive, expected)
    out = [Finding(AlertKind.FLOODING, (ids[i],),
                   {"silent_links": float(expected[i].sum())},
                   f"{ids[i]} answers on C2 but hears no one and no one hears it "
                   f"({int(expected[i].sum())} predicted links silent): planned as removed")
           for i in flooded]
    skip = set(ignore) | set(flooded)
    spoofs = detect_spoofing(x, np.where(k, quality, 0.0), team, spec.links, noise, ignore=skip,
                             fix_noise_m=max(spec.gnss_noise_m, default=0.02), slack_m=slack_m)
    for sv in spoofs:
        v, est = ids[sv.index], np.array(sv.estimate_enu_m)
        err = float(np.linalg.norm(x[sv.index] - est))
        ev = {"residual_m": sv.residual_m, "threshold_m": sv.threshold_m, "fix_error_m": err,
              "ranges": float(len(sv.ranges)), "disagreeing_links": float(len(sv.disagreeing))}
        if np.isfinite(sv.estimate_spread_m):
            ev["estimate_spread_m"] = sv.estimate_spread_m
        ev.update({f"range_{ids[j]}_m": r for j, r in sv.ranges})
        out.append(Finding(AlertKind.SPOOFING, (v,), ev,
                           f"{v}'s fix is {err:.2f} m from where {len(sv.ranges)} radio ranges "
                           f"put it (residual {sv.residual_m:.2f} m > {sv.threshold_m:.2f} m): "
                           "frozen", sv.estimate_enu_m, sv.estimate_spread_m))
    w = spec.weights(x)
    d = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=2)
    for i, j in detect_jamming(x, quality, team, spec.links, floor, slack_m=slack_m,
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
    (alive, fresh, not removed), the findings and the positions they were judged at."""

    known: np.ndarray
    judged: frozenset[int]
    findings: list[Finding]
    positions_m: np.ndarray


def scan(spec: GameSpec, observed: Mapping[str, Observed], known: np.ndarray | None,
         detector: Detector, quality_noise: float, fresh_s: float = FRESH_S,
         slack_m: np.ndarray | None = None) -> Evidence:
    """Run ``detector`` on the network as observed: reported positions (:func:`assemble`),
    the reported qualities (:func:`quality_matrix`), C2 liveness; dead and unknown
    vehicles, and those heard last more than ``fresh_s`` ago, are neither examined nor used.
    ``known`` (default: every table) says which table speaks for which pair, ``slack_m``
    (default 0) how far each pair may have moved since."""
    seen, ids = assemble(spec, observed), spec.vehicle_ids
    n = len(ids)
    old = {i for i, v in enumerate(ids) if v in observed and observed[v].age_s > fresh_s}
    gone = set(seen.faults.removed) | old
    k = np.ones((n, n), dtype=bool) if known is None else np.asarray(known, dtype=bool).copy()
    np.fill_diagonal(k, False)
    for i in gone:
        k[i, :] = k[:, i] = False
    alive = np.array([v in observed and observed[v].alive and i not in old
                      for i, v in enumerate(ids)])
    slack = np.zeros((n, n)) if slack_m is None else np.asarray(slack_m, dtype=float)
    findings = detector(spec, seen.positions_m, quality_matrix(spec, observed), k, slack, alive,
                        tuple(sorted(gone)), quality_noise)
    return Evidence(k, frozenset(i for i in range(n) if i not in gone), findings,
                    seen.positions_m)


def frozen_at(f: Finding, fix_enu_m: Vec3) -> Vec3:
    """Where a spoofed vehicle is planned (and shown): its radio estimate when that is better
    than ``ESTIMATE_SPREAD_M``, else its last fix (a poor estimate would move others into
    its true place as surely as the lie)."""
    if f.estimate_enu_m is not None and f.estimate_spread_m <= ESTIMATE_SPREAD_M:
        return f.estimate_enu_m
    return fix_enu_m


def own_spoofs(findings: Iterable[Finding], observed: Mapping[str, Observed]
               ) -> tuple[dict[str, Vec3], dict[str, Vec3]]:
    """Spoofed vehicles among ``findings``: those frozen, at :func:`frozen_at`, and those of a
    team spoofed as a whole, with their team's offset (their setpoints go out in their fix
    frame, :func:`~groundstation.planner.team_spoof.in_fix_frame`)."""
    found = [f for f in findings if f.kind is AlertKind.SPOOFING and f.targets[0] in observed]
    return ({f.targets[0]: frozen_at(f, observed[f.targets[0]].position_enu_m) for f in found
             if f.offset_enu_m is None}, {f.targets[0]: f.offset_enu_m for f in found if f.offset_enu_m})


def defend(spec: GameSpec, observed: Mapping[str, Observed], findings: Iterable[Finding],
           fade_weight: float = 0.0) -> View:
    """The :class:`View` to plan on once ``findings`` are accounted for, as the paper plays
    each attack: each finding counts as its attack kind's effect on the network (the
    alert's row of :data:`groundstation.attack_kinds.PLAYS`, the effect of the model's
    row), on top of :func:`assemble`'s cut of unheard links (``fade_weight`` as there): a
    spoofed vehicle is frozen, a flooded one removed, a jammed link cut. A finding that
    carries a good radio estimate of its vehicle places it there (:func:`frozen_at`); one
    that carries its team's common offset places it at its fix minus the offset and leaves
    it free to move (:mod:`groundstation.planner.team_spoof`)."""
    ids = spec.vehicle_ids
    findings = list(findings)
    obs = shifted(observed, {f.targets[0]: f.offset_enu_m for f in findings
                             if f.offset_enu_m is not None})
    found = []
    for f in findings:
        if f.offset_enu_m is not None:
            continue
        play = by_alert(f.kind)
        if play is None or not all(v in ids for v in f.targets):
            continue
        if play.target is TargetShape.VEHICLE:
            if f.targets[0] not in obs:
                continue
            o = obs[f.targets[0]]
            obs[f.targets[0]] = replace(o, position_enu_m=frozen_at(f, o.position_enu_m))
        found.append((play.kind, [ids.index(v) for v in f.targets]))
    view = assemble(spec, obs, fade_weight)
    return replace(view, faults=view.faults | effects(found))


class Watch:
    """A planner's detection: :class:`Motion`, :func:`scan` with its ``detector`` and a
    :class:`Confirmer`, fed with observations at any rate; :attr:`active` is what the next
    plan accounts for. Thread-safe (the planner scans from its streamer and at its slots)."""

    def __init__(self, spec: GameSpec, detector: Detector, quality_noise: float,
                 speedup: float = 1.0) -> None:
        self.spec, self.detector, self.quality_noise = spec, detector, quality_noise
        lag_s = WALL_LAG_S * speedup  # a busy host's delays are wall time
        self.motion = Motion(spec.vehicle_ids, PAIR_LAG_S + lag_s,
                             REFRESH_S + REFRESH_WALL_S * speedup, noisy=quality_noise > 0)
        self.book = Confirmer(CONFIRM_S + lag_s, CLEAR_S + lag_s)
        self.teams = TeamWatch(spec, quality_noise)
        self.drift = DriftWatch(spec, quality_noise)
        self.lock = threading.Lock()

    def scan(self, observed: Mapping[str, Observed], t_s: float,
             k: int) -> tuple[list[Finding], list[Finding]]:
        """Scan the observations at mission time ``t_s`` (alerts raised now are for update
        ``k``); returns (newly raised, cleared). A whole team's common offset is fitted first
        (:mod:`groundstation.planner.team_spoof`) on the known pairs; when significant,
        the detector judges the spoofed team at its fixes minus the offset, so the honest
        team's robots (whose cross-team links all disagree with the raw fixes) are not blamed."""
        with self.lock:
            known, slack = self.motion.update(observed, t_s)
            ids = self.spec.vehicle_ids
            gone = [i for i, v in enumerate(ids) if v not in observed
                    or not observed[v].alive or observed[v].age_s > FRESH_S]
            team = self.teams.scan(observed, assemble(self.spec, observed).positions_m,
                                   quality_matrix(self.spec, observed), known, slack, gone, t_s)
            offsets = {f.targets[0]: f.offset_enu_m for f in team}
            offsets |= {f.targets[0]: f.offset_enu_m for f in self._active()
                        if f.offset_enu_m is not None and f.targets[0] not in offsets}
            ev = scan(self.spec, shifted(observed, offsets), known, self.detector,
                      self.quality_noise, slack_m=slack)
            found = {f.targets[0] for f in ev.findings if f.kind is AlertKind.SPOOFING}
            ev.findings.extend(self.drift.scan(  # a lie too slow for one scan, accumulated
                observed, ev.positions_m, quality_matrix(self.spec, observed), ev.known, slack,
                set(range(len(ids))) - ev.judged, skip=found | set(offsets)))
            # a team's offset is no robot's own lie; a liar's fix predicts no jammed link
            lying = {f.targets[0] for f in [*ev.findings, *self.book.active.values()]
                     if f.kind is AlertKind.SPOOFING and f.offset_enu_m is None}
            ev = replace(ev, findings=[
                f for f in ev.findings
                if not (f.kind is AlertKind.SPOOFING and f.targets[0] in offsets)
                and not (f.kind is AlertKind.JAMMING and set(f.targets) & lying)] + team)

            pair = np.maximum(slack, slack.T)
            either = ev.known | ev.known.T
            up = expected_links(ev.positions_m, self.spec.team_array, self.spec.links,
                                silent_weight(self.quality_noise), pair) & either

            def judged(f: Finding) -> bool:
                """Could this scan have seen ``f``? Not with a vehicle gone, too few calm
                known pairs for a spoof, or a link (or every link) too uncertain to miss."""
                idx = [ids.index(v) for v in f.targets if v in ids]
                if len(idx) != len(f.targets) or not set(idx) <= ev.judged:
                    return False
                i = idx[0]
                if f.offset_enu_m is not None:  # a team's offset: a fit that could see it
                    return self.teams.judged(i, float(np.linalg.norm(f.offset_enu_m)))
                if f.kind is AlertKind.SPOOFING:
                    calm = either[i] & (pair[i] <= JUDGE_SLACK_M)
                    return int(calm.sum()) >= MIN_SLOPED_LINKS
                if f.kind is AlertKind.JAMMING:
                    return bool(up[i, idx[1]])
                return bool(up[i].any())

            return self.book.update(ev.findings, t_s, k, judged)

    def _active(self) -> list[Finding]:
        return [self.teams.current(f) for f in self.book.active.values()]

    @property
    def active(self) -> list[Finding]:
        """The findings in force (raised and not cleared); a team's offset as last determined."""
        with self.lock:
            return self._active()

    def raised_for(self, f: Finding, default: int) -> int:
        """The update a cleared ``f`` had been raised for (``default`` if unknown); forgets it."""
        with self.lock:
            return self.book.since.pop(f.key, default)
