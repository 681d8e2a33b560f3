"""Benchmark: the SDP's EDM condition, full (one n x n cone) against reduced and off.

Two parts. ``time``: on the random connected grids of ``benchmarks/scale.py`` (6+6,
12+12, 25+25), the median wall ms and solver ms of one best response of team 0 for
each mode, the modes interleaved so that a busy host slows them alike, and lambda_2
after it. ``games``: whole games (teams alternating) from the case study's start and
from the grids, per mode: lambda_2 at the end, the largest position difference from
the full condition's game, and the total solver seconds; ``--step`` raises the step
bound (the EDM condition binds when steps are large against the distances).
Run: .venv/bin/python benchmarks/edm.py [time|games|both] [--sizes 6 12 25] [--repeats 3]
[--subspace 10] [--step 1.0]
"""

from __future__ import annotations

import argparse
import statistics
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from scale import LIMITS, LINKS, layout  # noqa: E402

from groundstation.mission import load_mission  # noqa: E402
from groundstation.model.game import play  # noqa: E402
from groundstation.model.planning import Planner  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
MODES = ("full", "reduced", "off")


def cones(planner: Planner) -> str:
    """PSD cone sizes of the planner's compiled SDP, e.g. "50, 50" or "50, 6 x25"."""
    sdp = next(iter(planner._cache.values()))
    sizes = [c.args[0].shape[0] for c in sdp.problem.constraints if type(c).__name__ == "PSD"]
    sizes += [v.shape[0] for v in sdp.problem.variables() if v.is_psd()]
    head, rest = sizes[0], sizes[1:]
    if rest and len(set(rest)) == 1 and len(rest) > 1:
        return f"{head}, {rest[0]} x{len(rest)}"
    return ", ".join(str(s) for s in sizes)


def time_modes(sizes: list[int], repeats: int, subspace: int = 0) -> None:
    """Print the per-size, per-mode timing table (``subspace``: the LMI's, 0 = full)."""
    print(f"LMI subspace {subspace or 'none (full LMI)'}")
    print("| robots | EDM condition | PSD cones | median wall ms | median solver ms | "
          "lambda2 before | lambda2 after |")
    print("|---|---|---|---|---|---|---|")
    for n in sizes:
        x, teams = layout(n)
        movers = np.flatnonzero(teams == 0)
        planners = {mode: Planner(teams, LINKS, LIMITS, edm=mode, subspace=subspace)
                    for mode in MODES}
        first = {mode: p.best_response(x, movers) for mode, p in planners.items()}
        walls: dict[str, list[float]] = {mode: [] for mode in MODES}
        solvers: dict[str, list[float]] = {mode: [] for mode in MODES}
        for _ in range(repeats):
            for mode, p in planners.items():
                r = p.best_response(x, movers)
                walls[mode].append(r.solve_ms / r.attempts)
                solvers[mode].append(r.solver_ms / r.attempts)
        for mode, p in planners.items():
            r = first[mode]
            print(f"| {n}+{n} | {mode} | {cones(p)} | {statistics.median(walls[mode]):.0f} | "
                  f"{statistics.median(solvers[mode]):.0f} | {r.lambda2_before:.6f} | "
                  f"{r.lambda2_after:.6f} |", flush=True)


def games(sizes: list[int], updates: int, step_m: float, big_updates: int) -> None:
    """Print the per-start, per-mode game table."""
    case = load_mission(ROOT / "missions" / "paper_case_study.toml").game_spec()
    limits = replace(case.limits, max_step_m=step_m)
    starts = [("case study", replace(case, limits=limits, updates=updates))]
    for n in sizes:
        x, teams = layout(n, seed=1)
        starts.append((f"grid {n}+{n}", replace(
            case, vehicle_ids=tuple(f"r{i}" for i in range(2 * n)),
            team_index=tuple(int(t) for t in teams),
            start_positions_enu_m=tuple(tuple(float(v) for v in p) for p in x),
            limits=limits, method="sdp", updates=updates if n < 25 else big_updates)))
    print(f"step bound {step_m} m")
    print("| start | updates | EDM condition | lambda2 start | lambda2 end | "
          "max position diff to full m | solver s | kept/shrunk updates |")
    print("|---|---|---|---|---|---|---|---|")
    for name, spec in starts:
        ref = None
        for mode in MODES:
            s = replace(spec, edm_condition=mode)
            g = play(s, with_team_optimal=False)
            pos = np.array([u.positions_m for u in g.updates])
            ref = pos if ref is None else ref
            diff = float(np.abs(pos - ref).max())
            solver_s = sum(u.solver_ms for u in g.updates) / 1e3
            odd = sum(str(u.status) in ("kept", "shrunk") for u in g.updates)
            print(f"| {name} | {len(g.updates)} | {mode} | {g.initial_lambda2:.6f} | "
                  f"{g.lambda2[-1]:.6f} | {diff:.2g} | {solver_s:.1f} | {odd} |", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("part", nargs="?", choices=("time", "games", "both"), default="both")
    ap.add_argument("--sizes", type=int, nargs="+", default=[6, 12, 25], help="robots per team")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--updates", type=int, default=20, help="game updates (case study, grids)")
    ap.add_argument("--big-updates", type=int, default=6, help="game updates at 25+25")
    ap.add_argument("--step", type=float, default=1.0, help="step bound in the games, m")
    ap.add_argument("--subspace", type=int, default=0, help="time with this LMI subspace")
    args = ap.parse_args()
    if args.part in ("time", "both"):
        time_modes(args.sizes, args.repeats, args.subspace)
    if args.part in ("games", "both"):
        games([n for n in args.sizes if n > 6], args.updates, args.step, args.big_updates)


if __name__ == "__main__":
    main()
