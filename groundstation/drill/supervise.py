"""Child processes of a drill: start in their own process group, watch, stop for sure."""

from __future__ import annotations

import os
import random
import signal
import socket
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path


def free_tcp_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def ephemeral_ports() -> tuple[int, int]:
    """The kernel's ephemeral port range (where ``bind(port 0)`` lands), 32768-60999 if unknown."""
    try:
        lo, hi = (int(x) for x in
                  Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split())
        return lo, hi
    except (OSError, ValueError):
        return 32768, 60999


def _all_free(base: int, count: int) -> bool:
    held = []
    try:
        for p in range(base, base + count):
            u = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            held.append(u)
            u.bind(("127.0.0.1", p))
        return True
    except OSError:
        return False
    finally:
        for u in held:
            u.close()


def free_udp_ports(count: int, tries: int = 200) -> int:
    """First of ``count`` consecutive UDP ports on 127.0.0.1 that are all free, below the
    ephemeral range when there is room: a planner binds them seconds after this check, and
    meanwhile every socket that binds port 0 (a simulator's 100 ``udpout`` sockets, Zenoh)
    takes ephemeral ports, which could fall in the block."""
    lo, _ = ephemeral_ports()
    rng = random.Random()
    for _ in range(tries if lo - count > 10000 else 0):
        base = rng.randrange(10000, lo - count)
        if _all_free(base, count):
            return base
    for _ in range(tries):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            base = s.getsockname()[1]
        if base + count <= 65535 and _all_free(base, count):
            return base
    raise OSError(f"no {count} consecutive free UDP ports on 127.0.0.1")


@dataclass
class Child:
    """One supervised process; its output goes to ``log``."""

    name: str
    argv: list[str]
    log: Path
    restartable: bool = False
    max_restarts: int = 3
    proc: subprocess.Popen | None = None
    restarts: int = 0
    exits: list[tuple[float, int]] = field(default_factory=list)
    done: bool = False  # exited by itself with code 0 (a planner after its last update)
    finishes: bool = False  # may exit 0 on its own: a planner, an adversary after its window
    ready_key: str | None = None  # its liveliness token once ready (drill/ready/<role>/<name>)
    report: Path | None = None  # the JSON file where it counts its security events

    def start(self, env: dict | None = None) -> None:
        self.log.parent.mkdir(parents=True, exist_ok=True)
        out = open(self.log, "ab")  # noqa: SIM115 - handed to the child, closed below
        try:
            self.proc = subprocess.Popen(self.argv, stdout=out, stderr=subprocess.STDOUT,
                                         stdin=subprocess.DEVNULL, start_new_session=True, env=env)
        finally:
            out.close()

    @property
    def pid(self) -> int | None:
        return self.proc.pid if self.proc else None

    def poll(self) -> int | None:
        return None if self.proc is None else self.proc.poll()

    def signal_group(self, sig: int) -> None:
        if self.proc is None:
            return
        try:
            os.killpg(self.proc.pid, sig)
        except (ProcessLookupError, PermissionError):
            pass


def stop_all(children: list[Child], grace_s: float = 5.0) -> None:
    """SIGTERM every child's process group, then SIGKILL what is left after ``grace_s``."""
    for c in children:
        if c.poll() is None:
            c.signal_group(signal.SIGTERM)
    deadline = time.monotonic() + grace_s
    for c in children:
        if c.proc is None:
            continue
        try:
            c.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass
    for c in children:
        # the group may hold grandchildren even when the leader is gone
        c.signal_group(signal.SIGKILL)
        if c.proc is not None:
            try:
                c.proc.wait(timeout=2.0)
            except subprocess.TimeoutExpired:
                pass
