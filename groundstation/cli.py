"""`groundstation` command line: thin subcommands over importable run() functions."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from groundstation.attack_kinds import DRILL_SPOOF_STRATEGIES, KINDS
from groundstation.protocol import logs
from groundstation.transport.c2 import link_kinds

EPILOG = """examples:
  groundstation drill missions/paper_case_study.toml --speedup 5
  groundstation plan missions/paper_case_study.toml --team ugv --zenoh-listen tcp/0.0.0.0:7448 \
      --zenoh-connect tcp/10.0.0.2:7447 tcp/10.0.0.2:7448 --t0-wall T   (docs/field_drill.md)
  groundstation simulate missions/paper_case_study.toml
  groundstation simulate missions/paper_case_study.toml --attack all --out runs/demo
  groundstation simulate missions/paper_attacks_persistent.toml --attack all
  groundstation analyze runs/demo   (after make demo: lambda_2 over time, events, report.md)
  groundstation study --size 6+6 --missions 200 --seed 1 --out runs/study   (docs/study.md)
  groundstation keys init runs/keys   (then --security runs/keys/<role>, its own bundle, on each
                                       process, or --security runs/keys on a drill: docs/security.md)
"""


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="groundstation", epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Ground station for two-team connectivity control (Chen & Zhu's game).")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    s = _command(
        sub, "simulate", "play the game in one process (no network) and plot it",
        "Play the two-team game of MISSION in one process: each team's best response is the "
        "paper's SDP; prints one row per update, writes results.json and the paper's figures "
        "(PNG) to --out.", "output folder (default: a fresh folder under runs/)")
    _attack_flags(s, "'all': no attack and each kind, one run each, plotted together (Fig. 3)")
    s.add_argument("--updates", type=int, default=None, help="number of update slots (default: mission's)")
    s.add_argument("--no-team-optimal", action="store_true",
                   help="skip the centralized benchmark (faster)")
    s.add_argument("--quiet", action="store_true", help="print nothing but errors")
    _plan_parser(sub)
    _drill_parser(sub)
    from groundstation.analyze.run import add_parser as _analyze_parser

    _analyze_parser(sub)
    from groundstation.study.cli import add_parser as _study_parser

    _study_parser(sub)
    from groundstation.security.cli import add_parser as _keys_parser

    _keys_parser(sub)
    logs.add_flag(p)  # on every subcommand too
    return p


def _command(sub, name: str, help: str, description: str, out_help: str) -> argparse.ArgumentParser:
    """A subcommand taking a MISSION file and an --out folder."""
    s = sub.add_parser(name, help=help, description=description)
    s.add_argument("mission", type=Path, help="mission file (TOML), e.g. missions/paper_case_study.toml")
    s.add_argument("--out", type=Path, default=None, help=out_help)
    return s


def _attack_flags(s: argparse.ArgumentParser, how: str) -> None:
    """--attack, --attack-start, --attack-duration: the same meaning for simulate and drill."""
    s.add_argument("--attack", default="mission", choices=("mission", "none", *KINDS, "all"),
                   help="'mission': the attacks as written (default); 'none': no attack; "
                        f"{'|'.join(KINDS)}: only the mission's attacks of that kind, or a worst-case one "
                        f"at --attack-start; {how}")
    s.add_argument("--attack-start", type=int, default=6,
                   help="first update of an attack the mission does not define (default 6)")
    s.add_argument("--attack-duration", type=int, default=2,
                   help="its duration in updates; 0 = until the end (default 2)")


def _common(s: argparse.ArgumentParser) -> None:
    s.add_argument("--speedup", type=float, default=None,
                   help="mission seconds per wall second, the same in every process")
    s.add_argument("--updates", type=int, default=None, help="update slots to play (default: mission's)")


def _plan_parser(sub) -> None:
    s = _command(
        sub, "plan", "one operator's planner process (one per team)",
        "Play TEAM's slots of the mission clock: read own telemetry over the team's C2 link "
        "(MAVLink 2 for UAVs, Zenoh swarm/<team>/** for UGVs) and the other team's tracks from "
        "the common picture (Zenoh picture/**), solve the best response, upload setpoints, "
        "publish own tracks and plan records.",
        "folder for plan records (plan_<team>.jsonl) and .tlog files")
    s.add_argument("--team", required=True, help="team to command, e.g. uav or ugv")
    _common(s)
    s.add_argument("--t0-wall", type=float, default=None, metavar="T",
                   help="Unix time of mission time 0, shared by every process (default: now)")
    s.add_argument("--t0-from-drill", action="store_true",
                   help="take mission time 0 from the drill that started this planner (its "
                        "clock on Zenoh), after announcing readiness to it (own telemetry "
                        "heard, SDP compiled); what groundstation drill passes its planners")
    s.add_argument("--zenoh-connect", nargs="+", default=[], metavar="E",
                   help="Zenoh endpoints to connect to (peers or a router), e.g. tcp/127.0.0.1:7447")
    s.add_argument("--zenoh-listen", nargs="+", default=[], metavar="E",
                   help="Zenoh endpoints to listen on (default tcp/127.0.0.1:<free port>; across "
                        "machines listen on the LAN, e.g. tcp/0.0.0.0:7448)")
    s.add_argument("--zenoh-mode", choices=("peer", "client"), default="peer",
                   help="peer (default, no router) or client of a zenohd router in --zenoh-connect")
    s.add_argument("--c2", default="auto", choices=("auto", *link_kinds()),
                   help="C2 client: MAVLink teams use pymavlink (signed) or the mavsdk package "
                        "(unsigned); Zenoh teams use zenoh (default: by the team's transport)")
    s.add_argument("--mavlink-gcs", default="udpin://127.0.0.1:14540",
                   help="where UAV k's telemetry arrives: udpin://HOST:BASE listens on BASE + k - 1, "
                        "as the simulator's --gcs sends (default udpin://127.0.0.1:14540)")
    s.add_argument("--signing-key", type=Path, default=None, metavar="FILE",
                   help="MAVLink 2 signing key of the team (64 hex characters)")
    _live_flags(s, "this operator's picture")
    _security_flag(s)
    s.add_argument("--stale-s", type=float, default=3.0,
                   help="wall seconds without telemetry before a vehicle counts as lost (default 3)")


def _security_flag(s: argparse.ArgumentParser, drill: bool = False) -> None:
    """--security DIR (every process) and, on the drill, --insecure."""
    s.add_argument("--security", type=Path, default=None, metavar="DIR",
                   help=("the folder of groundstation keys init DIR: each child is given its own "
                         "role's bundle DIR/<role> only; default: a new folder in the run folder, "
                         "whose CA key is never written" if drill else
                         "this process's credential bundle DIR/<role> of groundstation keys init "
                         "DIR: Zenoh over mutual TLS with the role's certificate and access "
                         "control by role; a bundle holding the CA key or another role's key is "
                         "refused; without it: plain TCP, unauthenticated (a warning is printed)")
                   + " (docs/security.md)")
    if drill:
        s.add_argument("--insecure", action="store_true",
                       help="plain TCP Zenoh, unauthenticated and unencrypted (quick experiments)")


def _live_flags(s: argparse.ArgumentParser, what: str) -> None:
    """--mavlink-out and --foxglove: the same meaning for plan and drill."""
    s.add_argument("--mavlink-out", action="append", default=[], metavar="URL",
                   help="relay the UAV team's MAVLink telemetry (every vehicle, its own system "
                        "id) to another ground station, as MAVProxy's --out: udpout://HOST:PORT "
                        "(QGroundControl and MAVProxy listen on 14550); repeatable. Commands "
                        "coming back are relayed only when signed with the team key "
                        "(docs/live_view.md)")
    s.add_argument("--foxglove", nargs="?", const="127.0.0.1:8765", default=None,
                   metavar="HOST:PORT",
                   help=f"serve a live Foxglove view of {what} (WebSocket, default "
                        "127.0.0.1:8765; port 0: any free port, printed at start)")


def _drill_parser(sub) -> None:
    s = _command(
        sub, "drill", "start simulators and both planners as processes, supervise, record, score",
        "A field-style drill on one machine: the UAV and UGV simulators and one planner per "
        "team, each its own OS process on loopback. Shows a live view, writes results.json "
        "(TRUE and BELIEVED lambda_2 per update), plots, a .tlog per UAV link, drill.mcap of the "
        "Zenoh traffic and every process's log to --out.",
        "output folder (default: fresh under runs/)")
    _common(s)
    s.add_argument("--c2", default="pymavlink", choices=("pymavlink", "mavsdk"),
                   help="UAV planner's MAVLink client (mavsdk cannot sign: the UAVs run unsigned)")
    s.add_argument("--no-signing", action="store_true", help="run the MAVLink team unsigned")
    s.add_argument("--c2-loss", type=float, default=0.0,
                   help="probability that the simulators lose a C2 packet (default 0)")
    s.add_argument("--estimator", action="store_true",
                   help="the vehicles navigate on an EKF2-like estimator that rejects a GNSS fix "
                        "jumping away from their own motion and says so (ESTIMATOR_STATUS, in "
                        "the UAV planner's tracks); the planners' detection does not use it yet")
    s.add_argument("--seed", type=int, default=0,
                   help="seed of the simulators' GNSS, radio and C2-loss noise; each simulator "
                        "draws its own stream from it (default 0)")
    s.add_argument("--spoof-strategy", choices=DRILL_SPOOF_STRATEGIES, default="hold",
                   help="what a GPS spoofer claims: hold (the victim's planned point: it stays "
                        "put, the paper's frozen robot; default) or drag (the truth plus a "
                        "growing offset: the victim is dragged away); team-hold, team-drag: "
                        "the same on every vehicle of the victim's team, one common "
                        "counterfeit; docs/adversary.md")
    s.add_argument("--insider", action="store_true",
                   help="hand the adversaries the insider's bundle instead of the adversary's: "
                        "they also read the plan records, so hold keeps the victim where its "
                        "plans put it (the paper's adversary); docs/security.md")
    _live_flags(s, "the drill (TRUE and BELIEVED)")
    _security_flag(s, drill=True)
    s.add_argument("--no-restart", action="store_true", help="do not restart a crashed planner")
    s.add_argument("--no-team-optimal", action="store_true", help="skip the centralized benchmark")
    s.add_argument("--warmup", type=float, default=None, metavar="S",
                   help="the fewest wall seconds from launch to mission time 0 (default: none; "
                        "mission time 0 is fixed 1.5 s after every process announced itself "
                        "ready: simulators up, planners hearing their vehicles)")
    s.add_argument("--ready-timeout", type=float, default=None, metavar="S",
                   help="wall seconds every process gets to announce itself ready; the drill "
                        "fails naming the one that did not (default 60 plus 0.1 per robot)")
    _attack_flags(s, "each attack is played by an adversary process (sim-vehicles spoofer or "
                     "jammer) on the physics bus; 'all': one drill per kind into sub-folders, "
                     "with comparison.json and Fig. 3")


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code (2 on bad input, with a one-line error)."""
    args = _parser().parse_args(argv)
    try:
        logs.configure(args.log_level)
        if args.command == "simulate":
            from groundstation.simulate import SimulateConfig, run

            return run(SimulateConfig.from_args(args))
        if args.command == "plan":
            from groundstation.planner.config import PlanConfig

            cfg = PlanConfig.from_args(args)  # bad flags before the solver's imports (~1 s)
            from groundstation.planner.main import run as plan_run

            return plan_run(cfg)
        if args.command == "drill":
            from groundstation.drill.config import DrillConfig

            drill_cfg = DrillConfig.from_args(args)
            from groundstation.drill.run import run as drill_run

            return drill_run(drill_cfg)
        if args.command == "analyze":
            from groundstation.analyze.run import main as analyze_main

            return analyze_main(args)
        if args.command == "study":
            from groundstation.study.cli import main as study_main

            return study_main(args)
        if args.command == "keys":
            from groundstation.security.cli import main as keys_main

            return keys_main(args)
    except ValueError as exc:  # MissionError, SigningKeyError, LinkAddressError, bad values
        print(f"groundstation: error: {exc}", file=sys.stderr)
        return 2
    except (OSError, RuntimeError) as exc:  # a port in use, a Zenoh session that cannot open
        print(f"groundstation: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("groundstation: interrupted", file=sys.stderr)
        return 130
    return 2


if __name__ == "__main__":
    sys.exit(main())
