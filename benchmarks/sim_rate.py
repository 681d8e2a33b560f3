"""Does a simulator process keep its stream rates with many vehicles? Achieved Hz and CPU share.

UGV part: one ``sim-vehicles ugv`` process hosting N (default 50) UGVs of a
generated mission; a Zenoh client counts samples per stream over a window and
reads the process's CPU time from /proc.

    .venv/bin/python benchmarks/sim_rate.py [--ugv] [--uav] [--vehicles 50] [--seconds 5] [--speedup 1]

UAV part: one ``sim-vehicles uav`` process hosting N UAVs, each its own MAVLink
system sending to its own UDP port (base + k - 1); N bound sockets count the
frames per message id (from the MAVLink 2 headers) over the window. UAV stream
rates are wall-clock Hz (they do not scale with ``--speedup``).

Extending: a part is a function ``bench_<name>(args) -> list[Row]`` registered in
``PARTS`` and selected by ``--<name>``; the UAV part (``bench_uav``) is added
here by the UAV simulator's author, reusing :func:`make_mission`,
:func:`start_process`, :func:`cpu_seconds` and :func:`print_table`.
"""

from __future__ import annotations

import argparse
import os
import select
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from groundstation.protocol import keys  # noqa: E402
from groundstation.transport.zenoh_link import open_session  # noqa: E402

STREAMS = {"state": keys.team_channel("ugv", keys.STATE), "truth": keys.sim_channel(keys.TRUTH),
           "beacon": keys.sim_channel(keys.BEACON)}


@dataclass(frozen=True)
class Row:
    """One stream: samples/s expected and achieved (all vehicles), and per vehicle."""

    stream: str
    vehicles: int
    expected_hz: float
    achieved_hz: float

    @property
    def per_vehicle_hz(self) -> float:
        return self.achieved_hz / self.vehicles


def make_mission(path: Path, n_ugv: int = 50, n_uav: int = 0, spacing_m: float = 2.0) -> Path:
    """Write a mission with ``n_ugv`` UGVs (Zenoh) and ``n_uav`` UAVs (MAVLink) on grids."""
    def grid(n: int, z: float) -> str:
        cols = max(1, int(n ** 0.5))
        pts = [f"[{(k % cols) * spacing_m:.1f}, {(k // cols) * spacing_m:.1f}, {z}]"
               for k in range(n)]
        return "positions = [" + ", ".join(pts) + "]"

    teams = []
    if n_uav:
        teams.append(f'[[teams]]\nname = "uav"\ntransport = "mavlink"\nperiod = 2\noffset = 0\n'
                     f"min_separation_m = 0.6325\naltitude_m = [2.0, 4.0]\n{grid(n_uav, 3.0)}\n")
    if n_ugv:
        teams.append(f'[[teams]]\nname = "ugv"\ntransport = "zenoh"\nperiod = 2\n'
                     f"offset = {1 if n_uav else 0}\nmin_separation_m = 0.6325\n"
                     f"altitude_m = [0.0, 0.0]\n{grid(n_ugv, 0.0)}\n")
    path.write_text(
        f'name = "bench-{n_uav}-uav-{n_ugv}-ugv"\n'
        'origin = { lat_deg = 47.397742, lon_deg = 8.545594, alt_m = 488.0 }\n'
        "[links.same_team]\nrho1_m = 1.0\nrho2_m = 3.0\nalpha = 5.0\n"
        "[links.cross_team]\nrho1_m = 1.5\nrho2_m = 5.0\nalpha = 4.0\n"
        "[game]\nupdates = 20\nmax_step_m = 1.0\nslot_s = 2.0\ntolerance = 1e-3\n"
        + "\n".join(teams))
    return path


def start_process(argv: list[str]) -> tuple[subprocess.Popen, list[str]]:
    """Start a simulator in its own process group; wait for its ``zenoh listening on`` line."""
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, cwd=ROOT,
                            start_new_session=True)
    deadline = time.monotonic() + 20
    line = b""
    while time.monotonic() < deadline and proc.poll() is None:
        if select.select([proc.stdout], [], [], 0.2)[0]:
            line += os.read(proc.stdout.fileno(), 4096)
            for text in line.decode(errors="replace").splitlines():
                if text.startswith("zenoh listening on "):
                    return proc, text.split()[3:]
    stop_process(proc)
    raise RuntimeError(f"{argv[:2]} did not start")


def stop_process(proc: subprocess.Popen) -> int:
    """SIGTERM, then SIGKILL the process group if it lingers; returns the exit code."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            return proc.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
    return proc.wait(10)


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of a process (all its threads), from /proc/<pid>/stat."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def sim_vehicles() -> list[str]:
    script = Path(sys.executable).with_name("sim-vehicles")
    return [str(script)] if script.exists() else [sys.executable, "-m", "sim_vehicles.cli"]


def count_streams(locators: list[str], keys: dict[str, str], warmup_s: float,
                  seconds: float) -> tuple[Counter, float]:
    """Samples per stream (name -> key expression) received over ``seconds`` wall seconds."""
    counts: Counter[str] = Counter()
    counting = threading.Event()
    session = open_session(connect=locators)
    try:
        subs = []
        for name, key in keys.items():
            def on(_sample, name=name):
                if counting.is_set():
                    counts[name] += 1
            subs.append(session.declare_subscriber(key, on))
        time.sleep(warmup_s)
        counting.set()
        t0 = time.monotonic()
        time.sleep(seconds)
        counting.clear()
        elapsed = time.monotonic() - t0
        for s in subs:
            s.undeclare()
    finally:
        session.close()
    return counts, elapsed


def bench_ugv(args: argparse.Namespace) -> tuple[list[Row], float]:
    """UGV part: rows per stream and the process's CPU share (1.0 = one core)."""
    n = args.vehicles
    with tempfile.TemporaryDirectory() as tmp:
        mission = make_mission(Path(tmp) / "bench.toml", n_ugv=n)
        proc, locators = start_process([*sim_vehicles(), "ugv", str(mission),
                                        "--speedup", str(args.speedup)])
        try:
            cpu0, wall0 = cpu_seconds(proc.pid), time.monotonic()
            counts, elapsed = count_streams(locators, STREAMS, 1.0, args.seconds)
            cpu = (cpu_seconds(proc.pid) - cpu0) / (time.monotonic() - wall0)
        finally:
            stop_process(proc)
    s = args.speedup
    rows = [Row(STREAMS["state"], n, 10.0 * n * s, counts["state"] / elapsed),
            Row(STREAMS["truth"], n, 10.0 * n * s, counts["truth"] / elapsed),
            Row(STREAMS["beacon"], n, 5.0 * n * s, counts["beacon"] / elapsed)]
    return rows, cpu


#: UAV streams measured: (name, message id, expected Hz per vehicle); the neighbour table
#: counts complete tables (its ``nb_n`` NAMED_VALUE_FLOAT), not its entries.
UAV_STREAMS = (("HEARTBEAT", 0, 1.0), ("SYS_STATUS", 1, 1.0), ("GPS_RAW_INT", 24, 5.0),
               ("ATTITUDE", 30, 10.0), ("LOCAL_POSITION_NED", 32, 10.0),
               ("GLOBAL_POSITION_INT", 33, 10.0), ("HOME_POSITION", 242, 0.5),
               ("EXTENDED_SYS_STATE", 245, 1.0), ("neighbour table", 251, 2.0))


def _count_mavlink(datagram: bytes, counts: Counter) -> None:
    """Count MAVLink 2 frames by message id, walking the headers (no CRC check: speed)."""
    i = 0
    while i + 12 <= len(datagram) and datagram[i] == 0xFD:
        length, incompat = datagram[i + 1], datagram[i + 2]
        msgid = int.from_bytes(datagram[i + 7:i + 10], "little")
        if msgid == 251:  # NAMED_VALUE_FLOAT: payload time_boot_ms, value, name[10]
            name = datagram[i + 18:i + 10 + length].split(b"\0", 1)[0]
            if name != b"nb_n":
                msgid = -1
        counts[msgid] += 1
        i += 12 + length + (13 if incompat & 1 else 0)


def _free_base(n: int) -> int:
    import random
    import socket
    for _ in range(100):
        base = random.randint(20000, 65000 - n)
        socks = []
        try:
            for k in range(n):
                sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(sock)
                sock.bind(("127.0.0.1", base + k))
            return base
        except OSError:
            continue
        finally:
            for sock in socks:
                sock.close()
    raise RuntimeError("no free UDP port range")


def bench_uav(args: argparse.Namespace) -> tuple[list[Row], float]:
    """UAV part: rows per MAVLink stream (all UAVs) and the process's CPU share."""
    import socket
    n = args.vehicles
    base = _free_base(n)
    socks = []
    for k in range(n):
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        sock.bind(("127.0.0.1", base + k))
        sock.setblocking(False)
        socks.append(sock)
    counts: Counter[int] = Counter()
    try:
        with tempfile.TemporaryDirectory() as tmp:
            mission = make_mission(Path(tmp) / "bench.toml", n_ugv=0, n_uav=n)
            proc, _ = start_process([*sim_vehicles(), "uav", str(mission), "--no-signing",
                                     "--gcs", f"udpout://127.0.0.1:{base}",
                                     "--speedup", str(args.speedup)])
            try:
                def drain(into: Counter | None) -> None:
                    for sock in select.select(socks, [], [], 0.05)[0]:
                        while True:
                            try:
                                data = sock.recv(65535)
                            except BlockingIOError:
                                break
                            if into is not None:
                                _count_mavlink(data, into)
                end = time.monotonic() + 1.5  # warm-up: every stream has started
                while time.monotonic() < end:
                    drain(None)
                cpu0, t0 = cpu_seconds(proc.pid), time.monotonic()
                while time.monotonic() - t0 < args.seconds:
                    drain(counts)
                elapsed = time.monotonic() - t0
                cpu = (cpu_seconds(proc.pid) - cpu0) / elapsed
            finally:
                stop_process(proc)
    finally:
        for sock in socks:
            sock.close()
    rows = [Row(name, n, hz * n, counts[mid] / elapsed) for name, mid, hz in UAV_STREAMS]
    return rows, cpu


#: name -> part; each returns (rows, CPU share of its process).
PARTS: dict[str, Callable[[argparse.Namespace], tuple[list[Row], float]]] = {
    "ugv": bench_ugv, "uav": bench_uav}


def print_table(title: str, rows: list[Row], cpu_share: float) -> None:
    print(f"\n{title}")
    print(f"{'stream':<22}{'vehicles':>9}{'expected Hz':>13}{'achieved Hz':>13}"
          f"{'per vehicle':>13}{'ratio':>8}")
    for r in rows:
        print(f"{r.stream:<22}{r.vehicles:>9}{r.expected_hz:>13.1f}{r.achieved_hz:>13.1f}"
              f"{r.per_vehicle_hz:>13.2f}{r.achieved_hz / r.expected_hz:>8.2f}")
    print(f"CPU share of the simulator process: {100 * cpu_share:.1f} % of one core")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for name in PARTS:
        p.add_argument(f"--{name}", action="store_true", help=f"run the {name} part")
    p.add_argument("--vehicles", type=int, default=50, help="vehicles per simulator")
    p.add_argument("--seconds", type=float, default=5.0, help="measurement window (wall s)")
    p.add_argument("--speedup", type=float, default=1.0, help="simulator --speedup")
    args = p.parse_args(argv)
    chosen = [n for n in PARTS if getattr(args, n)] or list(PARTS)
    for name in chosen:
        rows, cpu = PARTS[name](args)
        print_table(f"{name}: {args.vehicles} vehicles, speedup {args.speedup}, "
                    f"{args.seconds:.0f} s window", rows, cpu)
    return 0


if __name__ == "__main__":
    sys.exit(main())
