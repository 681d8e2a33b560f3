"""UAV simulator process: one team of SimVehicles, each its own MAVLink 2 system on its own UDP socket.

UAV k (1-based) is MAVLink system k, component 1. With ``--gcs udpout://HOST:PORT`` it
sends to HOST:PORT + (k - 1), like PX4 SITL multi-vehicle (14540, 14541, ...); with
``udpin://HOST:PORT`` it listens on PORT + (k - 1); a comma-separated list gives every
vehicle's address explicitly.
"""

from __future__ import annotations

import argparse
import selectors
import signal
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from groundstation.mission import Mission, MissionError, load_mission
from groundstation.protocol.clock import MissionClock
from groundstation.protocol.mavlink_codec import (
    MavlinkCodec,
    SigningKeyError,
    load_signing_key,
    signing_timestamp,
)
from groundstation.transport.mavlink_link import (
    LinkAddressError,
    UdpAddress,
    UdpLink,
    parse_address,
    team_addresses,
)
from groundstation.transport.zenoh_link import ZenohLinkError, listen_locators, open_session
from sim_vehicles.bus import PhysicsBus
from sim_vehicles.gnss import GnssReceiver
from sim_vehicles.kinematics import KinematicLimits
from sim_vehicles.radio import drop
from sim_vehicles.uav_protocol import UavEndpoint
from sim_vehicles.vehicle import SimVehicle

#: Wall seconds between physics ticks; mission sub-steps are at most MAX_STEP_S long.
TICK_S = 0.02
MAX_STEP_S = 0.1
MAX_SUBSTEPS = 20


class UavSimError(ValueError):
    """Bad command line or mission for the UAV simulator; the message is one line."""


@dataclass(frozen=True)
class UavSimConfig:
    """Everything the UAV simulator needs, validated."""

    mission: Mission
    team: str
    gcs: tuple[UdpAddress, ...]  # one per vehicle
    signing_key: bytes | None
    speedup: float = 1.0
    zenoh_connect: tuple[str, ...] = ()
    zenoh_listen: tuple[str, ...] = ()
    seed: int = 0
    trace: bool = False
    t0_wall: float | None = None  # Unix time of mission time 0; None: now
    c2_loss: float = 0.0  # probability of losing each MAVLink frame, both ways
    zenoh_mode: str = "peer"


def vehicle_addresses(spec: str, count: int) -> tuple[UdpAddress, ...]:
    """Addresses of ``count`` vehicles: one base (port + k - 1) or an explicit list."""
    parts = [p for p in spec.split(",") if p.strip()]
    addrs = [parse_address(p) for p in parts]
    if len(addrs) == 1:
        return team_addresses(addrs[0], count)
    if len(addrs) != count:
        raise LinkAddressError(f"--gcs lists {len(addrs)} addresses for {count} vehicles; "
                               "give one base address or one per vehicle")
    return tuple(addrs)


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="sim-vehicles uav",
        description="Simulate a UAV team as PX4-like MAVLink 2 systems (UAV k = system id k), "
                    "on the physics bus (Zenoh sim/**).")
    p.add_argument("mission", help="mission TOML file")
    p.add_argument("--team", help="team to simulate (default: the mission's mavlink team)")
    p.add_argument("--gcs", default="udpout://127.0.0.1:14540",
                   help="udpout://HOST:PORT (send to a listening GCS; UAV k uses PORT+k-1), "
                        "udpin://HOST:PORT (listen on PORT+k-1), or a comma-separated list "
                        "with one address per UAV (default %(default)s)")
    sign = p.add_mutually_exclusive_group(required=True)
    sign.add_argument("--signing-key", metavar="FILE",
                      help="MAVLink 2 signing key file (64 hex characters): sign telemetry, "
                           "reject unsigned or badly signed commands and setpoints")
    sign.add_argument("--no-signing", action="store_true",
                      help="accept unsigned MAVLink (stock MAVSDK cannot sign)")
    p.add_argument("--speedup", type=float, default=1.0,
                   help="mission seconds per wall second (default %(default)s)")
    p.add_argument("--zenoh-connect", nargs="+", default=[], metavar="E",
                   help="Zenoh endpoints to connect to, e.g. tcp/127.0.0.1:7447")
    p.add_argument("--zenoh-listen", nargs="+", default=[], metavar="E",
                   help="Zenoh endpoints to listen on (default tcp/127.0.0.1:0)")
    p.add_argument("--zenoh-mode", choices=("peer", "client"), default="peer",
                   help="peer (default, no router) or client of a zenohd router in --zenoh-connect")
    p.add_argument("--seed", type=int, default=0, help="seed of the GNSS noise and the C2 loss (default 0)")
    p.add_argument("--t0-wall", type=float, default=None, metavar="T",
                   help="Unix time (seconds) of mission time 0, shared by every drill process "
                        "(NTP-synchronised hosts); may be in the future; default: now")
    p.add_argument("--c2-loss", type=float, default=0.0, metavar="P",
                   help="probability of losing each MAVLink frame, both ways (default 0)")
    p.add_argument("--trace", action="store_true",
                   help="print every accepted message but setpoints and heartbeats to stderr")
    return p


def config_from_args(args: argparse.Namespace) -> UavSimConfig:
    """Validate parsed arguments into a config; raises UavSimError, MissionError, ..."""
    mission = load_mission(args.mission)
    if args.team is None:
        teams = [t for t in mission.teams if t.transport == "mavlink"]
        if not teams:
            raise UavSimError(f"{args.mission}: no team with transport = \"mavlink\"")
        team = teams[0]
    else:
        team = mission.team(args.team)
        if team.transport != "mavlink":
            raise UavSimError(f"{args.mission}: team {team.name!r} uses {team.transport}, "
                              "not mavlink")
    if not 0 < args.speedup <= 1000:
        raise UavSimError(f"--speedup must be in (0, 1000], got {args.speedup}")
    if args.t0_wall is not None and not -float("inf") < args.t0_wall < float("inf"):
        raise UavSimError(f"--t0-wall {args.t0_wall} is not a finite Unix time")
    if not 0.0 <= args.c2_loss <= 1.0:
        raise UavSimError(f"--c2-loss must be in [0, 1], got {args.c2_loss}")
    if len(team.positions_enu_m) > 255:
        raise UavSimError(f"team {team.name!r} has more than 255 vehicles (MAVLink system ids)")
    key = None if args.no_signing else load_signing_key(args.signing_key)
    return UavSimConfig(mission, team.name, vehicle_addresses(args.gcs, len(team.positions_enu_m)),
                        key, args.speedup, tuple(args.zenoh_connect), tuple(args.zenoh_listen),
                        args.seed, args.trace, args.t0_wall, args.c2_loss, args.zenoh_mode)


def build_vehicles(config: UavSimConfig) -> dict[str, SimVehicle]:
    team = config.mission.team(config.team)
    limits = KinematicLimits(team.max_speed_m_s, team.max_accel_m_s2)
    receiver = GnssReceiver(noise_m=team.gnss_noise_m)
    return {vid: SimVehicle(vid, team.name, pos, limits, receiver,
                            setpoint_timeout_s=1.0 * config.speedup,
                            takeoff_alt_m=sum(team.altitude_m) / 2)
            for vid, pos in zip(team.vehicle_ids, team.positions_enu_m, strict=True)}


class _Stop:
    def __init__(self) -> None:
        self.requested = False

    def __call__(self, signum: int, frame: object) -> None:
        self.requested = True


def run(config: UavSimConfig, *, stop: _Stop | None = None, max_wall_s: float | None = None) -> int:
    """Run until SIGINT/SIGTERM (or ``max_wall_s``); returns the exit status (0)."""
    stop = stop or _Stop()
    old = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    vehicles = build_vehicles(config)
    ids = list(vehicles)
    clock = MissionClock(config.speedup, config.t0_wall)
    rng = np.random.default_rng(config.seed)
    links: list[UdpLink] = []
    session = bus = None
    sel = selectors.DefaultSelector()
    endpoints: list[tuple[UdpLink, UavEndpoint]] = []
    c2 = _C2Loss(0.0, rng)
    try:
        unix_offset = time.time() - time.monotonic()
        for k, (vid, addr) in enumerate(zip(ids, config.gcs, strict=True), start=1):
            link = UdpLink(addr)
            links.append(link)
            codec = MavlinkCodec(k, 1, key=config.signing_key, link_id=k & 0xFF,
                                 timestamp=signing_timestamp(time.time()))
            ep = UavEndpoint(vehicles[vid], k, codec, config.mission.origin,
                             config.mission.vehicle_ids, config.speedup, phase=(k - 1) / len(ids),
                             unix_offset_s=unix_offset, trace=_trace if config.trace else None)
            endpoints.append((link, ep))
            sel.register(link, selectors.EVENT_READ, (link, ep))
        session = open_session(config.zenoh_listen or None, config.zenoh_connect or None,
                               config.zenoh_mode)
        bus = PhysicsBus(session, vehicles, config.mission.links, clock)
        where = ", ".join(f"{v}={a}" for v, a in zip(ids, config.gcs, strict=True))
        print(f"zenoh listening on {' '.join(listen_locators(session))}", flush=True)
        print(f"sim-vehicles uav: team {config.team}: {where}; signing "
              f"{'on' if config.signing_key else 'OFF'}; speedup {config.speedup}", flush=True)
        c2 = _C2Loss(config.c2_loss, np.random.default_rng([config.seed, 2]))
        _loop(stop, clock, rng, vehicles, bus, endpoints, sel, c2, max_wall_s)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        for link in links:
            link.close()
        sel.close()
        if bus is not None:
            bus.close()
        if session is not None:
            session.close()
    _report(endpoints, c2)
    return 0


class _C2Loss:
    """Loses each C2 frame with probability ``p`` (counted), like a lossy radio link."""

    def __init__(self, p: float, rng: np.random.Generator) -> None:
        self.p, self.rng = p, rng
        self.lost_in = self.lost_out = 0

    def keep_in(self) -> bool:
        if self.p > 0 and drop(self.rng, self.p):
            self.lost_in += 1
            return False
        return True

    def keep_out(self, frames: list[bytes]) -> list[bytes]:
        if self.p <= 0:
            return frames
        kept = [f for f in frames if not drop(self.rng, self.p)]
        self.lost_out += len(frames) - len(kept)
        return kept


def _loop(stop, clock, rng, vehicles, bus, endpoints, sel, c2, max_wall_s) -> None:
    start = time.monotonic()
    t_prev = clock.now_s()
    next_tick = start
    while not stop.requested:
        now = time.monotonic()
        if max_wall_s is not None and now - start >= max_wall_s:
            return
        for key, _ in sel.select(timeout=max(0.0, next_tick - now)):
            link, ep = key.data
            t = clock.now_s()
            for datagram in link.receive():
                if c2.keep_in():
                    for frame in c2.keep_out(ep.handle(datagram, time.monotonic(), t)):
                        link.send(frame)
        now = time.monotonic()
        if now < next_tick:
            continue
        next_tick = max(next_tick + TICK_S, now - TICK_S)
        t = clock.now_s()
        dt = t - t_prev
        n = min(MAX_SUBSTEPS, max(1, int(np.ceil(dt / MAX_STEP_S))))
        for i in range(1, n + 1):
            ti = t_prev + dt * i / n
            for vid, v in vehicles.items():
                v.tick(ti, dt / n, rng, bus.counterfeit_for(vid, ti))
        t_prev = t
        bus.publish(t)
        for link, ep in endpoints:
            vid = ep.vehicle.vehicle_id
            frames = ep.telemetry(now, t, lambda vid=vid, t=t: bus.neighbours(vid, t))
            for datagram in _batch(c2.keep_out(frames)):
                link.send(datagram)


def _trace(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def _batch(frames: Sequence[bytes], limit: int = 1400) -> list[bytes]:
    """Pack frames into datagrams of at most ``limit`` bytes (one frame never split)."""
    out: list[bytes] = []
    cur = b""
    for f in frames:
        if cur and len(cur) + len(f) > limit:
            out.append(cur)
            cur = b""
        cur += f
    if cur:
        out.append(cur)
    return out


def _report(endpoints, c2: _C2Loss) -> None:
    if c2.p > 0:
        print(f"sim-vehicles uav: c2 loss {c2.p}: lost {c2.lost_in} datagrams in, "
              f"{c2.lost_out} frames out", flush=True)
    for link, ep in endpoints:
        c, e = ep.codec.counters, ep.counters
        print(f"sim-vehicles uav: {ep.vehicle.vehicle_id} accepted={c.accepted} "
              f"rejected_unsigned={c.rejected_unsigned} rejected_bad_signature="
              f"{c.rejected_bad_signature} malformed={c.malformed} unknown={c.unknown} "
              f"commands={e.commands} unsupported={e.unsupported} setpoints={e.setpoints} "
              f"bad_setpoints={e.bad_setpoints} failsafes={ep.vehicle.failsafes} "
              f"send_errors={link.send_errors} unsupported_ids="
              f"{dict(sorted(e.unsupported_ids.items()))}", flush=True)


def main(argv: Sequence[str] | None = None) -> int:
    """``sim-vehicles uav ...``: parse, validate, run. Exit 2 on bad arguments or mission."""
    args = parser().parse_args(argv)
    try:
        config = config_from_args(args)
    except (MissionError, SigningKeyError, LinkAddressError, UavSimError) as exc:
        print(f"sim-vehicles uav: error: {exc}", file=sys.stderr)
        return 2
    try:
        return run(config)
    except (OSError, ZenohLinkError) as exc:  # e.g. a port already taken
        print(f"sim-vehicles uav: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
