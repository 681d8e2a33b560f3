"""Benchmark: the case-study drill against `groundstation simulate`, planner latency, wall time.

Runs the in-process game and a real drill (four OS processes on loopback) on the same
mission and reports final TRUE lambda_2 of both, their convergence updates, the
planners' latency from the telemetry snapshot of a slot to the last setpoint sent
(median and max, per team) and the drill's wall time.
Run: .venv/bin/python benchmarks/drill.py [--mission M] [--speedup 5] [--updates 20]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from groundstation.mission import load_mission
from groundstation.model.game import play

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission", type=Path, default=ROOT / "missions" / "paper_case_study.toml")
    ap.add_argument("--speedup", type=float, default=5.0)
    ap.add_argument("--updates", type=int, default=None)
    ap.add_argument("--extra", default="", help="more drill flags in one string, e.g. '--c2-loss 0.2'")
    ap.add_argument("--robots", type=int, default=None,
                    help="instead of --mission: N+N robots on the planner benchmark's grid")
    ap.add_argument("--slot-s", type=float, default=2.0, help="slot length with --robots")
    ap.add_argument("--no-edm", action="store_true", help="with --robots: edm_condition = false")
    ap.add_argument("--subspace", type=int, default=0, help="with --robots: game.lmi_subspace")
    args = ap.parse_args()
    tmpdir = tempfile.TemporaryDirectory()
    if args.robots:
        sys.path.insert(0, str(ROOT / "benchmarks"))
        from planner_step import mission_text

        text = mission_text(args.robots, args.updates or 20, not args.no_edm, args.subspace)
        text = text.replace("slot_s = 2.0", f"slot_s = {args.slot_s}")
        args.mission = Path(tmpdir.name) / f"grid_{args.robots}.toml"
        args.mission.write_text(text)
    mission = load_mission(args.mission)
    updates = args.updates or mission.game.updates
    ref = play(mission.game_spec(), updates=updates, with_team_optimal=False) \
        if not args.robots else None
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "drill"
        cmd = [str(Path(sys.executable).parent / "groundstation"), "drill", str(args.mission),
               "--out", str(out), "--speedup", str(args.speedup), "--updates", str(updates),
               "--no-team-optimal", *args.extra.split()]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            print(proc.stdout[-3000:], proc.stderr[-3000:])
            return proc.returncode
        doc = json.loads((out / "results.json").read_text())
        plans = {}
        for team in mission.teams:
            path = out / team.name / f"plan_{team.name}.jsonl"
            plans[team.name] = [json.loads(line) for line in path.read_text().splitlines()]
    final_drill = doc["final_lambda2"]
    final_sim = float(ref.lambda2[-1]) if ref is not None else float("nan")
    print(f"mission {mission.name}, {updates} updates, speedup {args.speedup} {args.extra}")
    print("| quantity | simulate | drill |")
    print("|---|---|---|")
    print(f"| final TRUE lambda2 | {final_sim:.4f} | {final_drill:.4f} "
          f"({100 * (final_drill / final_sim - 1):+.1f}%) |")
    print(f"| converged at | {ref.converged_at if ref else '-'} | {doc['converged_at']} |")
    print(f"| final BELIEVED lambda2 | - | {doc['lambda2_believed'][-1]:.4f} |")
    print(f"| wall time s | - | {doc['wall_s']:.1f} |")
    for team, recs in plans.items():
        lat = [r["latency_ms"] for r in recs]
        if lat:
            print(f"| {team} planner latency ms (median / max of {len(lat)}) | - | "
                  f"{statistics.median(lat):.1f} / {max(lat):.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
