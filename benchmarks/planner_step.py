"""Benchmark: cost of one best response (cached Parameters vs rebuilt) and equilibrium quality.

For 6+6, 12+12 and 25+25 robots: median wall ms of a repeated best response with the
problem built once (build+solve, retries included), the solver's own ms, their ratio,
the same for a naive rebuild per step, and lambda_2 of the game's equilibrium against
the team optimum. Run: .venv/bin/python benchmarks/planner_step.py [--sizes 6 12 25]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from groundstation.mission import parse_mission
from groundstation.model.game import planner_for, play, team_optimum
from groundstation.model.links import weights_and_slopes
from groundstation.model.sdp import BestResponseSdp

ROOT = Path(__file__).resolve().parents[1]


def mission_text(n_per_team: int, updates: int, edm: bool, subspace: int = 0) -> str:
    """The case study's laws and limits with n robots per team on two staggered strips."""
    base = (ROOT / "missions" / "paper_case_study.toml").read_text()
    head = base.split("[[teams]]")[0].replace("updates = 20", f"updates = {updates}")
    head = head.replace("tolerance = 1e-3", f"tolerance = 1e-3\nedm_condition = {str(edm).lower()}"
                        f"\nlmi_subspace = {subspace}")
    cols = int(np.ceil(np.sqrt(n_per_team)))
    uav, ugv = [], []
    for k in range(n_per_team):
        r, c = divmod(k, cols)
        uav.append([2.0 * c, 2.0 * r, 3.0 + 0.4 * ((k % 3) - 1)])
        ugv.append([2.0 * c + 1.0, 2.0 * r + 1.0, 0.0])

    def team(name, transport, offset, band, pos):
        return (f'[[teams]]\nname = "{name}"\ntransport = "{transport}"\nperiod = 2\n'
                f"offset = {offset}\nmin_separation_m = 0.6325\naltitude_m = {band}\n"
                f"positions = {pos}\n")

    return head + team("uav", "mavlink", 0, [2.0, 4.0], uav) + team("ugv", "zenoh", 1, [0.0, 0.0], ugv)


def step_cost(mission, repeats: int) -> dict:
    spec = mission.game_spec()
    planner = planner_for(spec)
    x = spec.start_m
    movers = np.flatnonzero(spec.team_array == 0)
    planner.best_response(x, movers)  # compile once
    walls, solvers = [], []
    for _ in range(repeats):
        r = planner.best_response(x, movers)
        walls.append(r.solve_ms / r.attempts)
        solvers.append(r.solver_ms / r.attempts)
    sdp = next(iter(planner._cache.values()))
    w, s = weights_and_slopes(x, spec.team_array, spec.links)
    naive = []
    for _ in range(max(2, repeats // 3)):
        t0 = time.perf_counter()
        fresh = BestResponseSdp(sdp.topology, edm=spec.edm_condition, subspace=spec.lmi_subspace)
        fresh.solve(x, w, s, np.full(len(movers), 1.0), 2.0 - x[movers, 2], 4.0 - x[movers, 2])
        naive.append((time.perf_counter() - t0) * 1e3)
    wall, solver = statistics.median(walls), statistics.median(solvers)
    return {"wall_ms": wall, "solver_ms": solver, "ratio": wall / solver,
            "naive_ms": statistics.median(naive), "naive_ratio": statistics.median(naive) / solver}


def equilibrium(mission) -> dict:
    spec = mission.game_spec()
    planner = planner_for(spec)
    t0 = time.perf_counter()
    result = play(spec, planner, with_team_optimal=False)
    game_s = time.perf_counter() - t0
    final = float(result.lambda2[-1])
    optimum = team_optimum(planner, spec, result.updates[-1].positions_m)
    return {"lambda2": final, "team_optimal": optimum, "fraction": final / optimum,
            "converged_at": result.converged_at, "game_s": game_s}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[6, 12, 25])
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--updates", type=int, default=20)
    ap.add_argument("--no-equilibrium", action="store_true", help="only time the step")
    ap.add_argument("--subspace", type=int, default=10, help="k of the subspace-LMI variant")
    args = ap.parse_args()
    print("| robots | EDM | LMI | build+solve ms | solver ms | ratio | naive rebuild ms | naive ratio "
          "| equilibrium lambda2 | team optimum | fraction | converged at | game s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for n in args.sizes:
        for edm, k in ((True, 0), (False, 0), (False, args.subspace)):
            m = parse_mission(mission_text(n, args.updates, edm, k), f"bench-{n}+{n}")
            c = step_cost(m, args.repeats if n < 25 else 3)
            # the full game at 25+25 with the EDM condition takes ~20 s per update here
            skip = args.no_equilibrium or (n > 12 and edm)  # ~20 s per update
            e = {} if skip else equilibrium(m)
            eq = (f"{e['lambda2']:.3f} | {e['team_optimal']:.3f} | {100 * e['fraction']:.1f}% | "
                  f"{e['converged_at']} | {e['game_s']:.1f}") if e else "- | - | - | - | -"
            lmi = "full" if not k else f"{k} eigvecs"
            print(f"| {n}+{n} | {'yes' if edm else 'no'} | {lmi} | {c['wall_ms']:.1f} | "
                  f"{c['solver_ms']:.1f} | {c['ratio']:.2f} | {c['naive_ms']:.1f} | "
                  f"{c['naive_ratio']:.1f} | {eq} |",
                  flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
