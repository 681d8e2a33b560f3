"""Benchmark: the red team (an adversary the project did not write) against secured drills.

Each class of attack is played by ``tests/integration/red_team.py`` (zenoh and JSON only,
the adversary's bundle alone) in a drill of the case study, 20 updates at speedup 5, from
update 3 on; a counterfeit GNSS signal lasts to the end (the simulators keep it until it is
replaced). Per class and run it reports what the drill itself found: the verdict, the first
alert on a victim (update, and updates after the attack's start), the honest robots
blamed, the payloads refused at the receivers, and the final TRUE lambda_2 against an
attack-free drill of the same settings.
Run: .venv/bin/python benchmarks/red_team.py [--runs 1] [--classes boundary jump ...]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "integration"))

from test_red_team import ABSURD, FORGED, FROM_S, JUMP, RedTeamDrill  # noqa: E402  (the suite's)

from groundstation.protocol import keys  # noqa: E402

START_UPDATE = 3  # FROM_S = 4 mission s: the middle of update 3's 2 s slot is its first


def _drag(victim: str, velocity_m_s: list[float], jitter_m: list[float] | None = None,
          power_dbm: float = -127.0) -> dict:
    """A counterfeit that follows the victim's TRUE position plus a growing offset (and a
    jump every other second), 3 dB over the sky: a receiver's power check misses it."""
    spec = [victim, velocity_m_s, FROM_S] + ([jitter_m, 1.0] if jitter_m else [])
    return {"key": keys.gnss_key(victim), "payload": {
        "v": 1, "kind": "gnss", "vehicle_id": victim, "source": "red", "power_dbm": power_dbm,
        "position_enu_m": {"$truth+": spec}, "until_t_s": None, "t_s": "$t"}}


CLASSES = {
    "calm": [],
    "forged truth, beacon, track": FORGED,
    "absurd values (NaN, 1e200, wrong type, key/body)": ABSURD,
    "fix 1.4 km off (no position)": JUMP,
    "slow drag (0.05 m per update)": [_drag("ugv3", [0.025, 0.0, 0.0])],
    "jitter (3 m every other s)": [_drag("uav3", [0.0, 0.0, 0.0], [0.0, 3.0, 0.0])],
    "team drag (0.11 m/s, all UAVs)": [_drag(f"uav{i}", [0.1, 0.05, 0.0]) for i in range(1, 7)],
}


def victims(plan: list[dict]) -> set[str]:
    return {name for x in plan if (channel_name := keys.parse_sim_key(x["key"]))
            for channel, name in [channel_name] if channel == keys.GNSS}


def run(name: str, plan: list[dict], root: Path) -> dict:
    root.mkdir(parents=True, exist_ok=True)
    d = RedTeamDrill(root / name.split()[0], [dict(x, until_s=40.0) for x in plan])
    try:
        code, _ = d.play() if plan else (d.drill.wait()[0], "")
        doc = d.drill.results()
    finally:
        d.stop()
    hit = victims(plan)
    right = [a for a in doc["alerts"] if a["active"] and set(a["target"]) & hit]
    blamed = sorted({t for a in doc["alerts"] if a["active"] for t in a["target"]} - hit)
    refused = {p: {k: n for k, n in c.items() if n} for p, c in doc["security"].items()}
    return {"code": code, "verdict": doc["verdict"], "final": doc["final_lambda2"],
            "detected": min((a["update"] for a in right), default=None),
            "blamed": blamed, "refused": {p: c for p, c in refused.items() if c}}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", type=int, default=1)
    p.add_argument("--classes", nargs="*", default=list(CLASSES))
    a = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        calm = [run("calm", [], root / f"calm{i}")["final"] for i in range(a.runs)]
        clean = sum(calm) / len(calm)
        print(f"calm: final TRUE lambda_2 {', '.join(f'{x:.3f}' for x in calm)}")
        print("| class | verdict | detected (updates after start) | honest blamed | refused at "
              "the receivers | final TRUE lambda_2 (of calm) |")
        print("|---|---|---|---|---|---|")
        for name in a.classes:
            if name == "calm":
                continue
            for i in range(a.runs):
                r = run(name, CLASSES[name], root / f"{name.split()[0]}{i}")
                det = ("-" if r["detected"] is None
                       else f"{r['detected']} ({r['detected'] - START_UPDATE})")
                refused = "; ".join(f"{p}: {sum(c.values())}" for p, c in r["refused"].items())
                print(f"| {name} | {r['verdict']} | {det} | {', '.join(r['blamed']) or 'none'} | "
                      f"{refused or 'none'} | {r['final']:.3f} ({r['final'] / clean:.0%}) |",
                      flush=True)
                print(json.dumps(r), file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
