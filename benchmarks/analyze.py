"""Benchmark: reading a long .tlog with ``read_tlog`` against pymavlink's generic parser.

Writes a tlog of ``--vehicles`` simulated UAVs flying circles for ``--minutes`` at the
simulator's default stream rates (``DEFAULT_RATES_HZ``: HEARTBEAT, GLOBAL_POSITION_INT,
LOCAL_POSITION_NED, ATTITUDE, GPS_RAW_INT, SYS_STATUS, EXTENDED_SYS_STATE, HOME_POSITION
and the neighbour table as NAMED_VALUE_FLOAT) with the project's own codec (MavlinkCodec,
unsigned MAVLink 2, as the simulator sends without a key) and ``record_stamp``; then, each
in a fresh subprocess on one core, times (a) ``read_tlog`` on it and (b) merely iterating
it with ``mavutil.mavlink_connection(path).recv_match()`` and (c) the whole analysis but
its files (read, resample at 2 Hz, both lambda_2 series, events, summary) and (d)
``groundstation analyze`` itself, files and figures included, and prints a Markdown table
(wall and CPU seconds, messages/s, peak RSS, the ratio; on a loaded machine the CPU
seconds are the comparable ones). ``--tables both`` (the default) does (c) and (d)
on two logs: one whose neighbour tables follow the link law the analysis is given, and one
whose radios follow another law (``RADIO_OFF_LAW``), as a real radio's may: there the spoof
detector flags most robots at every step and multilaterates each.
Run: .venv/bin/python benchmarks/analyze.py [--minutes 60] [--vehicles 12] [--tables both]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from groundstation.protocol import mavlink_codec as mc
from groundstation.protocol import mavlink_neighbours as nb
from groundstation.protocol.mavlink_codec import C, MavlinkCodec
from groundstation.protocol.tlog import record_stamp
from sim_vehicles.uav.protocol import DEFAULT_RATES_HZ

ROOT = Path(__file__).resolve().parents[1]
T0_UNIX_S = 1_760_000_000.0
ORIGIN = (47.3977, 8.5456, 488.0)
TICK_S = 0.1  # every default rate is a multiple of 0.5 Hz: all due times fall on 0.1 s ticks


def _messages(mid: int, k: int, t_s: float, pos: np.ndarray, vel: np.ndarray,
              lla: tuple[int, int, int], table: dict[str, float], ids: list[str]) -> list:
    ms = int(t_s * 1000)
    if mid == C.MAVLINK_MSG_ID_HEARTBEAT:
        mode = "OFFBOARD" if int(t_s) % 600 < 540 else "HOLD"
        return [C.MAVLink_heartbeat_message(
            C.MAV_TYPE_QUADROTOR, C.MAV_AUTOPILOT_PX4, C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            | C.MAV_MODE_FLAG_SAFETY_ARMED, mc.px4_custom_mode(mode), C.MAV_STATE_ACTIVE, 3)]
    lat, lon, alt = lla
    if mid == C.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
        return [C.MAVLink_global_position_int_message(
            ms, lat, lon, alt, int(pos[2] * 1000), int(vel[1] * 100), int(vel[0] * 100), 0, 0)]
    if mid == C.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
        return [mc.local_position_ned(ms, pos, vel)]
    if mid == C.MAVLINK_MSG_ID_ATTITUDE:
        return [C.MAVLink_attitude_message(ms, 0.0, 0.0, 0.1 * k, 0.0, 0.0, 0.0)]
    if mid == C.MAVLINK_MSG_ID_GPS_RAW_INT:
        return [C.MAVLink_gps_raw_int_message(int(t_s * 1e6), 3, lat, lon, alt, 80, 120, 150,
                                              9000, 12, alt, 300, 450, 50, 0, 0)]
    if mid == C.MAVLINK_MSG_ID_SYS_STATUS:
        return [C.MAVLink_sys_status_message(1, 1, 1, 0, 65535, -1, -1, 0, 0, 0, 0, 0, 0)]
    if mid == C.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
        return [C.MAVLink_extended_sys_state_message(0, C.MAV_LANDED_STATE_IN_AIR)]
    if mid == C.MAVLINK_MSG_ID_HOME_POSITION:
        return [C.MAVLink_home_position_message(
            int(ORIGIN[0] * 1e7), int(ORIGIN[1] * 1e7), int(ORIGIN[2] * 1000), 0, 0, 0,
            [1, 0, 0, 0], 0, 0, 0, int(t_s * 1e6))]
    if mid == C.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT:
        return nb.encode_neighbours(ms, table, ids)
    return []


#: The benchmark's link law (rho1, rho2, alpha): the circle's 12 UAVs hear most of the others.
LAW = (1.0, 30.0, 5.0)
#: What the radios of the ``off-law`` log follow instead: a real radio that reaches farther and
#: fades slower than the law the analysis is given, so every heard link reads as a shorter
#: range than the fixes say and the spoof detector flags most robots at every step.
RADIO_OFF_LAW = (1.0, 45.0, 3.0)


def _circle(t_s: float, k: int, vehicles: int) -> np.ndarray:
    phase = 2 * np.pi * k / vehicles + 0.05 * t_s
    return np.array([20 * np.cos(phase), 20 * np.sin(phase), 3.0 + 0.1 * k])


def _tables(t_s: float, vehicles: int, ids: list[str], tick: int,
            radio: tuple[float, float, float] = LAW) -> list[dict[str, float]]:
    """What each UAV's radio measures: the ``radio`` law (default the analysis's) at the TRUE
    distances, plus noise (with ``LAW``, an honest network, as a real fleet's logs would
    show)."""
    r1, r2, a = radio
    rng = np.random.default_rng(tick)
    x = np.array([_circle(t_s, k, vehicles) for k in range(vehicles)])
    out = []
    for k in range(vehicles):
        d = np.linalg.norm(x - x[k], axis=1)
        w = np.where(d < r1, 1.0, np.where(d <= r2, np.exp(-a * (d - r1) / (r2 - r1)), 0.0))
        q = np.clip(w + rng.normal(0.0, 0.02, vehicles), 0.0, 1.0)
        out.append({v: round(float(q[j]), 4) for j, v in enumerate(ids)
                    if j != k and w[j] > 0 and q[j] > 0})
    return out


def write_tlog(path: Path, minutes: float, vehicles: int,
               radio: tuple[float, float, float] = LAW) -> int:
    """Write the benchmark tlog (tables from the ``radio`` law); returns its message count."""
    ids = [f"mav{k + 1}" for k in range(vehicles)]  # as analyze names them without a mission
    codecs = [MavlinkCodec(k + 1, 1) for k in range(vehicles)]
    period = {mid: round(1.0 / hz / TICK_S) for mid, hz in DEFAULT_RATES_HZ.items() if hz > 0}
    ticks = int(minutes * 60 / TICK_S)
    count = 0
    m_per_deg_lat, m_per_deg_lon = 111_132.0, 111_320.0 * np.cos(np.radians(ORIGIN[0]))
    with open(path, "wb") as out:
        for tick in range(ticks):
            t_s = tick * TICK_S
            chunk = []
            tables = _tables(t_s, vehicles, ids, tick, radio)
            for k, codec in enumerate(codecs):
                phase = 2 * np.pi * k / vehicles + 0.05 * t_s
                pos = _circle(t_s, k, vehicles)
                vel = np.array([-np.sin(phase), np.cos(phase), 0.0])
                lla = (int((ORIGIN[0] + pos[1] / m_per_deg_lat) * 1e7),
                       int((ORIGIN[1] + pos[0] / m_per_deg_lon) * 1e7),
                       int((ORIGIN[2] + pos[2]) * 1000))
                table = tables[k]
                for mid, every in period.items():
                    if (tick + k) % every:
                        continue
                    for m in _messages(mid, k, t_s, pos, vel, lla, table, ids):
                        stamp = record_stamp(T0_UNIX_S + t_s + 0.001 * k)
                        chunk.append(stamp + codec.encode(m))
                        count += 1
            out.write(b"".join(chunk))
    return count


def _measure(kind: str, path: str) -> None:
    """Run in a subprocess: time one reader, print JSON (seconds, messages, peak RSS)."""
    from pymavlink import mavutil  # imports before the clock starts (MAVLINK20=1 set by _run)

    from groundstation.analyze.tlog_read import read_tlog
    t0 = time.perf_counter()
    start = resource.getrusage(resource.RUSAGE_SELF)
    cpu0 = start.ru_utime + start.ru_stime  # CPU seconds: what a loaded machine does not inflate
    if kind == "read_tlog":
        log = read_tlog(path)
        n = sum(v.t_s.size + len(v.tables) for v in log.vehicles.values())
    elif kind == "analysis":  # the whole analysis but the files: read, resample, lambda_2, events
        from groundstation.analyze import events, timeline
        from groundstation.model.links import LinkModel, LinkParams

        log = read_tlog(path, vehicle_of=lambda sid: (f"mav{sid}", "mav") if sid < 250 else None)
        ids = sorted(log.vehicles, key=lambda v: int(v[3:]))
        links = LinkModel(LinkParams(*LAW), LinkParams(*LAW))
        grid = timeline.resample(log, ids, np.zeros(len(ids), dtype=int))
        timeline.lambda2_positions(grid, links)
        timeline.lambda2_measured(grid)
        found = events.events(grid, log, links)
        n = len(found) + len(timeline.summary(grid, log))
        spoofs = sum(e.kind == "spoof_suspected" for e in found)
    elif kind == "cli":  # `groundstation analyze` as a user runs it, files and figures included
        from groundstation.cli import main as cli

        with tempfile.TemporaryDirectory() as out:
            code = cli(["analyze", path, "--links", "same_team=" + ",".join(map(str, LAW)),
                        "--out", out])
        if code:
            raise SystemExit(f"groundstation analyze exited {code}")
        n = 0
    else:
        conn = mavutil.mavlink_connection(path, dialect="common")
        n = 0
        while conn.recv_match() is not None:
            n += 1
    seconds = time.perf_counter() - t0
    use = resource.getrusage(resource.RUSAGE_SELF)
    rss_mb = use.ru_maxrss / 1024
    cpu_s = use.ru_utime + use.ru_stime - cpu0
    print(json.dumps({"seconds": seconds, "cpu_seconds": cpu_s, "items": n, "peak_rss_mb": rss_mb,
                      "spoof_events": spoofs if kind == "analysis" else None}))


def _run(kind: str, path: Path) -> dict:
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1",
               MAVLINK20="1")
    cmd = [sys.executable, __file__, "--measure", kind, str(path)]
    if hasattr(os, "sched_setaffinity"):
        cmd = ["taskset", "-c", str(min(os.sched_getaffinity(0)))] + cmd
    out = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=ROOT, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


#: The logs ``--tables`` chooses from: (name, radio law, what the row says).
TABLES = {"law": (LAW, "tables on the law"), "off-law": (RADIO_OFF_LAW, "tables off the law")}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--vehicles", type=int, default=12)
    ap.add_argument("--tables", choices=("law", "off-law", "both"), default="both",
                    help="the neighbour tables of the log(s): following the link law the "
                         "analysis is given, off it, or one log of each (default)")
    ap.add_argument("--measure", nargs=2, metavar=("KIND", "PATH"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.measure:
        _measure(*args.measure)
        return
    kinds = list(TABLES) if args.tables == "both" else [args.tables]
    rows = []
    readers = None
    with tempfile.TemporaryDirectory() as tmp:
        for kind in kinds:
            radio, label = TABLES[kind]
            path = Path(tmp) / f"bench-{kind}.tlog"
            t0 = time.perf_counter()
            n = write_tlog(path, args.minutes, args.vehicles, radio)
            size_mb = path.stat().st_size / 1e6
            print(f"{label}: wrote {n} messages, {size_mb:.1f} MB ({args.vehicles} vehicles, "
                  f"{args.minutes:g} min, unsigned MAVLink 2) in {time.perf_counter() - t0:.0f} s",
                  flush=True)
            if readers is None:  # reading does not depend on what the tables say
                readers = n, _run("read_tlog", path), _run("pymavlink", path)
            whole = _run("analysis", path)
            rows.append((f"read + resample + lambda_2 + events, {label} "
                         f"({whole['spoof_events']} spoof_suspected)", n, whole))
            rows.append((f"`groundstation analyze` (files and figures too), {label}", n,
                         _run("cli", path)))
            path.unlink()
    n, ours, theirs = readers
    print("\n| what | seconds | CPU seconds | messages/s | peak RSS MB |")
    print("|---|---:|---:|---:|---:|")
    for name, count, r in (("read_tlog (ours)", n, ours),
                           ("pymavlink recv_match loop", n, theirs), *rows):
        print(f"| {name} | {r['seconds']:.2f} | {r['cpu_seconds']:.2f} | "
              f"{count / r['seconds']:,.0f} | {r['peak_rss_mb']:.0f} |")
    print(f"\nratio pymavlink / read_tlog: {theirs['seconds'] / ours['seconds']:.1f}x "
          f"(pymavlink parsed {theirs['items']} messages of {n})")


if __name__ == "__main__":
    main()
