"""The ``study`` subcommand's flags and entry point (light: the study is imported only
when it runs, so ``groundstation --help`` and the other commands do not pay for it)."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from groundstation.attack_kinds import KINDS


def add_parser(sub) -> None:
    """The ``study`` subcommand's flags."""
    s = sub.add_parser(
        "study", help="play many generated missions with and without worst-case attacks",
        description="Generate --missions random connected missions (strips and clusters, the "
        "paper's link laws unless --links), play each without attack and under each worst-case "
        "attack, transient (update 6, 2 updates) and persistent (update 10 to the end), on the "
        "code path of `simulate`, and report with 95%% intervals: which attack hurts most, "
        "drop and recovery, updates to equilibrium, equilibrium over team optimum, cross-team "
        "links of the untouched team, and the paper's claims against them. Writes study.json, "
        "study.parquet and figures to --out. Ctrl-C keeps the finished missions; --resume DIR "
        "continues. See docs/study.md.")
    s.add_argument("--size", default="6+6", metavar="UAVS+UGVS", help="robots per team (6+6)")
    s.add_argument("--missions", type=int, default=200, help="missions to generate (200)")
    s.add_argument("--seed", type=int, default=0, help="seed of the generator (0)")
    s.add_argument("--attacks", default=",".join(KINDS), metavar="KINDS",
                   help=f"comma-separated {','.join(KINDS)}, or none (default: all of them)")
    s.add_argument("--layout", default="mixed", choices=("strip", "cluster", "mixed"),
                   help="starting layouts (mixed: strip or cluster per mission)")
    s.add_argument("--updates", type=int, default=20, help="updates per game (20)")
    s.add_argument("--method", default="auto", choices=("sdp", "first_order", "auto"),
                   help="best response (auto: the SDP up to 24 robots)")
    s.add_argument("--links", nargs="+", default=None, metavar="LAW",
                   help="link laws: same_team=RHO1,RHO2,ALPHA [cross_team=RHO1,RHO2,ALPHA] "
                        "(default: the paper's)")
    s.add_argument("--no-team-optimal", action="store_true",
                   help="skip the centralized benchmark (no price of anarchy; faster)")
    s.add_argument("--workers", type=int, default=None,
                   help="local worker processes (default: all cores)")
    s.add_argument("--ray", default=None, metavar="ADDRESS",
                   help="run the missions on a Ray cluster (auto, HOST:PORT); needs the "
                        "cluster extra: pip install '.[cluster]'")
    s.add_argument("--out", type=Path, default=None, help="output folder (default: runs/study-SEED-...)")
    s.add_argument("--resume", type=Path, default=None, metavar="DIR",
                   help="continue the study in DIR (its own configuration; plays what is missing)")
    s.add_argument("--quiet", action="store_true", help="print nothing but errors")


def main(args: argparse.Namespace) -> int:
    """``groundstation study``; the exit code (0 done, 1 a mission failed, 2 bad input, 130
    interrupted)."""
    from groundstation.protocol.flags import check
    from groundstation.study.backends import BackendError, StudyTaskError
    from groundstation.study.run import StudyError, config_from_args, run

    try:
        check("--workers", args.workers, optional=True)
    except ValueError as exc:
        raise StudyError(str(exc)) from None
    cfg = config_from_args(args)
    out = args.resume if args.resume is not None else args.out
    if out is None:
        out = Path("runs") / f"study-{cfg.seed}-{time.strftime('%Y%m%d-%H%M%S')}"
    try:
        return run(cfg, Path(out), workers=args.workers, ray=args.ray, quiet=args.quiet)
    except (BackendError, StudyTaskError) as exc:
        print(f"groundstation study: error: {exc}", file=sys.stderr)
        return 1
