"""What ``groundstation analyze`` computes from the logs and writes: analysis.json, the tidy
tables (Parquet, CSV), the figures and report.md (docs/analyze.md)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from groundstation.analyze import events as story
from groundstation.analyze import plots as log_plots
from groundstation.analyze import timeline
from groundstation.analyze.logdata import Grid, LogData
from groundstation.analyze.report import markdown
from groundstation.model.links import LinkModel

if TYPE_CHECKING:
    from groundstation.analyze.sources import AnalyzeConfig, Sources
    from groundstation.mission import Mission

SCHEMA_VERSION = 2
#: What analyze cannot compute without a link law, and why (``analysis.json`` ``skipped``).
NO_LAW = ("no link law (give a mission, a run folder or --links): lambda_2 from positions "
          "and the link checks skipped")


def _nulls(a: np.ndarray) -> list[float | None]:
    return [None if not np.isfinite(x) else round(float(x), 6) for x in np.asarray(a, float)]


def vehicle_order(data: LogData, mission: Mission | None) -> tuple[list[str], list[str], np.ndarray]:
    """Vehicles (mission order first, then the others sorted), team names, team index."""
    known = list(mission.vehicle_ids) if mission is not None else []
    ids = [v for v in known if v in data.vehicles] + sorted(v for v in data.vehicles
                                                            if v not in known)
    teams: list[str] = [t.name for t in mission.teams] if mission is not None else []
    for v in ids:
        if data.vehicles[v].team not in teams:
            teams.append(data.vehicles[v].team)
    return ids, teams, np.array([teams.index(data.vehicles[v].team) for v in ids], dtype=int)


def tables(grid: Grid) -> tuple[pa.Table, pa.Table]:
    """Tidy tables: one row per (time, vehicle) with its position, one per (time, receiver,
    transmitter) with the measured quality where a table was in force."""
    g, n = len(grid.t_s), len(grid.vehicle_ids)
    ids = np.array(grid.vehicle_ids, dtype=object)
    p = grid.positions_enu_m.transpose(1, 0, 2).reshape(g * n, 3)
    tracks = pa.table({
        "t_s": np.repeat(grid.t_s, n), "vehicle_id": np.tile(ids, g).tolist(),
        "east_m": p[:, 0], "north_m": p[:, 1], "up_m": p[:, 2],
        "present": grid.present.T.reshape(-1)})
    t, rx, tx = np.nonzero(np.isfinite(grid.quality) & ~np.eye(n, dtype=bool)[None])
    links = pa.table({"t_s": grid.t_s[t], "rx": ids[rx].tolist(), "tx": ids[tx].tolist(),
                      "quality": grid.quality[t, rx, tx]})
    return tracks, links


def analyse_and_write(cfg: AnalyzeConfig, src: Sources, mission: Mission | None,
                      links: LinkModel | None, data: LogData, out: Path) -> dict:
    """Resample, compute lambda_2 and the events, and write everything into ``out``. Without
    a link law (``links`` None) the tracks, the measured lambda_2 and the events that need
    no law are computed and ``skipped`` says what was not."""
    out.mkdir(parents=True, exist_ok=True)
    ids, team_names, team_index = vehicle_order(data, mission)
    grid = timeline.resample(data, ids, team_index, cfg.rate_hz, cfg.lost_after_s)
    lam_pos = timeline.lambda2_positions(grid, links) if links is not None else None
    lam_meas = timeline.lambda2_measured(grid)
    noise = cfg.quality_noise
    if noise is None:
        noise = mission.radio.quality_noise if mission is not None else 0.02
    events = story.events(grid, data, links, quality_noise=noise)
    summary = timeline.summary(grid, data)
    truth = None
    lam_truth = None
    if data.truth and len(grid.t_s):
        tgrid = timeline.resample(LogData(data.time_base, vehicles=dict(data.truth)), ids,
                                  team_index, cfg.rate_hz, cfg.lost_after_s,
                                  t_start=float(grid.t_s[0]), t_end=float(grid.t_s[-1]))
        tvb = timeline.truth_vs_belief(tgrid, grid, links)
        lam_truth = (np.asarray(tvb["lambda2_truth"], dtype=float) if links is not None
                     else None)
        truth = {"lambda2_truth": _nulls(lam_truth) if lam_truth is not None else None,
                 "rms_error_m": {v: (None if not np.isfinite(x) else float(x))
                                 for v, x in tvb["rms_error_m"].items()}}
    skipped = None if links is not None else {
        "why": NO_LAW, "outputs": ["lambda2_positions", "lambda2_gap", "lambda2_truth"],
        "event_kinds": list(story.LAW_EVENT_KINDS)}
    sources = [str(p) for p in (*src.tlogs, *src.mcaps)]
    doc = {
        "schema_version": SCHEMA_VERSION,
        "title": (src.results or {}).get("mission") or (mission.name if mission else "logs"),
        "sources": sources, "time_base": data.time_base, "rate_hz": cfg.rate_hz,
        "links_from": ("--links" if cfg.links else f"mission {mission.source}"
                       if links is not None else None),
        "skipped": skipped,
        "vehicles": ids, "teams": [team_names[i] for i in team_index],
        "t_s": _nulls(grid.t_s),
        "lambda2_positions": _nulls(lam_pos) if lam_pos is not None else None,
        "lambda2_measured": _nulls(lam_meas),
        "lambda2_gap": _nulls(lam_pos - lam_meas) if lam_pos is not None else None,
        "events": [{"t_s": round(float(e.t_s), 6), "kind": e.kind,
                    "vehicles": list(e.vehicles), "detail": e.detail} for e in events],
        "summary": summary,
        "plans": [{"team": p.team, "k": p.k, "t_s": p.t_s, "status": p.status,
                   "lambda2_before": p.lambda2_before, "lambda2_after": p.lambda2_after,
                   "solve_ms": p.solve_ms, "latency_ms": p.latency_ms} for p in data.plans],
        "alerts": [{"team": a.team, "t_s": a.t_s, "k": a.k, "kind": a.kind,
                    "targets": list(a.targets), "active": a.active, "text": a.text}
                   for a in data.alerts],
        "truth": truth,
        "damage": [{"source": d.source, "offset": d.offset, "skipped_bytes": d.skipped_bytes,
                    "reason": d.reason} for d in data.damage],
    }
    tracks, link_table = tables(grid)
    files = {"tracks": "tracks.parquet", "links": "links.parquet"}
    pq.write_table(tracks, out / files["tracks"])
    pq.write_table(link_table, out / files["links"])
    if cfg.csv:
        pacsv.write_csv(tracks, out / "tracks.csv")
        pacsv.write_csv(link_table, out / "links.csv")
        files |= {"tracks_csv": "tracks.csv", "links_csv": "links.csv"}
    unit = "t (mission s)" if data.time_base == "mission" else "t (Unix s)"
    figures = {}
    lam = log_plots.lambda2_figure(grid, lam_pos, lam_meas, events, out / "lambda2.png", unit,
                                   lam_truth)
    if lam is not None:
        figures["lambda_2 over time, with the events"] = lam.name
    title = "Tracks of both layers and their links" if links is not None else "Tracks"
    figures[title] = log_plots.map_figure(grid, links, team_names, out / "map.png").name
    heat = log_plots.quality_figure(grid, out / "link_quality.png")
    if heat is not None:
        figures["Measured link quality over time"] = heat.name
    doc["files"] = files | {"figures": list(figures.values()), "report": "report.md"}
    (out / "analysis.json").write_text(json.dumps(doc, indent=1) + "\n")
    (out / "report.md").write_text(markdown(doc, figures))
    return doc
