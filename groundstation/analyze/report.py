"""``report.md`` of ``groundstation analyze`` (pure: the analysis document in, Markdown out):
one page that embeds the figures and lists the events in order, readable on a code host."""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping

import numpy as np

#: Events listed in full before the report shortens the list (the JSON has them all).
MAX_EVENTS = 400


def _num(x: float | None, fmt: str = ".3f") -> str:
    return "-" if x is None or not np.isfinite(x) else format(x, fmt)


def _stats(series: list) -> tuple[float | None, float | None, float | None]:
    a = np.array([np.nan if x is None else x for x in series], dtype=float)
    if not np.isfinite(a).any():
        return None, None, None
    return float(np.nanmin(a)), float(np.nanmean(a)), float(a[np.isfinite(a)][-1])


def markdown(doc: Mapping, figures: Mapping[str, str]) -> str:
    """The report of analysis document ``doc`` (``analysis.json``); ``figures`` maps a
    title to a file name beside the report."""
    lines = [f"# Telemetry analysis: {doc.get('title', 'logs')}", ""]
    unit = "mission s" if doc["time_base"] == "mission" else "Unix s"
    t = doc["t_s"]
    span = f"{t[0]:.1f} to {t[-1]:.1f} {unit}" if t else "no samples"
    skipped = doc.get("skipped")
    law = (f"link law from {doc['links_from']}." if doc.get("links_from") else
           "no link law.")
    lines += [f"Sources: {', '.join(f'`{s}`' for s in doc['sources'])}.", "",
              f"{len(doc['vehicles'])} vehicles, {span}, resampled at {doc['rate_hz']:g} Hz; "
              f"{law}", ""]
    if skipped:
        kinds = ", ".join(f"`{k}`" for k in skipped["event_kinds"])
        lines += [f"**Not computed**: {skipped['why']}. Missing: lambda_2 from positions (and "
                  f"TRUE), and the events {kinds}. The tracks, vehicles lost and back, what "
                  "the logs tell (modes, notes, failsafes, alerts) and lambda_2 from the "
                  "measured links (where neighbour tables were logged) are below.", ""]
    rows = [("from positions", doc["lambda2_positions"]),
            ("from measured links", doc["lambda2_measured"])]
    truth = doc.get("truth")
    if truth and truth.get("lambda2_truth") is not None:
        rows.append(("TRUE (recorded by the drill)", truth["lambda2_truth"]))
    rows = [(name, _stats(series)) for name, series in rows if series is not None]
    if not skipped or any(st[0] is not None for _, st in rows):
        lines += ["| lambda_2 | min | mean | last |", "|---|---|---|---|"]
        lines += [f"| {name} | {_num(lo)} | {_num(mean)} | {_num(last)} |"
                  for name, (lo, mean, last) in rows]
        lines.append("")
    else:
        lines += ["No lambda_2 at all: no link law, and no neighbour table to measure it "
                  "from.", ""]
    if not any(v["has_tables"] for v in doc["summary"].values()) and not skipped:
        lines += ["No vehicle logged a neighbour table (a stock autopilot does not): "
                  "lambda_2 and the link events come from the positions alone.", ""]
    for title, name in figures.items():
        lines += [f"## {title}", "", f"![{title}]({name})", ""]
    lines += ["## Vehicles", "", "| vehicle | team | first | last | lost (s) | path (m) | "
              "mean neighbours |", "|---|---|---|---|---|---|---|"]
    for v, s in doc["summary"].items():
        lines.append(f"| {v} | {s['team']} | {_num(s['first_t_s'], '.1f')} | "
                     f"{_num(s['last_t_s'], '.1f')} | {_num(s['time_lost_s'], '.1f')} | "
                     f"{_num(s['distance_m'], '.1f')} | {_num(s.get('mean_neighbours'), '.1f')} |")
    plans = doc.get("plans") or []
    if plans:
        lat = np.array([p["latency_ms"] for p in plans])
        solve = np.array([p["solve_ms"] for p in plans])
        status = Counter(p["status"] for p in plans)
        lines += ["", "## Planners", "",
                  f"{len(plans)} updates; latency median {np.median(lat):.0f} ms (max "
                  f"{lat.max():.0f}), solve median {np.median(solve):.0f} ms; status "
                  + ", ".join(f"{k} {n}" for k, n in sorted(status.items())) + "."]
    damage = doc.get("damage") or []
    if damage:
        lines += ["", "## Damaged logs", "", "| source | offset | skipped bytes | reason |",
                  "|---|---|---|---|"]
        lines += [f"| `{d['source']}` | {d['offset']} | {d['skipped_bytes']} | {d['reason']} |"
                  for d in damage]
    events = doc["events"]
    counts = Counter(e["kind"] for e in events)
    lines += ["", "## Events", "", ", ".join(f"{k}: {n}" for k, n in sorted(counts.items()))
              or "none", ""]
    if events:
        lines += ["| t | kind | vehicles | detail |", "|---|---|---|---|"]
        for e in events[:MAX_EVENTS]:
            detail = str(e["detail"]).replace("|", "/")
            lines.append(f"| {e['t_s']:.1f} | {e['kind']} | {', '.join(e['vehicles'])} | "
                         f"{detail} |")
        if len(events) > MAX_EVENTS:
            lines.append(f"\n{len(events) - MAX_EVENTS} more events in analysis.json.")
    return "\n".join(lines) + "\n"
