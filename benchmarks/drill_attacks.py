"""Benchmark: drills under attack (the adversary as processes) against simulate's prediction.

For each shipped attack mission it runs ``groundstation drill MISSION --attack all`` (one
drill without attack, then one per kind: the spoofer or jammer process plays the
mission's attack of that kind) and reports per attack: the update the planners first
alerted it (and how many updates after its start), false alarms, the TRUE lambda_2 drop
against simulate's for the same attack, target and window, and the final TRUE lambda_2
against simulate's; then which attack hurt most (final loss against the drill's own
attack-free run). Then attack-free drills of the case study, one per simulator seed
(``--seed``: other GNSS and radio noise), count false alarms.
Run: .venv/bin/python benchmarks/drill_attacks.py [--speedup 5] [--calm 10] [--missions M ...]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MISSIONS = [ROOT / "missions" / "paper_attacks_transient.toml",
            ROOT / "missions" / "paper_attacks_persistent.toml"]


def drill(mission: Path, out: Path, speedup: float, *extra: str) -> int:
    cmd = [str(Path(sys.executable).parent / "groundstation"), "drill", str(mission), "--out",
           str(out), "--speedup", str(speedup), "--no-team-optimal", *extra]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode not in (0, 1):
        print(proc.stdout[-2000:], proc.stderr[-2000:])
    return proc.returncode


def rows_of(mission: Path, out: Path) -> list[str]:
    base = json.loads((out / "results.json").read_text())
    rows = []
    for kind in ("gps", "jam", "dos"):
        path = out / kind / "results.json"
        if not path.exists():
            rows.append(f"| {mission.stem} | {kind} | drill failed | | | | | |")
            continue
        doc = json.loads(path.read_text())
        for a in doc["attacks"]:
            det = a["detected_update"]
            lag = "-" if det is None else f"{det} (+{det - a['start_update']})"
            pred = a["predicted"] or {}
            final = pred.get("final")
            final_err = 100 * (doc["final_lambda2"] / final - 1) if final else float("nan")
            loss = base["final_lambda2"] - doc["final_lambda2"]
            target = "-".join(a["target"]) if isinstance(a["target"], list) else a["target"]
            rows.append(f"| {mission.stem} | {kind} {target} from {a['start_update']} | {lag} | "
                        f"{doc['false_alarms']} | {a['lambda2_truth_drop']:.3f} / "
                        f"{pred.get('drop', float('nan')):.3f} | {doc['final_lambda2']:.3f} / "
                        f"{pred.get('final', float('nan')):.3f} ({final_err:+.1f}%) | {loss:.3f} |")
    rows.append(f"| {mission.stem} | none | - | {base['false_alarms']} | - | "
                f"{base['final_lambda2']:.3f} | - |")
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speedup", type=float, default=5.0)
    ap.add_argument("--missions", type=Path, nargs="+", default=MISSIONS)
    ap.add_argument("--calm", type=int, default=10,
                    help="attack-free case-study drills, seeds 1..N (default 10)")
    args = ap.parse_args()
    print("| mission | attack | alerted at update | false alarms | TRUE drop drill / simulate | "
          "final TRUE drill / simulate | final loss vs the drill without attack |")
    print("|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for mission in args.missions:
            out = Path(tmp) / mission.stem
            drill(mission, out, args.speedup, "--attack", "all")
            for row in rows_of(mission, out):
                print(row, flush=True)
        alarms, finals = [], []
        for i in range(1, args.calm + 1):
            out = Path(tmp) / f"calm{i}"
            code = drill(ROOT / "missions" / "paper_case_study.toml", out, args.speedup,
                         "--attack", "none", "--seed", str(i))
            if code not in (0, 1) or not (out / "results.json").exists():
                alarms.append("failed")
                continue
            doc = json.loads((out / "results.json").read_text())
            alarms.append(doc["false_alarms"])
            finals.append(doc["final_lambda2"])
        if alarms:
            print(f"\nattack-free case-study drills (seeds 1-{args.calm}): false alarms "
                  f"{alarms}, total {sum(a for a in alarms if a != 'failed')}; final TRUE "
                  f"lambda2 {min(finals, default=float('nan')):.3f}-"
                  f"{max(finals, default=float('nan')):.3f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
