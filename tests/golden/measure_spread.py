"""How far the golden game moves when nothing but the arithmetic changes.

Run from the repository root: ``.venv/bin/python tests/golden/measure_spread.py [--json F]``.
It plays the golden command (``simulate missions/paper_case_study.toml --attack all
--no-team-optimal``) once as is (the reference) and once under each legitimate variation:

* starts moved by up to 1e-9 m (three seeds): the rounding of another machine, injected
  at the start, where the game has the most updates to amplify it;
* Clarabel with tighter and looser tolerances than its default (1e-8) the project uses;
  set in ``groundstation.model.sdp.SOLVER_OPTIONS``, the model is not touched;
* OpenBLAS (numpy's and scipy's, which Clarabel calls for its SDP cones) on 1 and 2
  threads, and on the kernels of older x86-64 CPUs (``OPENBLAS_CORETYPE``), and numpy's
  SIMD loops without AVX-512 (``NPY_DISABLE_CPU_FEATURES``): another CPU's paths here;

and under each deliberately changed game of ``CHANGED``, which the golden test must catch.
Each variant runs in a child process (its environment is read when numpy loads). The
report: per variant, the largest differences from the reference and the ratio to the
golden tolerance of ``golden_compare``; per run and update, the worst over the legitimate
variants (and the golden file itself); the envelopes that are ``golden_compare``'s tables;
and the comparison's mismatches. tests/golden/README.md keeps the numbers and how the
tolerance was derived from them.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from golden_compare import lambda2_tolerance, mismatches, position_tolerance  # noqa: E402
from mission_variant import write_variant  # noqa: E402
from regenerate import GOLDEN, MISSION, ROOT, RUNS, play  # noqa: E402

THREADS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def clarabel_tol(t: float) -> dict:
    """Clarabel's termination tolerances at ``t`` (its defaults: 1e-8, k/t ratio 1e-6)."""
    return {"tol_gap_abs": t, "tol_gap_rel": t, "tol_feas": t, "tol_ktratio": 100 * t}


#: name -> what is varied: ``nudge_m``/``seed`` (start positions), ``solver`` (Clarabel
#: settings), ``env`` (the child's environment)
VARIANTS: dict[str, dict] = {
    **{f"starts +-1e-9 m, seed {s}": {"nudge_m": 1e-9, "seed": s} for s in range(3)},
    "clarabel tol 1e-10": {"solver": clarabel_tol(1e-10)},
    "clarabel tol 1e-9": {"solver": clarabel_tol(1e-9)},
    "clarabel tol 1e-7": {"solver": clarabel_tol(1e-7)},
    "blas 1 thread": {"env": dict.fromkeys(THREADS, "1")},
    "blas 2 threads": {"env": dict.fromkeys(THREADS, "2")},
    "openblas Haswell": {"env": {"OPENBLAS_CORETYPE": "Haswell"}},
    "openblas SandyBridge": {"env": {"OPENBLAS_CORETYPE": "SandyBridge"}},
    "openblas Nehalem": {"env": {"OPENBLAS_CORETYPE": "Nehalem"}},
    "numpy without AVX-512": {"env": {"NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR"}},
}
#: games that differ from the golden one; every one must fail the comparison
CHANGED: dict[str, dict] = {
    "min_separation_m -0.5%": {"teams": {"min_separation_m": 0.6325 * 0.995}},
    "min_separation_m -0.1%": {"teams": {"min_separation_m": 0.6325 * 0.999}},
    "max_step_m -1%": {"game": {"max_step_m": 0.99}},
    "max_step_m +1%": {"game": {"max_step_m": 1.01}},
    "same-team alpha +0.1%": {"links": {"same_team": {"alpha": 5.005}}},
    "cross-team rho2 +0.1%": {"links": {"cross_team": {"rho2_m": 5.005}}},
}


def child(name: str, out: Path) -> None:
    """Play variant ``name`` and write its golden fields to ``out``/essentials.json."""
    v = {"reference": {}, **VARIANTS, **CHANGED}[name]
    if v.get("solver"):
        from groundstation.model import sdp

        sdp.SOLVER_OPTIONS.update(v["solver"])
    mission = MISSION
    if v.get("nudge_m") or v.get("game") or v.get("teams") or v.get("links"):
        mission = write_variant(MISSION, out / "mission.toml", nudge_m=v.get("nudge_m", 0.0),
                                seed=v.get("seed", 0), game=v.get("game"), teams=v.get("teams"),
                                links=v.get("links"))
    runs = play(out / "simulate", mission)
    (out / "essentials.json").write_text(json.dumps(runs))


def run_child(name: str, tmp: Path) -> dict:
    out = tmp / name.replace(" ", "_").replace("/", "_")
    out.mkdir()
    env = {**os.environ, **{"reference": {}, **VARIANTS, **CHANGED}[name].get("env", {})}
    done = subprocess.run([sys.executable, __file__, "--child", name, str(out)], env=env,
                          cwd=ROOT, capture_output=True, text=True, timeout=900)
    if done.returncode != 0:
        raise SystemExit(f"{name}: exit {done.returncode}\n{done.stderr[-2000:]}")
    return json.loads((out / "essentials.json").read_text())


def spread(got: dict, ref: dict) -> dict:
    """Per run and update: |d lambda_2|, its relative size, max |d position| (m), the
    ratios to the golden tolerances, and which exact fields changed."""
    out = {}
    for run in RUNS:
        g, r = got[run], ref[run]
        lg, lr = np.array(g["lambda2"]), np.array(r["lambda2"])
        dpos = np.abs(np.array(g["positions"]) - np.array(r["positions"])).max(axis=(1, 2))
        dl = np.abs(lg - lr)
        k = np.arange(1, len(lr) + 1)
        gain = {}
        for name, x in (("got", g), ("ref", r)):
            before = np.array(x.get("lambda2_before", [np.nan] * len(lr)))
            gain[name] = (np.array(x["lambda2"]) - before) / before
        out[run] = {
            "d_lambda2": dl.tolist(), "rel_lambda2": (dl / np.abs(lr)).tolist(),
            "d_gain": np.abs(gain["got"] - gain["ref"]).tolist(),
            "d_position_m": dpos.tolist(),
            "ratio_lambda2": (dl / lambda2_tolerance(k, lr)).tolist(),
            "ratio_position": (dpos / position_tolerance(k)).tolist(),
            "exact_changed": _changed(g, r),
        }
    return out


def _changed(g: dict, r: dict) -> list[str]:
    """The exact fields that differ, with where and how (``status@12 moved->kept``)."""
    out = []
    if g["converged_at"] != r["converged_at"]:
        out.append(f"converged_at {r['converged_at']}->{g['converged_at']}")
    for field in (f for f in ("status", "attack") if f in g and f in r):
        out += [f"{field}@{k} {b}->{a}" for k, (a, b) in enumerate(zip(g[field], r[field], strict=True), 1)
                if a != b]
    return out


def _commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, text=True,
                              capture_output=True).stdout.strip()
    except OSError:
        return "unknown"


def _cpu() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            return next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        return platform.processor()


def _max(values) -> float:
    values = [v for v in values if v == v]  # the golden file has no gains: nan
    return max(values) if values else float("nan")


def _up(v: float) -> float:
    """``v`` rounded up to two significant digits (a table of them stays above the data)."""
    if v <= 0:
        return 0.0
    scale = 10.0 ** (np.floor(np.log10(v)) - 1)
    return float(np.ceil(v / scale * (1 - 1e-12)) * scale)


def envelope(results: dict[str, dict], key: str) -> np.ndarray:
    """Per update, the worst ``key`` over the legitimate variants and every run, then the
    running maximum (a spread seen at update j may be there at any later update)."""
    legit = [n for n in results if n not in CHANGED]
    worst = [_max(results[n][run][key][i] for n in legit for run in RUNS)
             for i in range(len(results[legit[0]][RUNS[0]][key]))]
    return np.maximum.accumulate(np.nan_to_num(worst))


def report(results: dict[str, dict]) -> None:
    print(f"{'variant':<28} {'run':>4} {'max|dl2|':>9} {'max rel':>9} {'max|dx| m':>9} "
          f"{'max|dgain|':>10} {'l2/tol':>7} {'x/tol':>7}  exact fields changed")
    for name, s in results.items():
        for run in RUNS:
            d = s[run]
            print(f"{name:<28} {run:>4} {max(d['d_lambda2']):9.2e} {max(d['rel_lambda2']):9.2e} "
                  f"{max(d['d_position_m']):9.2e} {_max(d['d_gain']):10.2e} "
                  f"{max(d['ratio_lambda2']):7.3f} {max(d['ratio_position']):7.3f}  "
                  f"{', '.join(d['exact_changed']) or '-'}")
    legit = [n for n in results if n not in CHANGED]
    keys = ("d_lambda2", "rel_lambda2", "d_position_m", "d_gain", "ratio_lambda2",
            "ratio_position")
    print("\nworst over the legitimate variants and the golden file, per update:")
    for run in RUNS:
        print(f"  {run}:  k  max|dl2|   max rel  max|dx| m max|dgain|  l2/tol   x/tol")
        for i in range(len(results[legit[0]][run]["d_lambda2"])):
            row = [_max(results[n][run][key][i] for n in legit) for key in keys]
            print(f"     {i + 1:>4} {row[0]:9.2e} {row[1]:9.2e} {row[2]:9.2e} {row[3]:10.2e} "
                  f"{row[4]:7.3f} {row[5]:7.3f}")
    print("\nenvelopes over all runs (running maximum), k = 1..:")
    for key in ("rel_lambda2", "d_position_m", "d_gain"):
        print(f"  {key}: ({', '.join(f'{_up(v):.1e}' for v in envelope(results, key))})")
    print("\nthe golden comparison against the reference (0 for every legitimate variant):")
    for name, s in results.items():
        if "mismatches" in s:
            first = s["mismatches"][0] if s["mismatches"] else ""
            print(f"  {name:<28} {len(s['mismatches']):>4} mismatches  {first}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--child", nargs=2, metavar=("VARIANT", "DIR"), help=argparse.SUPPRESS)
    ap.add_argument("--json", type=Path, help="also write every number to this file")
    ap.add_argument("--only", nargs="*", help="variants to play (default: all)")
    args = ap.parse_args()
    if args.child:
        child(args.child[0], Path(args.child[1]))
        return 0
    names = args.only or [*VARIANTS, *CHANGED]
    results: dict[str, dict] = {}
    with tempfile.TemporaryDirectory() as tmp:
        ref = run_child("reference", Path(tmp))
        golden = json.loads(GOLDEN.read_text())["runs"]
        results["golden file"] = {**spread(golden, ref), "mismatches": mismatches(golden, ref)}
        for name in names:
            t0 = time.perf_counter()
            got = run_child(name, Path(tmp))
            results[name] = spread(got, ref)
            results[name]["mismatches"] = mismatches(got, ref)
            print(f"played {name} ({time.perf_counter() - t0:.0f} s)", file=sys.stderr)
    report(results)
    if args.json:
        meta = {"date": time.strftime("%Y-%m-%d"), "commit": _commit(), "cpu": _cpu(),
                "reference": "this machine's play of the golden command"}
        args.json.write_text(json.dumps({"meta": meta, "variants": results}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
