"""A planner's settings (`groundstation plan`'s flags over the mission file), validated once."""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

from groundstation.protocol.clock import check_speedup
from groundstation.protocol.flags import check
from groundstation.transport.c2 import link_kinds
from groundstation.transport.mavlink_link import LinkAddressError, parse_address
from groundstation.transport.zenoh_link import MODES as ZENOH_MODES

#: Where ``--foxglove`` serves when given without HOST:PORT (Foxglove's default port).
FOXGLOVE_DEFAULT = ("127.0.0.1", 8765)


def parse_host_port(text: str, flag: str = "--foxglove") -> tuple[str, int]:
    """``HOST:PORT`` (or ``:PORT``, host 127.0.0.1) -> ``(host, port)``; ValueError names
    ``flag`` and what is wrong (port 0: any free port)."""
    host, colon, port_s = text.strip().rpartition(":")
    if not colon:
        host, port_s = text.strip(), str(FOXGLOVE_DEFAULT[1])
    try:
        port = int(port_s)
    except ValueError:
        raise ValueError(f"{flag} must be HOST:PORT, got {text!r}") from None
    if not 0 <= port <= 65535:
        raise ValueError(f"{flag}: port must be in 0..65535, got {port}")
    return host.strip("[]") or "127.0.0.1", port


def check_mavlink_out(outs: tuple[str, ...] | list[str]) -> tuple[str, ...]:
    """Each ``--mavlink-out`` a ``udpout://HOST:PORT`` (as MAVProxy's ``--out``), no
    duplicates; ValueError (a PlanConfigError) naming the flag otherwise."""
    seen: list[str] = []
    for text in outs:
        try:
            a = parse_address(text)
        except LinkAddressError as exc:
            raise PlanConfigError(f"--mavlink-out: {exc}") from None
        if a.mode != "udpout":
            raise PlanConfigError(f"--mavlink-out must be udpout://HOST:PORT (a ground station "
                                  f"listening there, as QGroundControl on 14550), got {text}")
        if str(a) in seen:
            raise PlanConfigError(f"--mavlink-out {a} given twice")
        seen.append(str(a))
    return tuple(seen)


class PlanConfigError(ValueError):
    """A planner setting is invalid; the message names the flag and the reason."""


@dataclass(frozen=True, kw_only=True)
class PlanConfig:
    """One planner's settings (flags override the mission file), validated once.

    ``c2`` is ``auto`` (by the team's transport) or a kind of
    :func:`~groundstation.transport.c2.link_kinds`; ``stale_s`` wall seconds without
    telemetry (or picture) before a vehicle (or the other team's picture) counts as lost;
    ``t0_from_drill``: mission time 0 comes from the drill's clock, after the planner
    announced itself ready to the drill (instead of ``t0_wall``).
    """

    mission_path: Path
    team: str
    out_dir: Path | None = None
    speedup: float = 1.0
    t0_wall: float | None = None
    t0_from_drill: bool = False
    updates: int | None = None
    zenoh_connect: tuple[str, ...] = ()
    zenoh_listen: tuple[str, ...] = ()
    zenoh_mode: str = "peer"
    c2: str = "auto"
    mavlink_gcs: str = "udpin://127.0.0.1:14540"
    signing_key: Path | None = None
    stale_s: float = 3.0
    mavlink_out: tuple[str, ...] = ()  # udpout://HOST:PORT ground stations to relay to
    foxglove: tuple[str, int] | str | None = None  # live Foxglove view: (host, port) or text
    security_dir: Path | None = None  # groundstation keys init DIR; None: plain TCP (warned)

    def __post_init__(self) -> None:
        try:
            object.__setattr__(self, "speedup", check_speedup(self.speedup))
        except ValueError as exc:
            raise PlanConfigError(str(exc)) from None
        try:
            check("--t0-wall", self.t0_wall, optional=True)
            check("--updates", self.updates, optional=True)
            check("--stale-s", self.stale_s)
        except ValueError as exc:
            raise PlanConfigError(str(exc)) from None
        if self.t0_from_drill and self.t0_wall is not None:
            raise PlanConfigError("--t0-wall and --t0-from-drill exclude each other")
        if self.c2 != "auto" and self.c2 not in link_kinds():
            raise PlanConfigError(f"--c2 must be auto or one of {', '.join(link_kinds())}, "
                                  f"got {self.c2!r}")
        if self.zenoh_mode not in ZENOH_MODES:
            raise PlanConfigError(f"--zenoh-mode must be one of {', '.join(ZENOH_MODES)}, "
                                  f"got {self.zenoh_mode!r}")
        if not self.team:
            raise PlanConfigError("--team must not be empty")
        object.__setattr__(self, "mavlink_out", check_mavlink_out(self.mavlink_out))
        if isinstance(self.foxglove, str):
            try:
                object.__setattr__(self, "foxglove", parse_host_port(self.foxglove))
            except ValueError as exc:
                raise PlanConfigError(str(exc)) from None
        object.__setattr__(self, "zenoh_connect", tuple(self.zenoh_connect))
        object.__setattr__(self, "zenoh_listen", tuple(self.zenoh_listen))

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> PlanConfig:
        """The settings of ``groundstation plan``'s parsed flags."""
        return cls(mission_path=args.mission, team=args.team, out_dir=args.out,
                   speedup=1.0 if args.speedup is None else args.speedup, t0_wall=args.t0_wall,
                   updates=args.updates, zenoh_connect=tuple(args.zenoh_connect),
                   zenoh_listen=tuple(args.zenoh_listen), zenoh_mode=args.zenoh_mode,
                   c2=args.c2, mavlink_gcs=args.mavlink_gcs, signing_key=args.signing_key,
                   stale_s=args.stale_s, mavlink_out=tuple(args.mavlink_out),
                   foxglove=args.foxglove, security_dir=args.security,
                   t0_from_drill=args.t0_from_drill)
