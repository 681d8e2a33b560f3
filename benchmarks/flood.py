"""How far a flooded drill gets against an undisturbed one (the fault target: within 5%).

Plays the case study twice as `groundstation drill` (20 updates, speedup 5, no attack,
`--insecure` so that the flooder's certificate-less Zenoh session reaches the parsers):
undisturbed, then with tests/integration/flooder.py sending malformed datagrams at UAV 1's
planner port and simulator socket (``--udp-rate`` in all) and garbage payloads on
``swarm/ugv/**`` (``--zenoh-rate``) from update 1 on. Prints both final TRUE lambda_2, their
ratio, the verdicts and what the flooder achieved.

    .venv/bin/python benchmarks/flood.py [--udp-rate 20000] [--zenoh-rate 500]
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
CASE = ROOT / "missions" / "paper_case_study.toml"
FLOODER = ROOT / "tests" / "integration" / "flooder.py"
sys.path.insert(0, str(FLOODER.parent))
from fault_helpers import udp_sockets_of  # noqa: E402  (the tests' /proc reader)

DRILL = ("--speedup", "5", "--updates", "20", "--attack", "none", "--no-team-optimal",
         "--insecure")


def drill(out: Path, flood: argparse.Namespace | None) -> dict:
    proc = subprocess.Popen([str(BIN / "groundstation"), "drill", str(CASE), *DRILL,
                             "--out", str(out)], stdout=subprocess.PIPE, text=True,
                            start_new_session=True)
    flooder = None
    stats = out.parent / f"{out.name}-flood.json"
    try:
        for line in proc.stdout:
            if flood is not None and flooder is None and line.startswith("update   1:"):
                children = {c["name"]: c for c in
                            json.loads((out / "processes.json").read_text())}
                argv = children["uav-sim"]["argv"]
                base = int(argv[argv.index("--gcs") + 1].rsplit(":", 1)[1])
                hub = argv[argv.index("--zenoh-connect") + 1]
                sim_port = udp_sockets_of(children["uav-sim"]["pid"])[0][0]  # UAV 1
                flooder = subprocess.Popen(
                    [sys.executable, str(FLOODER), "--udp", f"127.0.0.1:{base}", "--udp",
                     f"127.0.0.1:{sim_port}", "--udp-rate", str(flood.udp_rate),
                     "--zenoh-connect", hub, "--zenoh-rate", str(flood.zenoh_rate),
                     "--stats", str(stats)], start_new_session=True)
        proc.wait(600)
    finally:
        for p in (flooder, proc):
            if p is not None and p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
                p.wait(30)
    doc = json.loads((out / "results.json").read_text())
    doc["flood"] = json.loads(stats.read_text()) if stats.exists() else None
    return doc


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--udp-rate", type=float, default=20_000.0)
    p.add_argument("--zenoh-rate", type=float, default=500.0)
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        t = time.monotonic()
        calm = drill(Path(tmp) / "undisturbed", None)
        flooded = drill(Path(tmp) / "flooded", args)
        f = flooded["flood"] or {}
        ratio = flooded["final_lambda2"] / calm["final_lambda2"]
        print(f"undisturbed: final TRUE lambda2 {calm['final_lambda2']:.4f} "
              f"(verdict {calm['verdict']})")
        print(f"flooded:     final TRUE lambda2 {flooded['final_lambda2']:.4f} "
              f"(verdict {flooded['verdict']}: {flooded['verdict_reasons'][:2]})")
        print(f"ratio {ratio:.3f} (target >= 0.95); flood {f.get('udp_rate_hz', 0):.0f} "
              f"datagrams/s and {f.get('zenoh_rate_hz', 0):.0f} payloads/s for "
              f"{f.get('wall_s', 0):.1f} s; {time.monotonic() - t:.0f} s in all")
    return 0


if __name__ == "__main__":
    sys.exit(main())
