"""A whole team spoofed: its common offset, which team it is, and how it is planned (no I/O).

:func:`groundstation.model.team_offset.estimate_team_offset` fits the offset of each team's
fixes relative to the others' on the cross-team links; only the relative offset is
observable. Which team's fixes moved is told by the planner's own vehicles: their reported
velocities come from their inertial navigation, not from the GNSS receiver, so a fix that
moves unlike the integrated velocity moved for a reason the vehicle's motion does not explain.
A planner attributes the offset to its own team when its own vehicles' fixes drift along the
offset that way (:data:`UNEXPLAINED_M_S`), else to the other team (whose fixes then disagree
with ranges that agree with ours).

Planning needs no attribution: lambda_2 depends only on distances, so the spoofed team's
robots are planned at their fixes minus the offset, which puts every robot in the frame of
the honest team's fixes (:func:`shifted`). A planner whose own team is spoofed sends its
setpoints in its vehicles' fix frame, ``setpoint = desired + offset`` (:func:`in_fix_frame`),
with the latest offset, so a growing offset does not drag the bodies away from the plan.
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np

from groundstation.believed import TEAM_OFFSET_EVIDENCE, Observed
from groundstation.model.spec import GameSpec
from groundstation.model.team_offset import (
    MIN_OFFSET_LINKS,
    TeamOffset,
    estimate_team_offset,
    mirrored,
)
from groundstation.planner.alerts import Finding
from groundstation.protocol.vocab import AlertKind, Vec3

log = logging.getLogger(__name__)

#: Mission seconds over which a vehicle's fix displacement is compared with its integrated
#: reported velocity: long enough for the GNSS noise at both ends (2 cm) to count for under
#: 1 cm/s.
ATTRIBUTE_WINDOW_S = 3.0
#: Mean unexplained fix speed (m/s, along the offset) above which a team's own fixes are the
#: ones that moved: sampling the velocity at the scans (4 per mission s) and the noise of the
#: fixes leave about 1 cm/s over the window; a drag counterfeit moves at 0.1-0.5 m/s (at 0.15
#: m/s and a 1 s window, a team dragged at 0.11 m/s blamed the other team, kept its setpoints
#: out of its fix frame, and its bodies were dragged apart: 59-61% of the calm drill).
UNEXPLAINED_M_S = 0.06
#: Metres added to the offset's threshold of ``k_sigma`` spreads: the offset a whole team seems
#: to have while it moves and the tables lag its fixes (1 m/s x PAIR_LAG_S + WALL_LAG_S x 2).
OFFSET_FLOOR_M = 0.3
#: Mission seconds another team's offset is kept without a determined fit.
OTHER_OFFSET_S = 1.0


@dataclass(frozen=True)
class TeamVerdict:
    """One scan's team-offset picture: the fit of each team (label -> :class:`TeamOffset`),
    the spoofed team's label (None: no significant offset), its offset and whether it is the
    planner's own team (its vehicles' fixes drift as the offset grows); ``own_team`` the
    label of the planner's team (None: no vehicle reports a velocity)."""

    fits: Mapping[int, TeamOffset]
    spoofed: int | None
    offset_enu_m: Vec3
    own: bool
    unexplained_m_s: float
    own_team: int | None = None


class OwnMotion:
    """Fix displacement against integrated reported velocity, per vehicle that reports one
    (the planner's own), over :data:`ATTRIBUTE_WINDOW_S` mission seconds. Not thread-safe
    (the :class:`~groundstation.planner.defence.Watch` holds its lock)."""

    def __init__(self, window_s: float = ATTRIBUTE_WINDOW_S) -> None:
        self.window_s = window_s
        self.hist: dict[str, deque[tuple[float, np.ndarray, np.ndarray]]] = {}

    def update(self, observed: Mapping[str, Observed], t_s: float) -> None:
        for v, o in observed.items():
            if o.velocity_enu_m_s is None:
                continue
            h = self.hist.setdefault(v, deque())
            h.append((t_s, np.array(o.position_enu_m, dtype=float),
                      np.array(o.velocity_enu_m_s, dtype=float)))
            while len(h) > 2 and h[1][0] <= t_s - self.window_s:
                h.popleft()

    def unexplained_m_s(self, ids: Sequence[str]) -> np.ndarray | None:
        """(3,) mean over ``ids`` of (fix displacement - integrated velocity) / span, m/s;
        None when none of them has samples over half the window."""
        rates = []
        for v in ids:
            h = self.hist.get(v)
            if not h or h[-1][0] - h[0][0] < 0.5 * self.window_s:
                continue
            t = np.array([s[0] for s in h])
            vel = np.array([s[2] for s in h])
            moved = np.trapezoid(vel, t, axis=0)
            rates.append((h[-1][1] - h[0][1] - moved) / (t[-1] - t[0]))
        return np.mean(rates, axis=0) if rates else None


def team_verdict(spec: GameSpec, positions_m: np.ndarray, quality: np.ndarray,
                 usable: np.ndarray, slack_m: np.ndarray, ignore: Sequence[int], noise: float,
                 own_motion: OwnMotion) -> TeamVerdict:
    """Fit every team's offset (:func:`estimate_team_offset` on the ``usable`` pairs, each
    weighted down by its ``slack_m``) and
    attribute a significant one: the planner's own team (the team whose vehicles report
    velocities) when its fixes drift along its offset faster than :data:`UNEXPLAINED_M_S`,
    else the other team whose offset is the most significant, else the own team."""
    team = spec.team_array
    labels = [int(t) for t in np.unique(team)]
    fits = {t: estimate_team_offset(positions_m, quality, team, spec.links, noise, t,
                                    fix_noise_m=max(spec.gnss_noise_m, default=0.02),
                                    floor_m=OFFSET_FLOOR_M, usable=usable, ignore=ignore,
                                    slack_m=slack_m)
            for t in labels[:1 if len(labels) == 2 else None]} if len(labels) > 1 else {}
    if len(labels) == 2:  # two teams: one fit, seen from either side
        fits[labels[1]] = mirrored(fits[labels[0]], labels[1])
    ids = spec.vehicle_ids
    own_ids = [v for v in own_motion.hist]
    own = next((int(team[ids.index(v)]) for v in own_ids if v in ids), None)
    sig = {t: f for t, f in fits.items() if f.significant}
    rate = 0.0
    if own is not None and own in fits:
        u = own_motion.unexplained_m_s([v for v in own_ids if v in ids
                                        and team[ids.index(v)] == own])
        o = np.array(fits[own].offset_enu_m)
        if u is not None and fits[own].offset_m > 0:
            rate = float(u @ o / fits[own].offset_m)
    if not sig:
        return TeamVerdict(fits, None, (0.0, 0.0, 0.0), False, rate, own)
    if own in sig and rate > UNEXPLAINED_M_S:
        spoofed = own
    else:
        others = [t for t in sig if t != own]
        spoofed = (max(others, key=lambda t: sig[t].offset_m / sig[t].threshold_m)
                   if others else own)
    return TeamVerdict(fits, spoofed, sig[spoofed].offset_enu_m if spoofed is not None
                       else (0.0, 0.0, 0.0), spoofed == own, rate, own)


def team_findings(spec: GameSpec, verdict: TeamVerdict) -> list[Finding]:
    """One spoofing finding per robot of the spoofed team, each carrying the common offset
    (``Finding.offset_enu_m``; evidence :data:`~groundstation.believed.TEAM_OFFSET_EVIDENCE`
    and the fit's numbers)."""
    if verdict.spoofed is None:
        return []
    f = verdict.fits[verdict.spoofed]
    names = [v for v, t in zip(spec.vehicle_ids, spec.team_array, strict=True)
             if int(t) == verdict.spoofed]
    team_name = spec.team_names[verdict.spoofed]
    e, n, u = f.offset_enu_m
    ev = {TEAM_OFFSET_EVIDENCE: f.offset_m, "offset_e_m": e, "offset_n_m": n, "offset_u_m": u,
          "spread_m": f.spread_m, "threshold_m": f.threshold_m, "cross_links": float(f.links),
          "explained": f.explained, "unexplained_m_s": verdict.unexplained_m_s}
    text = (f"team {team_name}'s fixes are {f.offset_m:.2f} m off where {f.links} cross-team "
            f"radio ranges put them (one common offset, {f.explained:.0%} of the disagreement "
            f"explained; threshold {f.threshold_m:.2f} m): planned shifted back"
            + (", setpoints sent in its fix frame" if verdict.own else ""))
    return [Finding(AlertKind.SPOOFING, (v,), dict(ev), f"{v}: {text}",
                    offset_enu_m=f.offset_enu_m) for v in names]


def determined(fit: TeamOffset) -> bool:
    """Whether a fit pins the offset down: enough links and a finite spread."""
    return fit.links >= MIN_OFFSET_LINKS and bool(np.isfinite(fit.spread_m))


def with_offset(f: Finding, good: Mapping[int, tuple[TeamOffset, float]], spec: GameSpec,
                own_team: int | None, t_s: float) -> Finding:
    """``f`` (a team finding) carrying the latest determined offset of its team (``good``:
    team label -> fit and its mission time); the alert keeps the numbers it was raised with,
    the plan and the setpoints follow the offset as it grows. Another team's offset lapses
    to zero after :data:`OTHER_OFFSET_S` without a determined fit: its own planner corrects
    the tracks it publishes once it sees the offset, and a stale shift would count twice."""
    if f.offset_enu_m is None or f.targets[0] not in spec.vehicle_ids:
        return f
    t = int(spec.team_array[spec.vehicle_ids.index(f.targets[0])])
    if t not in good:
        return f
    fit, at_s = good[t]
    if t != own_team and t_s - at_s > OTHER_OFFSET_S:
        return replace(f, offset_enu_m=(0.0, 0.0, 0.0))
    return replace(f, offset_enu_m=fit.offset_enu_m)


def shifted(observed: Mapping[str, Observed], offsets: Mapping[str, Vec3]) -> dict[str, Observed]:
    """The observations with each vehicle of ``offsets`` placed at its fix minus its offset."""
    out = dict(observed)
    for v, o in offsets.items():
        if v in out:
            p = np.subtract(out[v].position_enu_m, o)
            out[v] = replace(out[v], position_enu_m=(float(p[0]), float(p[1]), float(p[2])))
    return out


def in_fix_frame(target_enu_m: Vec3, offset_enu_m: Vec3 | None, sign: float = 1.0) -> Vec3:
    """A setpoint for a vehicle whose fixes are offset: ``desired + offset`` (its controller
    closes the gap between its fix and the setpoint, so its body reaches ``desired``);
    ``sign`` -1: back from its fix frame, ``fix - offset`` (where it is shown and planned)."""
    if offset_enu_m is None:
        return target_enu_m
    p = np.add(target_enu_m, sign * np.asarray(offset_enu_m, dtype=float))
    return float(p[0]), float(p[1]), float(p[2])


def log_verdict(spec: GameSpec, verdict: TeamVerdict) -> None:
    """One debug line per team's fit (the diagnostics of a scan)."""
    for t, fit in verdict.fits.items():
        log.debug("team offset of %s: %.2f m (%s) spread %.3f m threshold %.2f m, %d links, "
                  "%.0f%% explained, own unexplained %.2f m/s; spoofed: %s",
                  spec.team_names[t], fit.offset_m, ", ".join(f"{c:.2f}" for c in fit.offset_enu_m),
                  fit.spread_m, fit.threshold_m, fit.links, 100 * fit.explained,
                  verdict.unexplained_m_s, verdict.spoofed)


class TeamWatch:
    """A :class:`~groundstation.planner.defence.Watch`'s team offsets, scan after scan: the own
    vehicles' motion, the latest verdict and each team's latest determined fit. Not
    thread-safe (the Watch holds its lock)."""

    def __init__(self, spec: GameSpec, quality_noise: float) -> None:
        self.spec, self.quality_noise = spec, quality_noise
        self.own_motion = OwnMotion()
        self.verdict = TeamVerdict({}, None, (0.0, 0.0, 0.0), False, 0.0)
        self.good: dict[int, tuple[TeamOffset, float]] = {}  # label -> latest determined fit
        self.t_s = 0.0

    def scan(self, observed: Mapping[str, Observed], positions_m: np.ndarray,
             quality: np.ndarray, known: np.ndarray, slack_m: np.ndarray,
             gone: Sequence[int], t_s: float) -> list[Finding]:
        """Fit the teams' offsets at mission time ``t_s`` (``positions_m`` the fixes,
        ``quality`` the tables, only the ``known`` pairs, each weighted down by its
        ``slack_m``, ``gone`` vehicles left out); the findings of a significant one."""
        self.own_motion.update(observed, t_s)
        self.t_s = t_s
        self.verdict = team_verdict(self.spec, positions_m, np.where(known, quality, 0.0),
                                    np.asarray(known, dtype=bool), slack_m, gone,
                                    self.quality_noise, self.own_motion)
        self.good |= {t: (f, t_s) for t, f in self.verdict.fits.items() if determined(f)}
        log_verdict(self.spec, self.verdict)
        return team_findings(self.spec, self.verdict)

    def judged(self, vehicle: int, offset_m: float = 0.0) -> bool:
        """Could the latest scan have seen an offset of ``offset_m`` of ``vehicle``'s team:
        enough links, and a threshold below it? A formation in motion widens the fit's
        spread; a scan that could not see the offset raised must not clear it (the shift
        would drop and the bodies jump by the offset)."""
        fit = self.verdict.fits.get(int(self.spec.team_array[vehicle]))
        return fit is not None and fit.links >= MIN_OFFSET_LINKS and fit.threshold_m < offset_m

    def current(self, f: Finding) -> Finding:
        """``f`` with its team's latest offset (:func:`with_offset`)."""
        return with_offset(f, self.good, self.spec, self.verdict.own_team, self.t_s)
