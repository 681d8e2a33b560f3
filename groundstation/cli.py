"""`groundstation` command line: thin subcommands over importable run() functions."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from groundstation.mission import MissionError

EPILOG = """examples:
  groundstation simulate missions/paper_case_study.toml
  groundstation simulate missions/paper_case_study.toml --attack all --out runs/demo
  groundstation simulate missions/paper_attacks_persistent.toml --attack all
"""


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="groundstation", epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Ground station for two-team connectivity control (Chen & Zhu's game).")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    s = sub.add_parser(
        "simulate", help="play the game in one process (no network) and plot it",
        description="Play the two-team game of MISSION in one process: each team's best "
                    "response is the paper's SDP; prints one row per update, writes "
                    "results.json and the paper's figures (PNG) to --out.")
    s.add_argument("mission", type=Path, help="mission file (TOML), e.g. missions/paper_case_study.toml")
    s.add_argument("--out", type=Path, default=None,
                   help="output folder (default: a fresh folder under runs/)")
    s.add_argument("--attack", default="mission", choices=("mission", "none", "gps", "jam", "dos", "all"),
                   help="'mission': the attacks as written (default); 'none': no attack; "
                        "gps|jam|dos: only the mission's attacks of that kind, or a worst-case one "
                        "at --attack-start; 'all': no attack and each kind, one run each, "
                        "plotted together (Fig. 3)")
    s.add_argument("--updates", type=int, default=None, help="number of update slots (default: mission's)")
    s.add_argument("--attack-start", type=int, default=6,
                   help="first update of an attack the mission does not define (default 6)")
    s.add_argument("--attack-duration", type=int, default=2,
                   help="its duration in updates; 0 = until the end (default 2)")
    s.add_argument("--no-team-optimal", action="store_true",
                   help="skip the centralized benchmark (faster)")
    s.add_argument("--quiet", action="store_true", help="print nothing but errors")
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code (2 on bad input, with a one-line error)."""
    args = _parser().parse_args(argv)
    try:
        if args.command == "simulate":
            from groundstation.simulate import SimulateConfig, run

            if args.updates is not None and args.updates < 1:
                raise MissionError("--updates must be >= 1")
            if args.attack_start < 1 or args.attack_duration < 0:
                raise MissionError("--attack-start must be >= 1 and --attack-duration >= 0")
            return run(SimulateConfig(args.mission, args.out, args.attack, args.updates,
                                      args.attack_start, args.attack_duration,
                                      not args.no_team_optimal, args.quiet))
    except MissionError as exc:
        print(f"groundstation: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("groundstation: interrupted", file=sys.stderr)
        return 130
    return 2


if __name__ == "__main__":
    sys.exit(main())
