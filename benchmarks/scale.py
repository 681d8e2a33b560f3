"""Benchmark: SDP against first order, one best response and whole games, 6+6 to 1000+1000.

Random connected layouts with the case study's link laws and limits: each team on a
jittered 2 m grid, the UGVs offset by (1, 1) m under the UAVs (``grid``), or each team
in one jittered row 2 m apart, the UGV row 3.5-4.2 m beside the UAVs' (``strip``, the
case study's shape). ``time``: for each size, the median wall ms of a best response of
team 0 (after one warm-up call, which compiles the SDP or warm-starts the eigensolver),
the solver's own ms, attempts, and lambda_2 before and after that one response; the SDP
is skipped above 25+25 (memory). ``games``: real games (a mission with ``method``, played
by :func:`~groundstation.model.game.play`, teams alternating) with the first-order
planner, the SDP (up to 12+12) and, as the reference, a naive projected supergradient
ascent written here (dense, up to 40 inner steps, an adaptive step, a step accepted only
if the true lambda_2 rises): lambda_2 after 10 and 20 updates and the median ms per
response.
Run: .venv/bin/python benchmarks/scale.py [time|games|both] [--sizes 6 12 25 100 1000]
[--methods first_order sdp naive]
"""

from __future__ import annotations

import argparse
import statistics
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import scipy.linalg

from groundstation.mission import parse_mission
from groundstation.model.faults import NO_FAULTS, Faults
from groundstation.model.first_order import FirstOrderPlanner
from groundstation.model.game import planner_for, play
from groundstation.model.links import LinkModel, LinkParams, distance_matrix, weights_and_slopes
from groundstation.model.planning import Planner, Response
from groundstation.model.spec import GameSpec, Limits
from groundstation.model.vocab import UpdateStatus

ROOT = Path(__file__).resolve().parents[1]
LINKS = LinkModel(LinkParams(1.0, 3.0, 5.0), LinkParams(1.5, 5.0, 4.0))
LIMITS = Limits((0.6325, 0.6325), ((2.0, 4.0), (0.0, 0.0)), 1.0)
SDP_MAX_PER_TEAM = 25
#: Games: the SDP up to this many robots per team, the naive reference from this many.
SDP_GAME_MAX_PER_TEAM = 12
NAIVE_GAME_MIN_PER_TEAM = 100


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


def strip(per_team: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(2 per_team, 3) positions and team labels: the case study's two rows, longer."""
    rng = np.random.default_rng(seed)
    k = np.arange(per_team)
    uav = np.column_stack([2.0 * k, 0.6 * (k % 2), 3.0 + 0.4 * ((k % 3) - 1)])
    ugv = np.column_stack([2.0 * k + 1.0, 3.5 + 0.7 * (k % 2), np.zeros(per_team)])
    x = np.vstack([uav, ugv])
    x[:, :2] += rng.uniform(-0.3, 0.3, (2 * per_team, 2))
    return x, np.repeat([0, 1], per_team)


LAYOUTS = {"grid": layout, "strip": strip}


def game_spec(x: np.ndarray, teams: np.ndarray, method: str, updates: int) -> GameSpec:
    """The case study's mission (laws, limits, alternating schedule) from positions ``x``."""
    base = (ROOT / "missions" / "paper_case_study.toml").read_text()
    head = base.split("[[teams]]")[0].replace("updates = 20", f"updates = {updates}")
    head = head.replace("tolerance = 1e-3", f'tolerance = 1e-3\nmethod = "{method}"')

    def team(name: str, transport: str, offset: int, band: list[float], pos: np.ndarray) -> str:
        return (f'[[teams]]\nname = "{name}"\ntransport = "{transport}"\nperiod = 2\n'
                f"offset = {offset}\nmin_separation_m = 0.6325\naltitude_m = {band}\n"
                f"positions = {pos.tolist()}\n")

    text = head + team("uav", "mavlink", 0, [2.0, 4.0], x[teams == 0]) + team(
        "ugv", "zenoh", 1, [0.0, 0.0], x[teams == 1])
    return parse_mission(text, f"{method}.toml").game_spec()


class NaiveAscent:
    """The reference: dense projected supergradient ascent on the true lambda_2.

    Up to ``steps`` inner steps ``x + t g`` (g the Fiedler gradient, every pair dense),
    each projected onto the step ball around the response's start and the bands, any
    mover then too close to a robot of its team put back where it was; accepted if the
    true lambda_2 rises (then ``t`` x1.5), else ``t`` x0.5. The first ``t`` moves the
    steepest mover the full step.
    """

    def __init__(self, team_index: np.ndarray, links: LinkModel, limits: Limits,
                 steps: int = 40) -> None:
        self.team_index = np.asarray(team_index, dtype=int)
        self.links, self.limits, self.steps = links, limits, steps

    def _eig(self, x: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        w, s = weights_and_slopes(x, self.team_index, self.links)
        vals, vecs = scipy.linalg.eigh(np.diag(w.sum(axis=1)) - w, subset_by_index=[0, 1])
        return max(float(vals[1]), 0.0), vecs[:, 1], s

    def _too_close(self, x: np.ndarray, i: int) -> bool:
        t = self.team_index
        same = np.flatnonzero((t == t[i]) & (np.arange(len(x)) != i))
        sep = self.limits.min_separation_m[t[i]]
        return bool(np.any(np.linalg.norm(x[same] - x[i], axis=1) < sep - 1e-9))

    def best_response(self, positions_m: np.ndarray, movers, faults: Faults = NO_FAULTS
                      ) -> Response:
        t0 = time.perf_counter()
        x0 = np.array(positions_m, dtype=float)
        move = np.array(sorted({int(m) for m in movers} - set(faults.frozen)), dtype=int)
        bands = np.array([self.limits.altitude_m[t] for t in self.team_index[move]])
        radius = self.limits.max_step_m
        lam0, u, s = self._eig(x0)
        x, lam, t, accepted = x0.copy(), lam0, None, 0
        for _ in range(self.steps):
            coef = s * (u[:, None] - u[None, :]) ** 2 / np.maximum(distance_matrix(x), 1e-12)
            g = (coef.sum(axis=1)[:, None] * x - coef @ x)[move]
            top = float(np.linalg.norm(g, axis=1).max())
            if top <= 0.0:
                break
            t = radius / top if t is None else t
            trial = x.copy()
            off = x[move] + t * g - x0[move]
            r = np.linalg.norm(off, axis=1)
            trial[move] = x0[move] + off * np.minimum(1.0, radius / np.maximum(r, 1e-300))[:, None]
            trial[move, 2] = np.clip(trial[move, 2], bands[:, 0], bands[:, 1])
            changed = True
            while changed:
                changed = False
                for i in move:
                    if np.any(trial[i] != x[i]) and self._too_close(trial, i):
                        trial[i], changed = x[i], True
            lam_t, u_t, s_t = self._eig(trial)
            if lam_t > lam:
                x, lam, u, s, t, accepted = trial, lam_t, u_t, s_t, t * 1.5, accepted + 1
            else:
                t *= 0.5
            if t * top < 1e-4:
                break
        status = UpdateStatus.MOVED if accepted else UpdateStatus.KEPT
        return Response(x, status, "", lam0, lam, float("nan"),
                        (time.perf_counter() - t0) * 1e3, 0.0, accepted)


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


def time_table(sizes: list[int], repeats: int, sdp_repeats: int) -> None:
    print("| robots | method | median ms | solver ms | attempts | status | lambda2 before "
          "| lambda2 after |")
    print("|---|---|---|---|---|---|---|---|")
    for n in sizes:
        x, teams = layout(n)
        movers = np.flatnonzero(teams == 0)
        runs = [("first_order", FirstOrderPlanner(teams, LINKS, LIMITS), repeats)]
        if n <= SDP_MAX_PER_TEAM:
            runs.insert(0, ("sdp", Planner(teams, LINKS, LIMITS), sdp_repeats))
        for name, planner, reps in runs:
            m = measure(planner, x, movers, reps)
            print(f"| {n}+{n} | {name} | {m['wall_ms']:.1f} | {m['solver_ms']:.1f} | "
                  f"{m['attempts']} | {m['status']} | {m['before']:.5g} | {m['after']:.5g} |",
                  flush=True)


def games_table(sizes: list[int], updates: int, only: list[str] | None = None) -> None:
    print("| start | robots | method | lambda2 start | after 10 | after 20 | median ms per "
          "response |")
    print("|---|---|---|---|---|---|---|")
    case = parse_mission((ROOT / "missions" / "paper_case_study.toml").read_text())
    starts = [("case study", 6, case.game_spec())]
    starts += [(name, n, None) for n in sizes for name in LAYOUTS]
    for name, n, spec in starts:
        methods = ["first_order"]
        if n <= SDP_GAME_MAX_PER_TEAM:
            methods.append("sdp")
        if n >= NAIVE_GAME_MIN_PER_TEAM:
            methods.append("naive")
        for method in [m for m in methods if only is None or m in only]:
            if spec is not None:
                game = replace(spec, method="sdp" if method == "sdp" else "first_order",
                               updates=updates)
            else:
                x, teams = LAYOUTS[name](n)
                game = game_spec(x, teams, "sdp" if method == "sdp" else "first_order", updates)
            planner = (NaiveAscent(game.team_array, game.links, game.limits)
                       if method == "naive" else planner_for(game))
            result = play(game, planner, with_team_optimal=False)
            lam = result.lambda2
            ms = statistics.median(u.solve_ms for u in result.updates if u.solve_ms > 0)
            print(f"| {name} | {n}+{n} | {method} | {result.initial_lambda2:.5g} | "
                  f"{lam[min(9, len(lam) - 1)]:.5g} | {lam[-1]:.5g} | {ms:.1f} |", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("what", nargs="?", default="both", choices=("time", "games", "both"))
    ap.add_argument("--sizes", type=int, nargs="+", default=None,
                    help="robots per team (time: 6 12 25 100 1000; games: 12 100)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--sdp-repeats", type=int, default=3)
    ap.add_argument("--updates", type=int, default=20)
    ap.add_argument("--methods", nargs="+", default=None,
                    choices=("first_order", "sdp", "naive"),
                    help="games: only these methods (default: all that apply)")
    args = ap.parse_args()
    if args.what in ("time", "both"):
        time_table(args.sizes or [6, 12, 25, 100, 1000], args.repeats, args.sdp_repeats)
    if args.what in ("games", "both"):
        games_table(args.sizes or [12, 100], args.updates, args.methods)


if __name__ == "__main__":
    main()
