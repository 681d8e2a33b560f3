"""Benchmark: CPU seconds per study mission, the attacked games branched or replayed.

Two measurements on 6+6 missions (the study's default shape):

* ``--study``: ``groundstation study --missions N --seed S --workers W`` into a scratch
  folder, and its ``study.json`` ``throughput`` (missions/s per core, CPU s per mission;
  the first missions of each worker compile their SDPs). With ``--against DIR`` its
  ``study.json`` is compared with DIR's, number by number (wall time and throughput left
  out): the largest difference is printed.
* in one process (default): missions 0..N-1 of seed S through ``play_mission``, each played
  twice in alternation, its attacked games branched from the attack-free one and replayed
  from the start, so that a load that comes and goes weighs on both alike; CPU s per
  mission of each, their ratio, solves per mission, and whether the rows are equal.

Run: .venv/bin/python benchmarks/study.py [--missions 6] [--seed 7] [--study [--workers 2]
[--against DIR]]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SKIP = {"wall_s", "throughput", "backend"}


def largest_difference(a, b, path: str = "") -> tuple[float, str]:
    """The largest absolute difference between the numbers of two study.json documents
    (their structure and every other value must be equal)."""
    if isinstance(a, dict):
        if set(a) != set(b):
            raise ValueError(f"{path or '/'}: keys differ: {sorted(set(a) ^ set(b))}")
        parts = [largest_difference(a[k], b[k], f"{path}/{k}") for k in a
                 if not (path == "" and k in SKIP)]
        return max(parts, default=(0.0, ""))
    if isinstance(a, list):
        if len(a) != len(b):
            raise ValueError(f"{path}: lengths differ")
        return max((largest_difference(u, v, f"{path}[{i}]") for i, (u, v) in
                    enumerate(zip(a, b, strict=True))), default=(0.0, ""))
    if isinstance(a, float) and isinstance(b, (int, float)):
        if math.isnan(a) and math.isnan(b):
            return 0.0, path
        return abs(a - b), path
    if a != b:
        raise ValueError(f"{path}: {a!r} != {b!r}")
    return 0.0, path


def run_study(missions: int, seed: int, workers: int, against: Path | None) -> dict:
    out = Path(tempfile.mkdtemp(prefix="bench-study-"))
    load0 = os.getloadavg()
    subprocess.run([str(Path(sys.executable).parent / "groundstation"), "study",
                    "--missions", str(missions),
                    "--seed", str(seed), "--workers", str(workers), "--out", str(out / "s"),
                    "--quiet"], check=True, cwd=ROOT)
    doc = json.loads((out / "s" / "study.json").read_text())
    res = {"study": str(out / "s"), "load_before": load0, "load_after": os.getloadavg(),
           **doc["throughput"]}
    if against is not None:
        diff, where = largest_difference(json.loads((against / "study.json").read_text()), doc)
        res["against"] = str(against)
        res["largest_difference"] = diff
        res["largest_difference_at"] = where if diff > 0 else None
    return res


def in_process(missions: int, seed: int) -> dict:
    from groundstation.study.backends import THREAD_ENV

    os.environ.update(THREAD_ENV)  # one BLAS thread, as in a study's workers
    import cvxpy.reductions.solvers.conic_solvers.clarabel_conif as clarabel_conif

    from groundstation.model import game
    from groundstation.study import tasks
    from groundstation.study.generate import MissionShape

    solves = [0]
    solve = clarabel_conif.CLARABEL.solve_via_data

    def counted(*args, **kwargs):
        solves[0] += 1
        return solve(*args, **kwargs)

    clarabel_conif.CLARABEL.solve_via_data = counted
    branched = tasks.play

    def replayed(spec, planner=None, updates=None, *, start=None, **kw):
        return game.play(spec, planner, updates, **kw)

    load0 = os.getloadavg()
    cpu = {"branched": [], "replayed": []}
    count = {"branched": [], "replayed": []}
    equal = True
    tasks.play_mission(tasks.StudyTask(MissionShape(), seed, missions))  # compile first
    for i in range(missions):
        task = tasks.StudyTask(MissionShape(), seed, i)
        rows = {}
        order = ("branched", "replayed") if i % 2 == 0 else ("replayed", "branched")
        for how in order:
            tasks.play = branched if how == "branched" else replayed
            solves[0] = 0
            c0 = time.process_time()
            rows[how] = tasks.play_mission(task)["rows"]
            cpu[how].append(time.process_time() - c0)
            count[how].append(solves[0])
        equal = equal and rows["branched"] == rows["replayed"]
    tasks.play = branched
    mean = {k: sum(v) / len(v) for k, v in cpu.items()}
    return {"missions": missions, "seed": seed, "load_before": load0,
            "load_after": os.getloadavg(),
            "cpu_s_per_mission": mean,
            "missions_per_cpu_s": {k: 1.0 / v for k, v in mean.items()},
            "solves_per_mission": {k: sum(v) / len(v) for k, v in count.items()},
            "speedup": mean["replayed"] / mean["branched"], "rows_equal": equal}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--missions", type=int, default=6)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--study", action="store_true", help="run groundstation study instead")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--against", type=Path, default=None,
                    help="with --study: a study folder of the same study to compare with")
    args = ap.parse_args()
    if args.study:
        res = run_study(args.missions, args.seed, args.workers, args.against)
    else:
        res = in_process(args.missions, args.seed)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True, cwd=ROOT).stdout.strip()
    print(json.dumps({"commit": commit, "date": time.strftime("%Y-%m-%d"), **res}, indent=2))


if __name__ == "__main__":
    main()
