"""Relay a MAVLink team to other ground stations, as MAVProxy's ``--out`` does; back only
what is signed with the team key.

One UDP socket per ``udpout://HOST:PORT`` forward. Every datagram a UAV sends is relayed
to every forward unchanged (signature included), so a ground station there sees the whole
team, one system id per vehicle, as PX4 SITL presents a fleet. Frames a forward sends back
(a GCS's heartbeats, commands, parameter requests) are relayed to the UAV their
``target_system`` names (every UAV for target 0 or a message without a target) only when
they carry a MAVLink 2 signature that verifies with the team key and come from a ground
station's system id: a frame whose header names one of the team's vehicles as its source
is the team's own traffic reflected (a GCS echoing what it was sent, a loop of forwards),
refused before any other check however it is signed. The relayed frame keeps its bytes
(the vehicle checks signature and timestamp itself). Everything else is dropped and
counted. With no team key nothing is relayed back: a forward is watch-only.

No thread of its own: the owner calls :meth:`MavlinkForward.relay_out` and
:meth:`MavlinkForward.receive` from its receive loop, registering :attr:`MavlinkForward.ports`
with its selector. Sockets are non-blocking and a forward nobody listens on (ICMP port
unreachable, reported by the kernel as ``ConnectionRefusedError`` on the connected socket)
is counted, never raised.
"""

from __future__ import annotations

import socket
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, fields

from groundstation.protocol import mavlink_codec as mc
from groundstation.protocol.tlog import split_frames
from groundstation.transport.mavlink_link import MAX_DATAGRAM, LinkAddressError, parse_address

#: ``deliver(system_id, frame) -> sent``: hand one frame to the team's UAV of that system id.
Deliver = Callable[[int, bytes], bool]
#: Datagrams read from one forward per :meth:`MavlinkForward.receive` call (a flooding GCS
#: must not hold the receive loop that carries the team's telemetry).
READ_LIMIT = 100


@dataclass
class ForwardCounters:
    """What one forward did (mutable running totals).

    ``relayed_out``: UAV datagrams handed to the network for this forward;
    ``relayed_back``: signed frames handed to a UAV (a target-0 frame counts once per UAV);
    ``refused_unsigned``: frames back without a signature (every frame of an unsigned team);
    ``refused_reflected``: frames whose source system id is one of the team's vehicles;
    ``refused_bad_signature``: signed frames whose signature does not verify;
    ``refused_replayed``: verified frames whose timestamp is a replay (at or below the
    last of its stream, or a new stream over a minute behind the forward's stamp);
    ``malformed``: bytes that are no whole frame of the common dialect (or a bad checksum);
    ``unrouted``: verified frames for a system that is not in the team or not heard yet;
    ``unreachable``: ICMP port unreachable reports (nobody listening at the forward);
    ``send_errors``: other failed sends (e.g. a full socket buffer).
    """

    relayed_out: int = 0
    relayed_back: int = 0
    refused_unsigned: int = 0
    refused_reflected: int = 0
    refused_bad_signature: int = 0
    refused_replayed: int = 0
    malformed: int = 0
    unrouted: int = 0
    unreachable: int = 0
    send_errors: int = 0

    def line(self) -> str:
        """``relayed_out=N relayed_back=N ...`` in field order."""
        return " ".join(f"{f.name}={getattr(self, f.name)}" for f in fields(self))

    def as_dict(self) -> dict[str, int]:
        """``{counter: N}`` in field order (what the planner's security file holds)."""
        return {f.name: int(getattr(self, f.name)) for f in fields(self)}


class ForwardPort:
    """One forward: a UDP socket connected to the ground station (so only its datagrams
    come back, and ICMP errors are reported), a verifying codec, its counters."""

    def __init__(self, url: str, key: bytes | None, unix_s: float) -> None:
        address = parse_address(url)
        if address.mode != "udpout":
            raise LinkAddressError(f"--mavlink-out must be udpout://HOST:PORT, got {url}")
        self.url = str(address)
        self.counters = ForwardCounters()
        # unsigned_allowed=(): unlike telemetry, not even a heartbeat passes unsigned
        self.codec = mc.MavlinkCodec(0, 0, key=key, timestamp=mc.signing_timestamp(unix_s),
                                     unsigned_allowed=())
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.setblocking(False)
            self._sock.connect((address.host, address.port))
        except OSError as exc:
            self._sock.close()
            raise LinkAddressError(f"--mavlink-out {url}: {exc.strerror or exc}") from None

    def fileno(self) -> int:
        return self._sock.fileno()

    @property
    def local_address(self) -> tuple[str, int]:
        """Where the ground station's replies arrive (it answers the sender's address)."""
        return self._sock.getsockname()

    def send(self, datagram: bytes) -> None:
        """Send one datagram; failures are counted, never raised."""
        try:
            self._sock.send(datagram)
        except ConnectionRefusedError:
            self.counters.unreachable += 1
        except OSError:
            self.counters.send_errors += 1
        else:
            self.counters.relayed_out += 1

    def read(self, limit: int = READ_LIMIT) -> list[bytes]:
        """Datagrams waiting now (non-blocking), at most ``limit``."""
        out: list[bytes] = []
        while len(out) < limit:
            try:
                out.append(self._sock.recv(MAX_DATAGRAM))
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:  # a send of ours met a closed port
                self.counters.unreachable += 1
            except OSError:
                break
        return out

    def close(self) -> None:
        self._sock.close()


def frame_source(frame: bytes) -> int:
    """The source system id in a MAVLink frame's header (v2 byte 5, v1 byte 3)."""
    return frame[5] if frame[0] == 0xFD else frame[3]


def frame_target(message: object) -> int:
    """The system id a message is addressed to; 0 (broadcast) when it names none.
    MANUAL_CONTROL calls the field ``target``."""
    target = getattr(message, "target_system", None)
    if target is None:
        target = getattr(message, "target", 0)
    return int(target)


class MavlinkForward:
    """Every ``--mavlink-out`` of a MAVLink team.

    Parameters
    ----------
    urls : sequence of str
        ``udpout://HOST:PORT`` ground stations (validated here too: LinkAddressError).
    system_ids : iterable of int
        The team's MAVLink system ids: a verified frame for any other system is unrouted.
    key : bytes or None
        The team's 32-byte signing key; None: nothing is relayed back.
    deliver : callable
        ``deliver(system_id, frame) -> sent``, called for each verified frame per target.
    unix_s : float
        Unix time now: a new signed stream may lag it by at most one minute (MAVLink spec).
    """

    def __init__(self, urls: Sequence[str], system_ids: Iterable[int], key: bytes | None,
                 deliver: Deliver, unix_s: float) -> None:
        self.system_ids = tuple(sorted(set(system_ids)))
        self.key = key
        self._deliver = deliver
        self.ports: list[ForwardPort] = []
        try:
            for url in urls:
                self.ports.append(ForwardPort(url, key, unix_s))
        except (OSError, ValueError):
            self.close()
            raise

    def relay_out(self, datagram: bytes) -> None:
        """Send one UAV datagram, unchanged, to every forward."""
        for port in self.ports:
            port.send(datagram)

    def receive(self, port: ForwardPort) -> None:
        """Read what ``port``'s ground station sent and relay each verified frame."""
        for datagram in port.read():
            frames, junk = split_frames(datagram)
            if junk:
                port.counters.malformed += 1
            for frame in frames:
                self._judge(port, frame)

    def poll(self) -> None:
        """:meth:`receive` on every forward (for callers without a selector)."""
        for port in self.ports:
            self.receive(port)

    def _judge(self, port: ForwardPort, frame: bytes) -> None:
        c, n = port.codec.counters, port.counters
        if frame_source(frame) in self.system_ids:
            # a vehicle's own frame coming back: refused by its header, before the codec, so
            # that its stamps (the vehicle's own stream) never become the forward's
            n.refused_reflected += 1
            return
        unsigned, bad = c.rejected_unsigned, c.rejected_bad_signature
        replayed = c.rejected_replayed + c.rejected_stale_stream
        got = port.codec.parse(frame)
        if not got:
            if c.rejected_unsigned > unsigned:
                n.refused_unsigned += 1
            elif c.rejected_bad_signature > bad:
                n.refused_bad_signature += 1
            elif c.rejected_replayed + c.rejected_stale_stream > replayed:
                n.refused_replayed += 1
            else:  # a bad checksum, an id outside the common dialect
                n.malformed += 1
            return
        if self.key is None:  # an unsigned team: the planner alone flies it
            n.refused_unsigned += 1
            return
        target = frame_target(got[0].message)
        targets = self.system_ids if target == 0 else (target,)
        for system_id in targets:
            if system_id in self.system_ids and self._deliver(system_id, frame):
                n.relayed_back += 1
            else:
                n.unrouted += 1

    def counts(self) -> list[dict[str, object]]:
        """``[{"url": URL, counter: N, ...}]``, one per forward, in ``--mavlink-out`` order."""
        return [{"url": p.url} | p.counters.as_dict() for p in self.ports]

    def summary(self, team: str) -> list[str]:
        """One line per forward: ``<team> planner: forward URL: relayed_out=N ...``."""
        return [f"{team} planner: forward {p.url}: {p.counters.line()}" for p in self.ports]

    def close(self) -> None:
        """Close every socket (safe twice)."""
        for port in self.ports:
            port.close()
