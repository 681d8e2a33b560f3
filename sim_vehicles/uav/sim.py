"""UAV simulator process: one team of SimVehicles, each its own MAVLink 2 system on its own UDP socket.

UAV k (1-based) is MAVLink system k, component 1. With ``--gcs udpout://HOST:PORT`` it
sends to HOST:PORT + (k - 1), like PX4 SITL multi-vehicle (14540, 14541, ...); with
``udpin://HOST:PORT`` it listens on PORT + (k - 1); a comma-separated list gives every
vehicle's address explicitly.

Commands are taken from ground stations only (:mod:`sim_vehicles.uav.sources`,
``--gcs-sysid``). With ``--signing-state FILE`` each vehicle's newest accepted signing
timestamp is kept in FILE (as PX4 keeps it across reboots) and read at start, so that a
restarted simulator refuses frames recorded before. ``--report FILE`` holds the team's
refusal counters (:meth:`UavSim.security_counts`).
"""

from __future__ import annotations

import argparse
import logging
import selectors
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from groundstation.protocol.mavlink_codec import MavlinkCodec, load_signing_key, signing_timestamp
from groundstation.transport.mavlink_link import (
    LinkAddressError,
    UdpAddress,
    UdpLink,
    parse_address,
    team_addresses,
)
from sim_vehicles.config import SimArgumentParser, SimConfig, SimConfigError, add_common_flags
from sim_vehicles.process import C2Loss, SimProcess, main_for
from sim_vehicles.report import JsonFile, read_json
from sim_vehicles.uav.protocol import UavEndpoint
from sim_vehicles.uav.sources import CommandSources, parse_sysids

PROG = "sim-vehicles uav"
log = logging.getLogger(__name__)
#: Wall seconds between physics ticks (telemetry streams run on wall-clock rates).
TICK_S = 0.02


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


def load_signing_state(path: Path) -> dict[str, int]:
    """``{vehicle: last accepted signing timestamp}`` of a ``--signing-state`` file ({} when
    there is none yet); SimConfigError for a file that is not such a document."""
    try:
        doc = read_json(path)
    except ValueError as exc:
        raise SimConfigError(f"--signing-state {exc}") from None
    if doc is None:
        return {}
    stamps = doc.get("signing_timestamps") if isinstance(doc, dict) else None
    if not isinstance(stamps, dict) or not all(
            isinstance(k, str) and type(v) is int and v >= 0 for k, v in stamps.items()):
        raise SimConfigError(f"--signing-state {path}: expected "
                             '{"signing_timestamps": {vehicle: integer >= 0}}')
    return dict(stamps)


@dataclass(frozen=True, kw_only=True)
class UavSimConfig(SimConfig):
    """The UAV simulator's settings: the shared ones plus one GCS address per UAV and signing."""

    TRANSPORT = "mavlink"

    gcs: tuple[UdpAddress, ...]  # one per vehicle
    signing_key: bytes | None
    trace: bool = False
    gcs_sysids: frozenset[int] | None = None  # --gcs-sysid; None: any id but the vehicles'
    signing_state: Path | None = None  # --signing-state FILE
    signing_stamps: Mapping[str, int] = field(default_factory=dict)  # read from it at start

    def __post_init__(self) -> None:
        super().__post_init__()
        n = len(self.mission.team(self.team).positions_enu_m)
        if n > 255:
            raise SimConfigError(f"--team {self.team}: {n} vehicles, more than 255 "
                                 "(MAVLink system ids)")
        if len(self.gcs) != n:
            raise SimConfigError(f"--gcs: {len(self.gcs)} addresses for {n} vehicles")
        if self.signing_key is not None and len(self.signing_key) != 32:
            raise SimConfigError("--signing-key: the key must be 32 bytes")
        if self.gcs_sysids is not None and set(self.gcs_sysids) & set(range(1, n + 1)):
            raise SimConfigError(f"--gcs-sysid: ids 1..{n} are the team's vehicles")
        if self.signing_state is not None and not Path(self.signing_state).parent.is_dir():
            raise SimConfigError(f"--signing-state {self.signing_state}: no folder "
                                 f"{Path(self.signing_state).parent}")

    @classmethod
    def kwargs_from_args(cls, args: argparse.Namespace) -> dict[str, Any]:
        kw = super().kwargs_from_args(args)
        n = len(kw["mission"].team(kw["team"]).positions_enu_m)
        key = None if args.no_signing else load_signing_key(args.signing_key)
        sysids = None if args.gcs_sysid is None else parse_sysids(args.gcs_sysid)
        state = args.signing_state
        return kw | dict(gcs=vehicle_addresses(args.gcs, n), signing_key=key, trace=args.trace,
                         gcs_sysids=sysids, signing_state=state,
                         signing_stamps=load_signing_state(state) if state else {})


def parser() -> argparse.ArgumentParser:
    p = SimArgumentParser(
        prog=PROG,
        description="Simulate a UAV team as PX4-like MAVLink 2 systems (UAV k = system id k), "
                    "on the physics bus (Zenoh sim/**). Stops on SIGINT/SIGTERM. "
                    "See docs/sim_uav.md.")
    add_common_flags(p, team_help="team to simulate (default: the mission's mavlink team)",
                     c2_loss_help="probability of losing each MAVLink frame, both ways (default 0)")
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
    p.add_argument("--gcs-sysid", metavar="IDS", default=None,
                   help="comma-separated MAVLink system ids allowed to command the vehicles, "
                        "e.g. 255,245 (default: any id but the team's vehicles 1..n and 0)")
    p.add_argument("--signing-state", type=Path, default=None, metavar="FILE",
                   help="keep each vehicle's newest accepted signing timestamp in FILE (read "
                        "at start, rewritten at most once a second and at exit), so that a "
                        "restarted simulator refuses replays (default: none)")
    p.add_argument("--trace", action="store_true",
                   help="log every accepted message but setpoints and heartbeats (info)")
    return p


class UavSim(SimProcess):
    """The UAV team: one UDP link, MAVLink endpoint and C2 loss per vehicle."""

    PROG = PROG
    GROUND = False

    def __init__(self, config: UavSimConfig) -> None:
        super().__init__(config)
        self.config: UavSimConfig = config
        self.links: list[UdpLink] = []
        self.endpoints: list[tuple[UdpLink, UavEndpoint, C2Loss]] = []
        self.selector = selectors.DefaultSelector()
        self._state = JsonFile(config.signing_state) if config.signing_state else None
        self._saved: dict[str, int] = dict(config.signing_stamps)

    @property
    def tick_wall_s(self) -> float:
        return TICK_S

    def open_c2(self) -> None:
        c = self.config
        ids = list(self.vehicles)
        unix_offset = time.time() - time.monotonic()
        sources = CommandSources.of(range(1, len(ids) + 1), c.gcs_sysids)
        for k, (vid, addr) in enumerate(zip(ids, c.gcs, strict=True), start=1):
            link = UdpLink(addr)
            self.links.append(link)
            codec = MavlinkCodec(k, 1, key=c.signing_key, link_id=k & 0xFF,
                                 timestamp=signing_timestamp(time.time()),
                                 accepted_timestamp=c.signing_stamps.get(vid, 0))
            ep = UavEndpoint(self.vehicles[vid], k, codec, c.mission.origin, c.mission.vehicle_ids,
                             phase=(k - 1) / len(ids), unix_offset_s=unix_offset,
                             trace=_trace if c.trace else None, sources=sources)
            entry = (link, ep, C2Loss(c.c2_loss, self.c2_rng))
            self.endpoints.append(entry)
            self.selector.register(link, selectors.EVENT_READ, entry)

    def close_c2(self) -> None:
        for link in self.links:
            link.close()
        self.selector.close()
        self.save_signing_state(force=True)

    def save_signing_state(self, force: bool = False) -> None:
        """Write each vehicle's newest accepted signing timestamp to ``--signing-state`` when
        one moved (at most once a second unless ``force``)."""
        if self._state is None or not (force or self._state.due()):
            return
        stamps = dict(self._saved) | {ep.vehicle.vehicle_id: ep.codec.accepted_timestamp
                                      for _, ep, _ in self.endpoints}
        if stamps != self._saved or (force and not self._state.writes):
            if self._state.write({"signing_timestamps": stamps}, force):
                self._saved = stamps

    def security_counts(self) -> dict[str, int]:
        """The team's refusals, summed over its vehicles: ``unsigned``, ``bad_signature``,
        ``replayed`` (a stamp at or below its stream's last), ``stale_stream`` (a new stream
        not newer than what was accepted before the start, or over a minute behind),
        ``foreign_sysid`` (commands from a vehicle's system id), ``malformed`` (bad frames and
        ids outside the dialect), plus what :meth:`count` counted."""
        out = dict.fromkeys(("unsigned", "bad_signature", "replayed", "stale_stream",
                             "foreign_sysid", "malformed"), 0)
        for _, ep, _ in self.endpoints:
            c = ep.codec.counters
            out["unsigned"] += c.rejected_unsigned
            out["bad_signature"] += c.rejected_bad_signature
            out["replayed"] += c.rejected_replayed
            out["stale_stream"] += c.rejected_stale_stream
            out["foreign_sysid"] += ep.counters.foreign_sysid
            out["malformed"] += c.malformed + c.unknown
        for name, n in super().security_counts().items():
            out[name] = out.get(name, 0) + n
        return out

    def wait_c2(self, timeout_wall_s: float) -> None:
        for key, _ in self.selector.select(timeout=timeout_wall_s):
            link, ep, c2 = key.data
            t = self.clock.now_s()
            for datagram in link.receive():
                if c2.keep_in():
                    for frame in c2.keep_out(ep.handle(datagram, time.monotonic(), t)):
                        link.send(frame)

    def on_tick(self, t_s: float, wall_s: float) -> None:
        assert self.bus is not None
        bus = self.bus
        for link, ep, c2 in self.endpoints:
            vid = ep.vehicle.vehicle_id
            frames = ep.telemetry(wall_s, t_s, lambda vid=vid: bus.neighbours(vid, t_s))
            for datagram in _batch(c2.keep_out(frames)):
                link.send(datagram)
        self.save_signing_state()

    def banner(self) -> str:
        c = self.config
        where = ", ".join(f"{v}={a}" for v, a in zip(self.vehicles, c.gcs, strict=True))
        return (f"{PROG}: team {c.team}: {where}; signing {'on' if c.signing_key else 'OFF'}; "
                f"speedup {c.speedup}")

    def c2_losses(self) -> Iterable[C2Loss]:
        return [c2 for _, _, c2 in self.endpoints]

    def summary_lines(self) -> list[str]:
        lines = []
        for link, ep, c2 in self.endpoints:
            c, e = ep.codec.counters, ep.counters
            lines.append(
                f"{PROG}: {ep.vehicle.vehicle_id} accepted={c.accepted} "
                f"rejected_unsigned={c.rejected_unsigned} rejected_bad_signature="
                f"{c.rejected_bad_signature} rejected_replayed={c.rejected_replayed} "
                f"rejected_stale_stream={c.rejected_stale_stream} foreign_sysid="
                f"{e.foreign_sysid} malformed={c.malformed} unknown={c.unknown} "
                f"commands={e.commands} unsupported={e.unsupported} setpoints={e.setpoints} "
                f"bad_setpoints={e.bad_setpoints} ftp_requests={e.ftp_requests} "
                f"failsafes={ep.vehicle.failsafes} "
                f"datagrams_in={c2.seen_in} lost_in={c2.lost_in} frames_out={c2.seen_out} "
                f"lost_out={c2.lost_out} send_errors={link.send_errors} unsupported_ids="
                f"{dict(sorted(e.unsupported_ids.items()))}")
        return lines


def _trace(line: str) -> None:
    log.info(line)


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


def main(argv: Sequence[str] | None = None) -> int:
    """``sim-vehicles uav``: run the UAV simulator until signalled; 2 on bad input."""
    return main_for(PROG, parser(), UavSimConfig.from_args, lambda c: UavSim(c).run(), argv)
