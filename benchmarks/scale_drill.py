"""Benchmark: the 25 + 25 and 100 + 100 drills with method = "auto" (first-order planners).

Runs ``groundstation drill`` on missions/swarm_25.toml and missions/swarm_100.toml (real
processes on loopback: the UAV and UGV simulators, one planner per team, the drill with
its recorder) and prints one table: per team, the planners' latency from the telemetry
snapshot of a slot to the last setpoint sent and the solver's time (median / max over
the updates played), updates played, TRUE lambda_2 initial -> final, the drill's wall
time and the CPU of each process (user + system seconds from /proc, sampled until it
exits, and that over the drill's wall time).

``--write-missions`` (re)writes the two mission files from benchmarks/scale.py's
``layout()`` (seed 0) instead and exits.
Run: nice -n 10 .venv/bin/python benchmarks/scale_drill.py [--sizes 25 100] [--updates 10]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from scale import layout  # noqa: E402

HEAD = """\
# {n} UAVs over {n} UGVs, the case study's link laws and limits, planner method "auto"
# (first-order above 24 robots). Made by `benchmarks/scale_drill.py --write-missions`:
# benchmarks/scale.py layout({n}, seed=0), two staggered 2 m grids ({cols} columns), the
# UGVs offset by (1, 1) m, every robot jittered by up to 0.3 m in x and y, the UAVs at
# 3 +- 0.5 m, the UGVs on the ground. Connected: TRUE lambda_2 at the start {lam:.4g}.
name = "swarm-{n}"
origin = {{ lat_deg = 47.397742, lon_deg = 8.545594, alt_m = 488.0 }}

[links.same_team]
rho1_m = 1.0
rho2_m = 3.0
alpha = 5.0

[links.cross_team]
rho1_m = 1.5
rho2_m = 5.0
alpha = 4.0

[game]
updates = 20
max_step_m = 1.0
slot_s = 2.0
tolerance = 1e-3
method = "auto"
"""

TEAM = """
[[teams]]
name = "{name}"
transport = "{transport}"
period = 2
offset = {offset}
min_separation_m = 0.6325   # sqrt(0.4)
altitude_m = {band}
positions = [
{rows}
]
"""


def mission_text(n: int) -> str:
    """The swarm mission of ``n`` UAVs over ``n`` UGVs (see the module docstring)."""
    from groundstation.mission import parse_mission

    x, teams = layout(n)
    blocks = []
    for t, (name, transport, band) in enumerate((("uav", "mavlink", "[2.0, 4.0]"),
                                                 ("ugv", "zenoh", "[0.0, 0.0]"))):
        pts = [f"[{p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}]" for p in x[teams == t]]
        rows = ",\n".join("  " + ", ".join(pts[i:i + 4]) for i in range(0, len(pts), 4))
        blocks.append(TEAM.format(name=name, transport=transport, offset=t, band=band,
                                  rows=rows))
    body = "".join(blocks)
    cols = math.ceil(math.sqrt(n))
    draft = HEAD.format(n=n, cols=cols, lam=0.0) + body
    spec = parse_mission(draft, "draft").game_spec()
    return HEAD.format(n=n, cols=cols, lam=spec.lambda2(spec.start_m)) + body


def _cpu_s(pid: int) -> float | None:
    """User + system CPU seconds of ``pid`` itself (not its children), from /proc."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    tick = os.sysconf("SC_CLK_TCK")
    return (int(fields[11]) + int(fields[12])) / tick  # utime + stime


class CpuSampler:
    """Samples the CPU seconds of a drill's children (from its processes.json) until they exit."""

    def __init__(self, out: Path) -> None:
        self.out, self.cpu, self.stop = out, {}, threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self.stop.wait(0.5):
            try:
                procs = json.loads((self.out / "processes.json").read_text())
            except (OSError, ValueError):
                continue
            for p in procs:
                s = _cpu_s(p["pid"]) if p["pid"] else None
                if s is not None:
                    self.cpu[p["name"]] = max(s, self.cpu.get(p["name"], 0.0))

    def close(self) -> dict[str, float]:
        self.stop.set()
        self.thread.join()
        return self.cpu


def run_drill(mission: Path, out: Path, updates: int, speedup: float, extra: list[str]) -> dict:
    """Run one drill; its results, plan records, CPU per process and the drill's own CPU."""
    cmd = [str(Path(sys.executable).parent / "groundstation"), "drill", str(mission),
           "--out", str(out), "--speedup", str(speedup), "--updates", str(updates),
           "--no-team-optimal", *extra]
    t0 = time.monotonic()
    sampler = CpuSampler(out)
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    own: dict[str, float] = {}

    def watch_self() -> None:
        while proc.poll() is None:
            s = _cpu_s(proc.pid)
            if s is not None:
                own["drill"] = s
            time.sleep(0.5)

    w = threading.Thread(target=watch_self, daemon=True)
    w.start()
    text, _ = proc.communicate()
    w.join()
    cpu = sampler.close() | own
    wall = time.monotonic() - t0
    doc = json.loads((out / "results.json").read_text()) if (out / "results.json").exists() \
        else {}
    plans = {}
    for team in ("uav", "ugv"):
        path = out / team / f"plan_{team}.jsonl"
        plans[team] = [json.loads(s) for s in path.read_text().splitlines()] \
            if path.exists() else []
    return {"code": proc.returncode, "text": text, "doc": doc, "plans": plans, "cpu": cpu,
            "wall_s": wall}


def _mm(xs: list[float]) -> str:
    return f"{statistics.median(xs):.0f} / {max(xs):.0f}" if xs else "-"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[25, 100], help="robots per team")
    ap.add_argument("--updates", type=int, default=10)
    ap.add_argument("--speedup", type=float, default=1.0)
    ap.add_argument("--extra", default="", help="more drill flags in one string")
    ap.add_argument("--keep", type=Path, default=None, help="keep the drills' folders here")
    ap.add_argument("--write-missions", action="store_true",
                    help="write missions/swarm_<n>.toml for --sizes and exit")
    args = ap.parse_args()
    if args.write_missions:
        for n in args.sizes:
            path = ROOT / "missions" / f"swarm_{n}.toml"
            path.write_text(mission_text(n))
            print(f"wrote {path}")
        return 0
    tmp = tempfile.TemporaryDirectory()
    base = args.keep or Path(tmp.name)
    rows, cpus = [], []
    for n in args.sizes:
        r = run_drill(ROOT / "missions" / f"swarm_{n}.toml", base / f"sw{n}", args.updates,
                      args.speedup, args.extra.split())
        if r["code"] != 0:
            print(f"{n}+{n}: drill exited with {r['code']}:\n{r['text'][-3000:]}")
        doc = r["doc"]
        lam = (f"{doc['initial_lambda2']:.4f} -> {doc['final_lambda2']:.4f}"
               if "final_lambda2" in doc else "-")
        for team, recs in r["plans"].items():
            rows.append(f"| {n}+{n} | {team} | {len(recs)} | "
                        f"{_mm([p['latency_ms'] for p in recs])} | "
                        f"{_mm([p['solve_ms'] for p in recs])} | {lam} | "
                        f"{doc.get('wall_s', float('nan')):.1f} |")
        wall = r["wall_s"]
        cpus.append(f"| {n}+{n} | " + ", ".join(
            f"{k} {v:.1f} s ({100 * v / wall:.0f}%)" for k, v in sorted(r["cpu"].items())) + " |")
    print(f"{args.updates} updates at speedup {args.speedup} {args.extra}")
    print("| robots | team | plans | latency ms median / max | solve ms median / max "
          "| TRUE lambda2 initial -> final | drill wall s |")
    print("|---|---|---|---|---|---|---|")
    print("\n".join(rows))
    print("\n| robots | CPU s of each process (share of the drill's wall time) |\n|---|---|")
    print("\n".join(cpus))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
