"""`groundstation analyze`: flags, then sources -> mission -> logs on one time base -> writers."""

from __future__ import annotations

import argparse
from pathlib import Path

from groundstation.analyze.sources import AnalyzeConfig, AnalyzeError, discover, find_mission, load
from groundstation.analyze.writers import NO_LAW, analyse_and_write


def main(args: argparse.Namespace) -> int:
    """``groundstation analyze``; returns the exit code (0: analysed, 2: bad input). Without a
    link law it says so in one line and analyses what needs none."""
    cfg = AnalyzeConfig.from_args(args)
    src = discover(cfg.paths)
    mission = find_mission(cfg, src)
    links = cfg.links or (mission.links if mission is not None else None)
    data = load(cfg, src, mission)
    if not data.vehicles:
        raise AnalyzeError(f"{', '.join(map(str, cfg.paths))}: no vehicle telemetry in the logs")
    if links is None:
        print(NO_LAW)
    out = cfg.out_dir or _default_out()
    doc = analyse_and_write(cfg, src, mission, links, data, out)
    n_ev = len(doc["events"])
    lam = (f"lambda_2 from positions {_span(doc['lambda2_positions'])}, " if links is not None
           else f"lambda_2 measured {_span(doc['lambda2_measured'])}, "
           if any(x is not None for x in doc["lambda2_measured"]) else "")
    print(f"analysed {len(doc['vehicles'])} vehicles over {len(doc['t_s'])} steps: {lam}"
          f"{n_ev} events" + (f", {len(data.damage)} damaged stretches" if data.damage else ""))
    print(f"analysis.json, report.md, tables and figures in {out}/")
    return 0


def _span(series: list) -> str:
    lam = [x for x in series if x is not None]
    return f"{min(lam, default=float('nan')):.3f}-{max(lam, default=float('nan')):.3f}"


def _default_out() -> Path:
    base = Path("runs")
    for k in range(1, 10_000):
        cand = base / f"analysis-{k}"
        if not cand.exists():
            return cand
    raise AnalyzeError("runs/: no free analysis-<k> folder name")


def add_parser(sub) -> None:
    """The ``analyze`` subcommand's flags."""
    s = sub.add_parser(
        "analyze", help="read telemetry logs back: lambda_2 over time, events, plots, tables",
        description="Analyse a drill's run folder (its .tlog files, drill.mcap and "
        "results.json), or .tlog / .mcap files from any fleet: the vehicles' tracks, "
        "lambda_2 over time from the positions (and from the measured links where neighbour "
        "tables were logged), events (vehicles and links lost and back, isolated nodes, "
        "suspected spoofing, modes, failsafes, alerts) and, for a drill, the planners' "
        "updates and TRUE against BELIEVED lambda_2. Writes analysis.json, tracks and link "
        "tables (Parquet; CSV with --csv), figures and report.md. lambda_2 from positions "
        "and the link checks (links lost, isolated nodes, spoofing) need the link law: from "
        "the mission (--mission, or the run folder's) or --links; without one, the tracks "
        "and the other events are still given. See docs/analyze.md.")
    s.add_argument("paths", type=Path, nargs="+", metavar="PATH",
                   help="a run folder, .tlog or .mcap files, or a mix")
    s.add_argument("--mission", type=Path, default=None,
                   help="mission file (default: the one the drill ran, from results.json)")
    s.add_argument("--out", type=Path, default=None,
                   help="output folder (default: a fresh runs/analysis-<k>)")
    s.add_argument("--links", nargs="+", default=None, metavar="LAW",
                   help="link law without a mission: same_team=RHO1,RHO2,ALPHA "
                        "[cross_team=RHO1,RHO2,ALPHA] (metres, metres, decay); without a "
                        "law, lambda_2 from positions and the link checks are skipped")
    s.add_argument("--origin", default=None, metavar="LAT,LON,ALT",
                   help="ENU origin without a mission (default: the first HOME_POSITION)")
    s.add_argument("--rate", type=float, default=2.0, metavar="HZ",
                   help="resampling rate of the tracks (default 2 Hz)")
    s.add_argument("--quality-noise", type=float, default=None, metavar="SIGMA",
                   help="standard deviation of measured link qualities (default: the "
                        "mission's radio.quality_noise, else 0.02)")
    s.add_argument("--csv", action="store_true", help="also write the tables as CSV")
