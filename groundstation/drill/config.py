"""What a drill runs (`groundstation drill`'s flags), validated once."""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

from groundstation.attack_kinds import DRILL_SPOOF_STRATEGIES
from groundstation.planner.config import check_mavlink_out, parse_host_port
from groundstation.protocol.clock import check_speedup
from groundstation.protocol.flags import check
from groundstation.protocol.logs import DEFAULT as DEFAULT_LOG_LEVEL
from groundstation.protocol.logs import check_level
from groundstation.simulate import ATTACK_CHOICES

C2_CLIENTS = ("pymavlink", "mavsdk")


class DrillConfigError(ValueError):
    """A drill option is invalid; the message names the flag and the reason."""


@dataclass(frozen=True, kw_only=True)
class DrillConfig:
    """What a drill runs, validated once (:class:`DrillConfigError` names the flag)."""

    mission_path: Path
    out_dir: Path | None = None
    speedup: float = 5.0
    updates: int | None = None
    warmup_s: float | None = None  # the fewest wall seconds from launch to mission time 0
    ready_timeout_s: float | None = None  # None: 60 s plus an allowance per robot
    c2: str = "pymavlink"  # or "mavsdk" (unsigned: MAVSDK cannot sign)
    signing: bool = True
    c2_loss: float = 0.0
    estimator: bool = False  # --estimator: the vehicles navigate on an EKF2-like estimator
    restart_planners: bool = True
    team_optimal: bool = True
    live: bool | None = None  # None: when stdout is a terminal
    attack: str = "mission"  # as simulate's --attack: mission | none | gps | jam | dos | all
    attack_start: int = 6
    attack_duration: int = 2  # 0: until the end
    seed: int = 0  # of the simulators' noise (GNSS, radio, C2 loss): one stream per simulator
    spoof_strategy: str = "hold"  # drag, team-hold, team-drag: what a GPS spoofer claims
    insider: bool = False  # --insider: the adversaries get the insider's bundle (read plans)
    mavlink_out: tuple[str, ...] = ()  # passed to the MAVLink team's planner
    foxglove: tuple[str, int] | str | None = None  # the drill's live Foxglove view
    security_dir: Path | None = None  # --security DIR; None: keys init into <run>/security
    insecure: bool = False  # --insecure: plain TCP Zenoh (warned)
    log_level: str = DEFAULT_LOG_LEVEL  # --log-level: the drill's and every child's

    def __post_init__(self) -> None:
        if self.attack not in ATTACK_CHOICES:
            raise DrillConfigError(f"--attack must be one of {', '.join(ATTACK_CHOICES)}, "
                                   f"got {self.attack!r}")
        try:
            for flag, value, optional in (
                    ("--attack-start", self.attack_start, False),
                    ("--attack-duration", self.attack_duration, False),
                    ("--updates", self.updates, True), ("--warmup", self.warmup_s, True),
                    ("--ready-timeout", self.ready_timeout_s, True),
                    ("--seed", self.seed, False), ("--c2-loss", self.c2_loss, False)):
                check(flag, value, optional=optional)
            object.__setattr__(self, "speedup", check_speedup(self.speedup))
        except ValueError as exc:
            raise DrillConfigError(str(exc)) from None
        object.__setattr__(self, "log_level", check_level(self.log_level))
        if self.spoof_strategy not in DRILL_SPOOF_STRATEGIES:
            raise DrillConfigError(f"--spoof-strategy must be one of "
                                   f"{', '.join(DRILL_SPOOF_STRATEGIES)}, got "
                                   f"{self.spoof_strategy!r}")
        if self.c2 not in C2_CLIENTS:
            raise DrillConfigError(f"--c2 must be one of {', '.join(C2_CLIENTS)}, got {self.c2!r}")
        if self.mavlink_out and self.c2 != "pymavlink":
            raise DrillConfigError("--mavlink-out needs --c2 pymavlink (the relay is ours; MAVSDK "
                                   "owns its sockets)")
        try:
            object.__setattr__(self, "mavlink_out", check_mavlink_out(self.mavlink_out))
            if isinstance(self.foxglove, str):
                object.__setattr__(self, "foxglove", parse_host_port(self.foxglove))
        except ValueError as exc:
            raise DrillConfigError(str(exc)) from None

        if self.insecure and self.security_dir is not None:
            raise DrillConfigError("--security and --insecure exclude each other")
        if self.insecure and self.insider:
            raise DrillConfigError("--insider needs security (an insecure drill has no roles: "
                                   "every process reads everything)")
        if self.security_dir is not None:
            from groundstation.security import SecurityError, check_keys_dir

            try:
                check_keys_dir(self.security_dir)
            except SecurityError as exc:
                raise DrillConfigError(f"--security: {exc}") from None

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> DrillConfig:
        """The config of ``groundstation drill``'s parsed flags."""
        return cls(mission_path=args.mission, out_dir=args.out,
                   speedup=5.0 if args.speedup is None else args.speedup, updates=args.updates,
                   warmup_s=args.warmup, ready_timeout_s=args.ready_timeout, c2=args.c2,
                   signing=not args.no_signing and args.c2 == "pymavlink",  # MAVSDK cannot sign
                   c2_loss=args.c2_loss, estimator=args.estimator,
                   restart_planners=not args.no_restart,
                   team_optimal=not args.no_team_optimal, attack=args.attack,
                   attack_start=args.attack_start, attack_duration=args.attack_duration,
                   seed=args.seed, spoof_strategy=args.spoof_strategy, insider=args.insider,
                   mavlink_out=tuple(args.mavlink_out), foxglove=args.foxglove,
                   security_dir=args.security, insecure=args.insecure,
                   log_level=getattr(args, "log_level", DEFAULT_LOG_LEVEL))
