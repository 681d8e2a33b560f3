"""Helpers of the fault tests: a process's UDP sockets and their kernel drop counters, the
simulators' and planners' exit counters read back from their logs, and the flooder process."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

FLOODER = Path(__file__).resolve().parent / "flooder.py"


def udp_sockets_of(pid: int) -> list[tuple[int, int]]:
    """(local port, kernel drops) of every UDP socket of process ``pid``, oldest first.

    Read from ``/proc/<pid>/fd`` (socket inodes) and ``/proc/net/udp``; sockets are
    ordered by inode, which the kernel hands out in creation order.
    """
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            link = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if link.startswith("socket:["):
            inodes.add(int(link[8:-1]))
    return [(port, drops) for _, port, drops in sorted(_udp_table(inodes))]


def kernel_drops(port: int) -> int | None:
    """Datagrams the kernel dropped at the loopback UDP socket bound to ``port`` (None: none)."""
    for _, p, drops in _udp_table(None):
        if p == port:
            return drops
    return None


def _udp_table(inodes: set[int] | None) -> list[tuple[int, int, int]]:
    rows = []
    for line in Path("/proc/net/udp").read_text().splitlines()[1:]:
        f = line.split()
        inode = int(f[9])
        if inodes is None or inode in inodes:
            rows.append((inode, int(f[1].split(":")[1], 16), int(f[-1])))
    return rows


def counters(line: str) -> dict[str, int]:
    """``name=123`` pairs of one summary line."""
    return {k: int(v) for k, v in re.findall(r"(\w+)=(-?\d+)\b", line)}


def uav_sim_counters(log: str) -> dict[str, dict[str, int]]:
    """The UAV simulator's exit line per vehicle: ``{"uav1": {"malformed": ..., ...}}``."""
    return {m.group(1): counters(m.group(2))
            for m in re.finditer(r"^sim-vehicles uav: (uav\d+) (.*)$", log, re.M)}


def planner_rx_counters(log: str) -> dict[str, dict[str, int]]:
    """The UAV planner's exit line per vehicle whose socket dropped anything."""
    return {m.group(1): counters(m.group(2))
            for m in re.finditer(r"^uav planner: (uav\d+) rx (.*)$", log, re.M)}


def ugv_sim_counters(log: str) -> dict[str, int]:
    """The UGV simulator's exit summary: states sent, payloads dropped (by kind), ignored."""
    m = re.search(r"sent (\d+) states; dropped (\d+) malformed payloads \(([^)]*)\); "
                  r"ignored (\d+) for unknown vehicles", log)
    assert m, log[-2000:]
    out = {"sent": int(m.group(1)), "dropped": int(m.group(2)), "ignored": int(m.group(4))}
    for kind, n in re.findall(r"([\w/*]+) (\d+)", m.group(3)):
        out[f"dropped_{kind}"] = int(n)
    return out


def ugv_planner_drops(log: str) -> tuple[int, int]:
    """The UGV planner's latest counts of malformed states dropped (summed over vehicles) and
    of states of strangers ignored, from its PROBLEM lines (each repeats a running total)."""
    dropped: dict[str, int] = {}
    ignored: dict[str, int] = {}
    for who, n in re.findall(r"PROBLEM: (\S+): dropped (\d+) malformed state", log):
        dropped[who] = max(dropped.get(who, 0), int(n))
    for who, n in re.findall(r"PROBLEM: (\S+): ignored (\d+) state", log):
        ignored[who] = max(ignored.get(who, 0), int(n))
    return sum(dropped.values()), sum(ignored.values())


class Flooder:
    """tests/integration/flooder.py as a process in its own group; :meth:`stop` returns its stats."""

    def __init__(self, stats: Path, udp: list[str], udp_rate: float, zenoh: str | None = None,
                 zenoh_rate: float = 0.0) -> None:
        self.stats_path = stats
        argv = [sys.executable, str(FLOODER), "--stats", str(stats), "--udp-rate", str(udp_rate)]
        for target in udp:
            argv += ["--udp", target]
        if zenoh:
            argv += ["--zenoh-connect", zenoh, "--zenoh-rate", str(zenoh_rate)]
        self.log = stats.with_suffix(".log")
        with open(self.log, "wb") as out:
            self.proc = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT,
                                         stdin=subprocess.DEVNULL, start_new_session=True)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self) -> dict:
        """SIGTERM (it writes its stats), then SIGKILL of the group; the stats."""
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                pass
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        try:
            self.proc.wait(5)
        except subprocess.TimeoutExpired:
            pass
        try:
            return json.loads(self.stats_path.read_text())
        except (OSError, ValueError):
            return {}
