"""The network's story from its logs (pure: arrays in, arrays out): the logs resampled on one
time grid, lambda_2 over time from the positions and from the measured link qualities, a
per-vehicle summary and truth against belief (the events: :mod:`groundstation.analyze.events`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from groundstation.analyze.logdata import Grid, LogData, VehicleLog
from groundstation.model.graph import lambda2
from groundstation.model.links import LinkModel, weight

MAX_GRID_STEPS = 200_000  # 27 h at 2 Hz; more is a time stamp gone wrong, not a mission
#: Metres a fix must leave the last counted point to count as travel (above GNSS jitter).
PATH_STEP_M = 0.1
_EPS = 1e-9


def _fixes(v: str, log: VehicleLog) -> tuple[np.ndarray, np.ndarray]:
    """A vehicle's finite fixes ``(t (m,), x (m, 3))`` in time order; ValueError if malformed."""
    t = np.asarray(log.t_s, dtype=float).reshape(-1)
    x = np.asarray(log.position_enu_m, dtype=float)
    if x.ndim != 2 or x.shape != (t.size, 3):
        raise ValueError(f"{log.source or v}: {v} has {t.size} fix times but positions of "
                         f"shape {x.shape} (need ({t.size}, 3))")
    ok = np.isfinite(t) & np.isfinite(x).all(axis=1)
    t, x = t[ok], x[ok]
    order = np.argsort(t, kind="stable")
    return t[order], x[order]


def _tables(v: str, log: VehicleLog) -> tuple[np.ndarray, list[dict[str, float]]]:
    """A vehicle's neighbour tables ``(t (p,), tables)`` in time order."""
    t = np.asarray(log.table_t_s, dtype=float).reshape(-1)
    if t.size != len(log.tables):
        raise ValueError(f"{log.source or v}: {v} has {t.size} table times but "
                         f"{len(log.tables)} tables")
    keep = [k for k in np.argsort(t, kind="stable") if np.isfinite(t[k])]
    return t[keep], [log.tables[k] for k in keep]


def _held(times: np.ndarray, grid_t: np.ndarray, max_age_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Index of the latest sample at or before each grid time, and whether it is in force
    (exists and at most ``max_age_s`` old)."""
    k = np.searchsorted(times, grid_t, side="right") - 1
    ok = k >= 0
    ok[ok] = grid_t[ok] - times[k[ok]] <= max_age_s + _EPS
    return k, ok


def resample(data: LogData, vehicle_ids: Sequence[str], team_index: np.ndarray,
             rate_hz: float = 2.0, lost_after_s: float = 3.0, t_start: float | None = None,
             t_end: float | None = None) -> Grid:
    """The logs on one time grid, by zero-order hold.

    Parameters
    ----------
    data : LogData
        What the readers found.
    vehicle_ids : sequence of str
        The vehicles, in the grid's order; one that never appears in ``data`` is never present.
    team_index : numpy.ndarray
        (n,) team label of each.
    rate_hz : float
        Grid rate.
    lost_after_s : float
        A fix (a table) older than this is no longer in force.
    t_start, t_end : float, optional
        Grid bounds; default the first and the last fix or table of any of the vehicles.

    Returns
    -------
    Grid
        Times ``t_start + k / rate_hz`` up to ``t_end``; each vehicle's latest fix at or
        before the grid time if at most ``lost_after_s`` old (else NaN and not present);
        ``quality[t, i, j]`` from i's latest table in force (0: j not in it; a NaN row when
        none is in force). ValueError on malformed logs or bounds.
    """
    ids = tuple(vehicle_ids)
    team = np.asarray(team_index)
    n = len(ids)
    if team.shape != (n,) or len(set(ids)) != n:
        raise ValueError(f"need {n} distinct vehicle ids and {n} team labels, got "
                         f"{len(set(ids))} distinct ids and team_index of shape {team.shape}")
    if not (rate_hz > 0 and np.isfinite(rate_hz)) or not lost_after_s >= 0:
        raise ValueError(f"need rate_hz > 0 and lost_after_s >= 0, got {rate_hz}, {lost_after_s}")
    logs = {v: data.vehicles[v] for v in ids if v in data.vehicles}
    fixes = {v: _fixes(v, log) for v, log in logs.items()}
    tables = {v: _tables(v, log) for v, log in logs.items()}
    stamps = np.concatenate([np.zeros(0)] + [f[0] for f in fixes.values()]
                            + [tb[0] for tb in tables.values()])
    if (t_start is None or t_end is None) and stamps.size == 0:
        raise ValueError("the logs hold no fix or neighbour table of any of the vehicles "
                         f"({', '.join(ids) or 'none given'})")
    t0 = float(stamps.min()) if t_start is None else float(t_start)
    t1 = float(stamps.max()) if t_end is None else float(t_end)
    steps = np.floor((t1 - t0) * rate_hz + _EPS) + 1 if t1 >= t0 else 0
    if not 0 < steps <= MAX_GRID_STEPS:
        raise ValueError(f"a grid from t={t0:.3f} s to t={t1:.3f} s at {rate_hz:g} Hz has "
                         f"{steps:.0f} steps (need 1 to {MAX_GRID_STEPS}): check the bounds "
                         "and the logs' time stamps")
    t = t0 + np.arange(int(steps)) / rate_hz
    g = t.size
    pos = np.full((n, g, 3), np.nan)
    present = np.zeros((n, g), dtype=bool)
    quality = np.full((g, n, n), np.nan)
    has_tables = np.zeros(n, dtype=bool)
    col = {v: j for j, v in enumerate(ids)}
    for i, v in enumerate(ids):
        if v not in logs:
            continue
        ft, fx = fixes[v]
        k, ok = _held(ft, t, lost_after_s)
        pos[i, ok] = fx[k[ok]]
        present[i] = ok
        tt, tabs = tables[v]
        has_tables[i] = bool(tabs)
        rows = np.zeros((len(tabs), n))
        for r, tab in enumerate(tabs):
            for u, q in tab.items():
                j = col.get(u)
                if j is not None and j != i and np.isfinite(q) and q > 0:
                    rows[r, j] = float(q)
        k, ok = _held(tt, t, lost_after_s)
        quality[ok, i, :] = rows[k[ok]]
    return Grid(t, ids, team, pos, present, quality, has_tables, float(lost_after_s))


def _weights(positions_enu_m: np.ndarray, team: np.ndarray, links: LinkModel,
             slack_m: np.ndarray | None = None) -> np.ndarray:
    """Model weights (g, n, n) from positions (n, g, 3), each pair ``slack_m`` (g, n, n)
    farther apart; 0 where an end has no position and on the diagonal."""
    x = np.transpose(positions_enu_m, (1, 0, 2))
    d = np.linalg.norm(x[:, :, None, :] - x[:, None, :, :], axis=-1)
    if slack_m is not None:
        d = d + slack_m
    same = np.asarray(team)[:, None] == np.asarray(team)[None, :]
    w = np.where(same, weight(d, links.same_team), weight(d, links.cross_team))
    w[:, np.arange(w.shape[1]), np.arange(w.shape[1])] = 0.0
    return w


def _lambda2_series(adjacency: np.ndarray, present: np.ndarray) -> np.ndarray:
    """lambda_2 (g,) of each step's adjacency (g, n, n) over the present vehicles (n, g)."""
    out = np.full(adjacency.shape[0], np.nan)
    for k in range(adjacency.shape[0]):
        gone = np.nonzero(~present[:, k])[0]
        if present.shape[0] - gone.size >= 2:
            out[k] = lambda2(adjacency[k], removed=gone)
    return out


def lambda2_positions(grid: Grid, links: LinkModel) -> np.ndarray:
    """lambda_2 (g,) at each grid time of the present vehicles, link weights from their
    positions and ``links``; NaN where fewer than two are present."""
    w = _weights(grid.positions_enu_m, grid.team_index, links)
    return _lambda2_series(w, grid.present)


def _measured_weights(quality: np.ndarray) -> np.ndarray:
    """Pair weights (g, n, n) from qualities (g, n, n): the mean of ``Q[i, j]`` and ``Q[j, i]``
    where both tables are in force, the one in force otherwise, 0 where none is."""
    qt = np.transpose(quality, (0, 2, 1))
    w = np.where(np.isnan(quality), qt, np.where(np.isnan(qt), quality, (quality + qt) / 2))
    return np.nan_to_num(w, nan=0.0)


def lambda2_measured(grid: Grid) -> np.ndarray:
    """lambda_2 (g,) of the present vehicles from the MEASURED qualities (see
    :func:`_measured_weights`); NaN where fewer than two are present or a present vehicle has
    no table in force (so everywhere when no vehicle logged tables)."""
    rows_in_force = ~np.isnan(grid.quality).all(axis=2).T  # (n, g)
    out = _lambda2_series(_measured_weights(grid.quality), grid.present)
    out[(grid.present & ~rows_in_force).any(axis=0)] = np.nan
    return out


def summary(grid: Grid, data: LogData) -> dict[str, dict]:
    """Per vehicle, over the grid's span: ``team``, ``first_t_s`` and ``last_t_s`` of its
    fixes (None without any), ``samples`` (fixes), ``time_lost_s`` (grid time absent after
    it first appeared), ``distance_m`` (path length of its fixes, counting a move once it
    leaves ``PATH_STEP_M`` of the last counted point: GNSS jitter is no travel), ``mean_neighbours`` (how
    many it hears, averaged over the grid times its table is in force; None if never) and
    ``has_tables``."""
    t = grid.t_s
    step = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    out: dict[str, dict] = {}
    for i, v in enumerate(grid.vehicle_ids):
        log = data.vehicles.get(v)
        ft, fx = _fixes(v, log) if log is not None else (np.zeros(0), np.zeros((0, 3)))
        keep = (ft >= t[0] - _EPS) & (ft <= t[-1] + _EPS)
        ft, fx = ft[keep], fx[keep]
        p = grid.present[i]
        after = np.cumsum(p) > 0
        rows = grid.quality[:, i, :]
        in_force = ~np.isnan(rows).all(axis=1)
        heard = (np.nan_to_num(rows[in_force], nan=0.0) > 0).sum(axis=1)
        out[v] = {
            "team": log.team if log is not None else str(grid.team_index[i]),
            "first_t_s": float(ft[0]) if ft.size else None,
            "last_t_s": float(ft[-1]) if ft.size else None,
            "samples": int(ft.size),
            "time_lost_s": float((after & ~p).sum() * step),
            "distance_m": _path_m(fx),
            "mean_neighbours": float(heard.mean()) if heard.size else None,
            "has_tables": bool(grid.has_tables[i]),
        }
    return out


def _path_m(fixes: np.ndarray, step_m: float = PATH_STEP_M) -> float:
    """Path length of ``fixes`` (m, 3), moving on only once ``step_m`` from the last point."""
    total, anchor = 0.0, None
    for p in np.asarray(fixes, dtype=float):
        if anchor is None:
            anchor = p
            continue
        d = float(np.linalg.norm(p - anchor))
        if d > step_m:
            total, anchor = total + d, p
    return total


def truth_vs_belief(grid_truth: Grid, grid: Grid, links: LinkModel | None) -> dict:
    """What the vehicles believed against the truth, on the same grid.

    Parameters
    ----------
    grid_truth : Grid
        :func:`resample` of the TRUE positions (``LogData.truth``), same times as ``grid``.
    grid : Grid
        The reported (believed) positions.
    links : LinkModel or None
        The link law; None (unknown): no lambda_2.

    Returns
    -------
    dict
        ``t_s`` (g,); ``lambda2_truth`` and ``lambda2_belief`` (g,), both over the vehicles
        present in both grids at that time (NaN with fewer than two; None without a link
        law); ``rms_error_m`` and
        ``max_error_m``: per vehicle id, the RMS and the largest distance between true and
        believed position over the times both are known (None if never).
    """
    if grid_truth.t_s.shape != grid.t_s.shape or not np.allclose(grid_truth.t_s, grid.t_s):
        raise ValueError("the truth and the belief are on different grids: resample both with "
                         "the same bounds and rate")
    n, g = grid.present.shape
    col = {v: j for j, v in enumerate(grid_truth.vehicle_ids)}
    truth = np.full((n, g, 3), np.nan)
    both = np.zeros((n, g), dtype=bool)
    for i, v in enumerate(grid.vehicle_ids):
        if v in col:
            truth[i] = grid_truth.positions_enu_m[col[v]]
            both[i] = grid_truth.present[col[v]] & grid.present[i]
    err = np.linalg.norm(truth - grid.positions_enu_m, axis=2)
    rms, worst = {}, {}
    for i, v in enumerate(grid.vehicle_ids):
        e = err[i, both[i]]
        rms[v] = float(np.sqrt(np.mean(e**2))) if e.size else None
        worst[v] = float(e.max()) if e.size else None
    team = grid.team_index
    lam = {"lambda2_truth": None, "lambda2_belief": None} if links is None else {
        "lambda2_truth": _lambda2_series(_weights(truth, team, links), both),
        "lambda2_belief": _lambda2_series(_weights(grid.positions_enu_m, team, links), both)}
    return {"t_s": grid.t_s.copy(), **lam, "rms_error_m": rms, "max_error_m": worst}
