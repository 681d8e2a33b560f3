"""Thin UDP link for MAVLink: udpin://HOST:PORT listens, udpout://HOST:PORT sends; bytes only."""

from __future__ import annotations

import socket
from dataclasses import dataclass

from groundstation.protocol import keys

MAX_DATAGRAM = 65535


class LinkAddressError(ValueError):
    """A MAVLink address string is not ``udpin://HOST:PORT`` or ``udpout://HOST:PORT``."""


class LinkBindError(OSError):
    """A UDP link cannot bind its address (a port in use); the message names the port."""


@dataclass(frozen=True)
class UdpAddress:
    """Where a link listens (``udpin``) or sends (``udpout``)."""

    mode: str
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.mode}://{self.host}:{self.port}"

    def with_port(self, port: int) -> UdpAddress:
        return UdpAddress(self.mode, self.host, port)


def team_addresses(base: UdpAddress, count: int) -> tuple[UdpAddress, ...]:
    """Addresses of UAVs 1..count from one base address (:func:`~groundstation.protocol.keys.uav_port`)."""
    try:
        ports = keys.uav_ports(base.port, count)
    except ValueError as exc:
        raise LinkAddressError(f"{base}: {exc}") from None
    return tuple(base.with_port(p) for p in ports)


def listen_addresses(gcs: str, count: int) -> tuple[UdpAddress, ...]:
    """A ground station's listening addresses of UAVs 1..count from ``udpin://HOST:BASE``
    (the planner listens, the simulator's ``--gcs udpout://HOST:BASE`` sends)."""
    base = parse_address(gcs)
    if base.mode != "udpin":
        raise LinkAddressError(f"--mavlink-gcs must be udpin://HOST:PORT (the planner listens), "
                               f"got {gcs}")
    return team_addresses(base, count)


def parse_address(text: str) -> UdpAddress:
    """``udpin://HOST:PORT`` or ``udpout://HOST:PORT`` -> :class:`UdpAddress`."""
    scheme, sep, rest = text.strip().partition("://")
    if not sep or scheme not in ("udpin", "udpout"):
        raise LinkAddressError(f"{text!r}: expected udpin://HOST:PORT or udpout://HOST:PORT")
    host, colon, port_s = rest.rpartition(":")
    low = 0 if scheme == "udpin" else 1  # udpin port 0: the OS picks one (see local_address)
    if not colon or not host or not port_s.isdigit() or not low <= int(port_s) < 65536:
        raise LinkAddressError(f"{text!r}: expected HOST:PORT with a port in {low}..65535")
    if scheme == "udpout" and host in ("0.0.0.0", ""):
        raise LinkAddressError(f"{text!r}: udpout needs a destination host, e.g. 127.0.0.1")
    return UdpAddress(scheme, host, int(port_s))


class UdpLink:
    """One UDP socket. ``udpin`` binds the address and replies to the latest sender;
    ``udpout`` binds an ephemeral port on the same interface and sends to the address.

    Only moves bytes: :meth:`send` one datagram, :meth:`receive` every waiting datagram.
    """

    def __init__(self, address: UdpAddress | str) -> None:
        self.address = parse_address(address) if isinstance(address, str) else address
        self.send_errors = 0
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            if self.address.mode == "udpin":
                # no SO_REUSEADDR: on UDP it would let a second GCS bind the same port and
                # silently take half the datagrams; a port in use must be an error
                self._sock.bind((self.address.host, self.address.port))
                self.peer: tuple[str, int] | None = None
            else:
                local = "127.0.0.1" if self.address.host.startswith("127.") else "0.0.0.0"
                self._sock.bind((local, 0))
                self.peer = (self.address.host, self.address.port)
            self._sock.setblocking(False)
        except OSError as exc:
            self._sock.close()
            if self.address.mode != "udpin":
                raise
            err = LinkBindError(f"cannot listen on {self.address} (UDP port {self.address.port}): "
                                f"{exc.strerror or exc}")
            err.errno = exc.errno
            raise err from None

    @property
    def local_address(self) -> tuple[str, int]:
        return self._sock.getsockname()

    def fileno(self) -> int:
        return self._sock.fileno()

    def send(self, data: bytes) -> bool:
        """Send one datagram to the peer; False (and counted) if there is none or it failed."""
        if self.peer is None:
            return False
        try:
            self._sock.sendto(data, self.peer)
            return True
        except OSError:
            self.send_errors += 1
            return False

    def receive(self, limit: int = 1000) -> list[bytes]:
        """Datagrams waiting now, at most ``limit`` (non-blocking); udpin remembers the sender
        of the last one as the peer (anyone who can reach the port can take the replies: a
        link that can tell its vehicle's frames uses :meth:`receive_from` and :meth:`reply_to`)."""
        got = self.receive_from(limit)
        if got and self.address.mode == "udpin":
            self.peer = got[-1][1]
        return [data for data, _ in got]

    def receive_from(self, limit: int = 1000) -> list[tuple[bytes, tuple[str, int]]]:
        """Datagrams waiting now with their senders, at most ``limit`` (non-blocking); the
        peer is left as it is."""
        out: list[tuple[bytes, tuple[str, int]]] = []
        while len(out) < limit:
            try:
                data, addr = self._sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return out
            except OSError:  # e.g. ICMP port unreachable surfaced by the kernel
                return out
            out.append((data, addr))
        return out

    def reply_to(self, addr: tuple[str, int]) -> None:
        """Send to ``addr`` from now on (udpin: the sender a caller has verified)."""
        self.peer = addr

    def close(self) -> None:
        self._sock.close()

    def __enter__(self) -> UdpLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
