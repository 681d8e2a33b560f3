"""Benchmark: one best response, SDP against first-order, from 6+6 up to 1000+1000 robots.

Random connected layouts with the case study's link laws and limits: each team on a
jittered 2 m grid, the UGVs offset by (1, 1) m under the UAVs. For each size, the
median wall ms of a best response of team 0 (after one warm-up call, which compiles
the SDP or warm-starts the eigensolver), the solver's own ms, attempts, and lambda_2
before and after that one response. The SDP is skipped above 25+25 (memory).
Run: .venv/bin/python benchmarks/scale.py [--sizes 6 12 25 100 1000] [--repeats 5]
"""

from __future__ import annotations

import argparse
import statistics

import numpy as np

from groundstation.model.first_order import FirstOrderPlanner
from groundstation.model.links import LinkModel, LinkParams
from groundstation.model.planning import Planner
from groundstation.model.spec import Limits

LINKS = LinkModel(LinkParams(1.0, 3.0, 5.0), LinkParams(1.5, 5.0, 4.0))
LIMITS = Limits((0.6325, 0.6325), ((2.0, 4.0), (0.0, 0.0)), 1.0)
SDP_MAX_PER_TEAM = 25


def layout(per_team: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(2 per_team, 3) positions and team labels: two jittered, staggered 2 m grids."""
    rng = np.random.default_rng(seed)
    cols = int(np.ceil(np.sqrt(per_team)))
    k = np.arange(per_team)
    gx, gy = 2.0 * (k % cols), 2.0 * (k // cols)
    jitter = rng.uniform(-0.3, 0.3, (2 * per_team, 2))
    uav = np.column_stack([gx, gy, 3.0 + rng.uniform(-0.5, 0.5, per_team)])
    ugv = np.column_stack([gx + 1.0, gy + 1.0, np.zeros(per_team)])
    x = np.vstack([uav, ugv])
    x[:, :2] += jitter
    return x, np.repeat([0, 1], per_team)


def measure(planner, x: np.ndarray, movers: np.ndarray, repeats: int) -> dict:
    first = planner.best_response(x, movers)  # warm-up: compile / warm start
    walls, solvers = [], []
    for _ in range(repeats):
        r = planner.best_response(x, movers)
        walls.append(r.solve_ms)
        solvers.append(r.solver_ms)
    return {"wall_ms": statistics.median(walls), "solver_ms": statistics.median(solvers),
            "attempts": first.attempts, "status": str(first.status),
            "before": first.lambda2_before, "after": first.lambda2_after}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[6, 12, 25, 100, 1000],
                    help="robots per team")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--sdp-repeats", type=int, default=3)
    args = ap.parse_args()
    print("| robots | method | median ms | solver ms | attempts | status | lambda2 before "
          "| lambda2 after |")
    print("|---|---|---|---|---|---|---|---|")
    for n in args.sizes:
        x, teams = layout(n)
        movers = np.flatnonzero(teams == 0)
        runs = [("first_order", FirstOrderPlanner(teams, LINKS, LIMITS), args.repeats)]
        if n <= SDP_MAX_PER_TEAM:
            runs.insert(0, ("sdp", Planner(teams, LINKS, LIMITS), args.sdp_repeats))
        for name, planner, repeats in runs:
            m = measure(planner, x, movers, repeats)
            print(f"| {n}+{n} | {name} | {m['wall_ms']:.1f} | {m['solver_ms']:.1f} | "
                  f"{m['attempts']} | {m['status']} | {m['before']:.5g} | {m['after']:.5g} |",
                  flush=True)


if __name__ == "__main__":
    main()
