"""What happened, from the logs resampled on a grid (pure): vehicles and links lost and back,
isolated nodes, suspected spoofs (the planners' detector on the logged fixes and tables),
and what the logs say themselves (modes, notes, alerts, the adversary's reports, damage).
"""

from __future__ import annotations

import logging

import numpy as np

from groundstation.analyze.logdata import Event, Grid, LogData
from groundstation.analyze.timeline import _fixes, _held, _tables, _weights
from groundstation.model.links import LinkModel
from groundstation.model.multilateration import MultilaterationCache
from groundstation.model.silence_detection import silent_weight
from groundstation.model.spoof_detection import flag_spoofing, locate

log = logging.getLogger(__name__)

#: Every ``Event.kind`` :func:`events` emits (``note``: a vehicle note of another kind,
#: e.g. ``signing_rejected``, with that kind in its detail).
EVENT_KINDS = (
    "vehicle_lost", "vehicle_back", "link_lost", "link_back", "node_isolated", "node_back",
    "spoof_suspected", "spoof_cleared", "mode", "failsafe", "statustext", "armed", "disarmed",
    "note", "alert", "adversary", "damage",
)
#: The kinds that need a link law (they compare the links heard with those the law predicts
#: from the fixes); :func:`events` without one gives the others only.
LAW_EVENT_KINDS = ("link_lost", "link_back", "node_isolated", "node_back", "spoof_suspected",
                   "spoof_cleared")
_NOTE_KINDS = ("failsafe", "statustext", "armed", "disarmed")
#: Smallest model weight of a link whose silence in both tables is a link_lost event.
LINK_MIN_WEIGHT = 0.1
_EPS = 1e-9


def _runs(flag: np.ndarray, hold: int) -> list[tuple[int, int]]:
    """Runs ``[start, end)`` of True in ``flag`` (g,) at least ``hold`` long."""
    d = np.diff(np.concatenate([[0], np.asarray(flag, dtype=int), [0]]))
    return [(int(s), int(e)) for s, e in zip(np.nonzero(d == 1)[0], np.nonzero(d == -1)[0],
                                             strict=True) if e - s >= hold]


def _in_force(grid: Grid, data: LogData) -> tuple[np.ndarray, np.ndarray]:
    """Times (n, g) of each vehicle's fix in force at each grid time (NaN: none), and how
    far (g, n, n) each pair may have moved since the oldest of the two fixes and two tables
    compared at that time (the path length of both ends' fixes since then)."""
    n, g = grid.present.shape
    t = grid.t_s
    tf, tt = np.full((n, g), np.nan), np.full((n, g), np.nan)
    paths: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for i, v in enumerate(grid.vehicle_ids):
        if v not in data.vehicles:
            continue
        ft, fx = _fixes(v, data.vehicles[v])
        for times, into in ((ft, tf), (_tables(v, data.vehicles[v])[0], tt)):
            k, ok = _held(times, t, grid.lost_after_s)
            into[i, ok] = times[k[ok]]
        if ft.size >= 2:
            paths[i] = ft, np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(fx, axis=0),
                                                                            axis=1))])
    oldest = np.fmin(tf, tt)
    start = np.fmin(oldest[:, None, :], oldest[None, :, :])  # (n, n, g)
    start = np.where(np.isnan(start), t[None, None, :], start)
    moved = np.zeros((n, n, g))
    for i, (ft, cum) in paths.items():
        moved[i] = np.interp(t, ft, cum)[None, :] - np.interp(start[i], ft, cum)
    slack = np.transpose(moved + np.transpose(moved, (1, 0, 2)), (2, 0, 1))
    slack[:, np.arange(n), np.arange(n)] = 0.0
    return tf, slack


def events(grid: Grid, data: LogData, links: LinkModel | None, quality_noise: float = 0.02,
           hold_steps: int = 2, link_min_weight: float = LINK_MIN_WEIGHT) -> list[Event]:
    """What happened, sorted by time (kinds: :data:`EVENT_KINDS`).

    From the grid: ``vehicle_lost``/``vehicle_back`` when a vehicle's presence changes after
    it first appeared; ``link_lost``/``link_back`` for a link of model weight at least
    ``silent_weight(quality_noise)`` (each pair taken as much farther apart as its ends may
    have moved since the fixes and tables compared) that neither end hears, both tables in
    force and neither end isolated or suspected; ``node_isolated``/``node_back`` for a
    present vehicle whose table is in force, which hears no one and no one hears while a
    link is predicted for it; ``spoof_suspected``/``spoof_cleared`` when ``detect_spoofing``
    flags its fix against the measured qualities (with the same motion slack). These count
    when they last ``hold_steps`` grid steps or more, stamped at the run's first step and
    the return at the first step after it. From the logs, within the grid's span: ``mode``,
    the vehicles' notes (``failsafe``, ``statustext``, ``armed``, ``disarmed``, else
    ``note``), ``alert``, ``adversary``; and ``damage``, which logs carry without a time,
    at the grid's first step.

    Parameters
    ----------
    grid : Grid
        From :func:`resample` of ``data``.
    data : LogData
        The logs (for modes, notes, alerts, adversary reports, damage, fix and table times).
    links : LinkModel or None
        The link law; None (unknown): no event of :data:`LAW_EVENT_KINDS`.
    quality_noise : float
        Standard deviation of a measured quality.
    hold_steps : int
        Grid steps a link, node or spoof finding must last to be reported.
    link_min_weight : float
        Smallest model weight of a link whose silence is an event (a link that weak fades).

    Returns
    -------
    list of Event
        Sorted by time, then by kind in the order of :data:`EVENT_KINDS`.
    """
    if hold_steps < 1:
        raise ValueError(f"hold_steps must be at least 1, got {hold_steps}")
    ids, t, pres = grid.vehicle_ids, grid.t_s, grid.present
    out: list[Event] = []
    tf, slack = _in_force(grid, data)
    for i, v in enumerate(ids):
        last = None  # the last fix before it was lost
        for k in np.nonzero(np.diff(pres[i].astype(int)))[0] + 1:
            if pres[i, k - 1]:
                last = float(tf[i, k - 1])
                out.append(Event(float(t[k]), "vehicle_lost", (v,),
                                 f"no fix for {grid.lost_after_s:g} s (last at {last:.2f} s)"))
            elif last is not None:
                out.append(Event(float(t[k]), "vehicle_back", (v,),
                                 f"fix again, {tf[i, k] - last:.1f} s after the last"))
    if links is not None:
        out += _link_events(grid, links, tf, slack, quality_noise, hold_steps, link_min_weight)
    out += _log_events(grid, data)
    order = {k: r for r, k in enumerate(EVENT_KINDS)}
    return sorted(out, key=lambda ev: (ev.t_s, order[ev.kind], ev.vehicles))


def _link_events(grid: Grid, links: LinkModel, tf: np.ndarray, slack: np.ndarray,
                 quality_noise: float, hold_steps: int, link_min_weight: float) -> list[Event]:
    """The events that need the link law (:data:`LAW_EVENT_KINDS`), as :func:`events` says."""
    ids, team, t, pres = grid.vehicle_ids, np.asarray(grid.team_index), grid.t_s, grid.present
    n, g = pres.shape
    out: list[Event] = []
    q = grid.quality
    inforce = ~np.isnan(q).all(axis=2)  # (g, n)
    judged = pres.T & inforce
    heard = np.nan_to_num(q, nan=0.0) > 0
    w = _weights(grid.positions_enu_m, team, links, slack)
    both = pres.T[:, :, None] & pres.T[:, None, :]
    predicted = (w >= max(silent_weight(quality_noise), link_min_weight)) & both
    isolated = judged & ~heard.any(axis=2) & ~heard.any(axis=1) & predicted.any(axis=2)
    spoof = np.zeros((g, n), dtype=bool)
    verdicts = {}
    x = np.transpose(grid.positions_enu_m, (1, 0, 2))
    steps, flagged = [], []
    last: tuple = ()  # the previous step's inputs and findings: held samples repeat them
    for k in range(g):
        idx = np.nonzero(pres[:, k])[0]
        if idx.size < 4 or not heard[k][np.ix_(idx, idx)].any():
            continue
        sub = np.ix_(idx, idx)
        inputs = (idx, x[k, idx], np.nan_to_num(q[k][sub], nan=0.0), slack[k][sub])
        if not (last and all(np.array_equal(a, b) for a, b in zip(inputs, last[0],
                                                                   strict=True))):
            last = inputs, flag_spoofing(inputs[1], inputs[2], team[idx], links, quality_noise,
                                         slack_m=inputs[3])
        steps.append((k, idx))
        flagged.append(last[1])
    cache = MultilaterationCache()  # every step's flagged robots in one batch, repeats once
    for (k, idx), found in zip(steps, locate(flagged, cache), strict=True):
        for sv in found:
            spoof[k, idx[sv.index]] = True
            verdicts[k, int(idx[sv.index])] = sv
    if cache.solved or cache.refused:
        log.info("spoof detection: %d flagged robot-steps, %d multilaterated, %d repeats of "
                 "earlier inputs, %d refused (non-finite or absurd inputs)",
                 sum(map(len, flagged)), cache.solved, cache.hits, cache.refused)
    for i, v in enumerate(ids):
        for s, e in _runs(isolated[:, i], hold_steps):
            out.append(Event(float(t[s]), "node_isolated", (v,), "hears no one and no one hears"
                             f" it ({int(predicted[s, i].sum())} links predicted)"))
            if e < g:
                why = ("no longer judged (lost or no table in force)" if not judged[e, i] else
                       "no link predicted" if not predicted[e, i].any() else "heard again")
                out.append(Event(float(t[e]), "node_back", (v,), why))
        for s, e in _runs(spoof[:, i], hold_steps):
            sv = verdicts[s, i]
            out.append(Event(float(t[s]), "spoof_suspected", (v,),
                             f"fix off its radio ranges: residual {sv.residual_m:.2f} m > "
                             f"{sv.threshold_m:.2f} m over {len(sv.ranges)} ranges"))
            if e < g:
                out.append(Event(float(t[e]), "spoof_cleared", (v,), "fix agrees with its ranges"
                                 if pres[i, e] else "no longer judged (lost)"))
    off = isolated | spoof
    silent = (predicted & (inforce[:, :, None] & inforce[:, None, :]) & ~heard
              & ~np.transpose(heard, (0, 2, 1)) & ~(off[:, :, None] | off[:, None, :]))
    for i, j in zip(*np.nonzero(np.triu(silent.any(axis=0), 1)), strict=True):
        pair = (ids[i], ids[j])
        for s, e in _runs(silent[:, i, j], hold_steps):
            d = float(np.linalg.norm(x[s, i] - x[s, j]))
            out.append(Event(float(t[s]), "link_lost", pair, f"model weight {w[s, i, j]:.2f} at "
                             f"{d:.1f} m but neither end hears the other"))
            if e >= g:
                continue
            why = ("no longer judged (an end lost, without a table, isolated or suspected)"
                   if not (judged[e, i] and judged[e, j]) or off[e, i] or off[e, j] else
                   f"heard again ({q[e, i, j]:.2f} / {q[e, j, i]:.2f})"
                   if heard[e, i, j] or heard[e, j, i] else
                   f"no longer predicted (model weight {w[e, i, j]:.2f})")
            out.append(Event(float(t[e]), "link_back", pair, why))
    return out


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _log_events(grid: Grid, data: LogData) -> list[Event]:
    """Modes, notes, alerts, adversary reports within the grid's span, and damage."""
    t = grid.t_s
    step = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    out: list[Event] = []
    for v in grid.vehicle_ids:
        log = data.vehicles.get(v)
        if log is None:
            continue
        prev = None
        for ts, mode in sorted(log.modes, key=lambda m: m[0]):
            if mode != prev:
                out.append(Event(float(ts), "mode", (v,), f"{prev} -> {mode}" if prev else
                                 f"starts in {mode}"))
            prev = mode
        failsafes = {(ts, detail) for ts, kind, detail in log.notes if kind == "failsafe"}
        for ts, kind, detail in log.notes:
            if kind == "statustext" and (ts, detail) in failsafes:
                continue  # the same text, already told as the failsafe it is
            ev = kind if kind in _NOTE_KINDS else "note"
            text = _one_line(detail) if ev != "note" else _one_line(f"{kind}: {detail}")
            out.append(Event(float(ts), ev, (v,), text))
    for a in data.alerts:
        out.append(Event(float(a.t_s), "alert", tuple(a.targets),
                         _one_line(f"{a.team} planner: {a.kind} "
                                   f"{'raised' if a.active else 'cleared'}: {a.text}")))
    state: dict[tuple[str, tuple[str, ...]], bool] = {}
    for ts, action, targets, active in data.adversary:  # reports repeat: keep the changes
        key = (action, tuple(targets))
        if state.get(key, False) != active:
            out.append(Event(float(ts), "adversary", tuple(targets),
                             f"{action} {'started' if active else 'stopped'}"))
        state[key] = active
    out = [e for e in out if t[0] - _EPS <= e.t_s < t[-1] + max(step, _EPS)]
    for d in data.damage:
        out.append(Event(float(t[0]), "damage", (), _one_line(
            f"{d.source}: {d.skipped_bytes} bytes skipped at offset {d.offset} ({d.reason})")))
    return out


