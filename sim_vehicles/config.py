"""What every simulator process is given: its flags and SimConfig, validated once."""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, NoReturn, Self

from groundstation.mission import Mission, load_mission
from groundstation.protocol import logs
from groundstation.protocol.clock import check_speedup
from groundstation.protocol.flags import check
from groundstation.security import SecurityError, check_bundle
from groundstation.transport.zenoh_link import MODES
from sim_vehicles.vehicle import SETPOINT_TIMEOUT_S


class SimConfigError(ValueError):
    """A bad flag or mission for a simulator process; the message is one line naming the flag."""


def pick_team(mission: Mission, team: str | None, transport: str) -> str:
    """``team``, or the mission's first team on ``transport``; SimConfigError otherwise.

    An unknown team name raises the mission's own MissionError (file and reason).
    """
    if team is None:
        for t in mission.teams:
            if t.transport == transport:
                return t.name
        raise SimConfigError(f"{mission.source}: no team with transport = {transport!r}")
    t = mission.team(team)
    if t.transport != transport:
        raise SimConfigError(f"{mission.source}: --team {t.name}: the team uses {t.transport}, "
                             f"not {transport}")
    return t.name


def check_finite(name: str, value: float | None, *, optional: bool = False) -> None:
    """SimConfigError naming ``name`` unless ``value`` keeps the flag's rule
    (:mod:`groundstation.protocol.flags`)."""
    try:
        check(name, value, optional=optional)
    except ValueError as exc:
        raise SimConfigError(str(exc)) from None


@dataclass(frozen=True, kw_only=True)
class SimConfig:
    """What every simulator process is given, validated once (built by keyword).

    ``setpoint_timeout_s``: offboard-loss timeout (PX4 COM_OF_LOSS_T), MISSION seconds.
    ``duration_s``: stop at this mission time (None: run until SIGINT/SIGTERM).
    ``t0_from_drill``: mission time 0 comes from the drill's clock (``drill/clock``), and
    the process announces itself ready on ``drill/ready/<role>/<ready_name>``.
    ``report``: the JSON file of the process's counters (:meth:`SimProcess.write_report`).
    """

    #: The team transport this kind of process hosts ("mavlink", "zenoh"; "": no vehicles).
    TRANSPORT: ClassVar[str] = "zenoh"
    #: The security role of each kind (its certificate with ``--security``).
    ROLES: ClassVar[dict[str, str]] = {"mavlink": "uav-sim", "zenoh": "ugv-sim", "": "adversary"}

    mission: Mission
    team: str
    speedup: float = 1.0
    t0_wall: float | None = None
    zenoh_connect: tuple[str, ...] = ()
    zenoh_listen: tuple[str, ...] = ()
    zenoh_mode: str = "peer"
    seed: int = 0
    c2_loss: float = 0.0
    estimator: bool = False  # navigate on an EKF2-like estimator instead of the raw fix
    setpoint_timeout_s: float = SETPOINT_TIMEOUT_S
    duration_s: float | None = None
    security_dir: Path | None = None  # groundstation keys init DIR; None: plain TCP (warned)
    t0_from_drill: bool = False
    report: Path | None = None  # --report FILE; None: no counters file

    #: An adversary that is handed the insider's bundle (``--insider``): it reads the plans.
    insider: bool = False
    role = property(lambda self: "insider" if self.insider and not self.TRANSPORT
                    else self.ROLES[self.TRANSPORT])  # uav-sim, ugv-sim, adversary, insider

    @property
    def ready_name(self) -> str:
        """The last segment of the ready key: the team (an adversary: its source name)."""
        return self.team

    def __post_init__(self) -> None:
        if not isinstance(self.mission, Mission):
            raise SimConfigError(f"mission must be a loaded Mission, got {type(self.mission).__name__}")
        if self.TRANSPORT:
            pick_team(self.mission, self.team, self.TRANSPORT)
        try:
            check_speedup(self.speedup)
        except ValueError as exc:
            raise SimConfigError(str(exc)) from None
        if self.zenoh_mode not in MODES:
            raise SimConfigError(f"--zenoh-mode must be one of {MODES}, got {self.zenoh_mode!r}")
        for flag, value in (("--t0-wall", self.t0_wall), ("--seed", self.seed),
                            ("--c2-loss", self.c2_loss),
                            ("--setpoint-timeout", self.setpoint_timeout_s),
                            ("--duration", self.duration_s)):
            check_finite(flag, value, optional=flag in ("--t0-wall", "--duration"))
        if self.t0_from_drill and self.t0_wall is not None:
            raise SimConfigError("--t0-wall and --t0-from-drill exclude each other")
        if self.report is not None and not Path(self.report).parent.is_dir():
            raise SimConfigError(f"--report {self.report}: no folder {Path(self.report).parent}")
        if self.security_dir is not None:
            try:
                check_bundle(self.security_dir, self.role)
            except SecurityError as exc:
                raise SimConfigError(f"--security: {exc}") from None

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> Self:
        """The config of parsed flags (see :func:`add_common_flags`); loads the mission."""
        shared = {"security_dir": args.security, "report": getattr(args, "report", None),
                  "insider": getattr(args, "insider", False)}
        return cls(**shared | cls.kwargs_from_args(args))

    @classmethod
    def kwargs_from_args(cls, args: argparse.Namespace) -> dict[str, Any]:
        """Keyword arguments of the shared flags; subclasses add their own."""
        mission = load_mission(args.mission)
        return dict(mission=mission, team=pick_team(mission, args.team, cls.TRANSPORT),
                    speedup=args.speedup, t0_wall=args.t0_wall, t0_from_drill=args.t0_from_drill,
                    zenoh_connect=tuple(args.zenoh_connect), zenoh_listen=tuple(args.zenoh_listen),
                    zenoh_mode=args.zenoh_mode, seed=args.seed, c2_loss=args.c2_loss,
                    setpoint_timeout_s=args.setpoint_timeout, duration_s=args.duration,
                    estimator=getattr(args, "estimator", False))


class SimArgumentParser(argparse.ArgumentParser):
    """argparse with one-line errors (``PROG: error: ...``, exit 2), no usage dump."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


def add_common_flags(p: argparse.ArgumentParser, *, team_help: str = "",
                     c2_loss_help: str = "", vehicles: bool = True) -> None:
    """The flags every simulator process shares (the drill passes them to all);
    ``vehicles=False`` (an adversary): without --team, --c2-loss, --setpoint-timeout."""
    p.add_argument("mission", help="mission TOML file")
    if vehicles:
        p.add_argument("--team", help=team_help)
    p.add_argument("--speedup", type=float, default=1.0,
                   help="mission seconds per wall second, the same in every drill process "
                        "(default %(default)s)")
    p.add_argument("--t0-wall", type=float, default=None, metavar="T",
                   help="Unix time (seconds) of mission time 0, shared by every drill process "
                        "(NTP-synchronised hosts); may be in the future; default: now")
    p.add_argument("--t0-from-drill", action="store_true",
                   help="take mission time 0 from the drill that started this process (its "
                        "clock on Zenoh), after announcing readiness to it; what "
                        "groundstation drill passes its children")
    p.add_argument("--zenoh-connect", action="extend", nargs="+", default=[], metavar="ENDPOINT",
                   help="Zenoh endpoints to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)")
    p.add_argument("--zenoh-listen", action="extend", nargs="+", default=[], metavar="ENDPOINT",
                   help="Zenoh endpoints to listen on (repeatable; default tcp/127.0.0.1:0, "
                        "a free port, printed at start-up)")
    p.add_argument("--zenoh-mode", choices=MODES, default="peer",
                   help="peer (default, no router) or client of a zenohd router in --zenoh-connect")
    p.add_argument("--security", type=Path, default=None, metavar="BUNDLE",
                   help="this process's credential bundle DIR/<role> of groundstation keys init "
                        "DIR (uav-sim, ugv-sim or adversary): Zenoh over mutual TLS with the "
                        "role's certificate and access control by role; a bundle holding the CA "
                        "key or another role's key is refused; without it: plain TCP, "
                        "unauthenticated (a warning is printed)")
    p.add_argument("--seed", type=int, default=0,
                   help="seed of the GNSS noise, the link quality noise and the C2 loss "
                        "(default 0)")
    logs.add_flag(p)  # read by sim_vehicles.cli, which sets logging up before parsing
    if vehicles:
        p.add_argument("--c2-loss", type=float, default=0.0, metavar="P", help=c2_loss_help)
        p.add_argument("--estimator", action="store_true",
                       help="each vehicle navigates on an estimator as PX4's EKF2 does: dead "
                            "reckoning with GNSS fused through a 5-sigma innovation gate, reset "
                            "to GNSS after 7 s of rejection; reported in ESTIMATOR_STATUS "
                            "(UAV) (default: on the raw fix)")
        p.add_argument("--setpoint-timeout", type=float, default=SETPOINT_TIMEOUT_S,
                       metavar="S", help="offboard-loss timeout: MISSION seconds without "
                       "setpoints before HOLD (PX4 COM_OF_LOSS_T; default %(default)s)")
    if not vehicles:
        p.add_argument("--insider", action="store_true",
                       help="present the insider's certificate (--security DIR/insider): an "
                            "adversary who also reads the plan records picture/*/plan, as the "
                            "paper's does (default: the adversary's, who reads sim/** only)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="stop at this mission time (default: run until SIGINT/SIGTERM)")
    p.add_argument("--report", type=Path, default=None, metavar="FILE",
                   help='keep FILE up to date with the process\'s counters, {"security": '
                        '{counter: N}}: rewritten atomically at most once a second and at '
                        "exit (default: none)")
