"""`groundstation analyze` of a real fleet's tlog with no mission and no --links: the tracks and
the events that need no link law, one line saying what was skipped, exit 0. The tlog is
written here with pymavlink itself, as MAVProxy writes one (pymavlink's own MAVLink 2 packing,
an 8-byte big-endian microsecond stamp before each packet), not with the project's codec."""

from __future__ import annotations

import json
import struct
import subprocess
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from proc_helpers import console_script
from pymavlink.dialects.v20 import common as mavlink2

pytestmark = pytest.mark.integration

T0 = 1_800_000_000.0
HOME = (47.3977, 8.5456, 488.0)
M_PER_DEG_LAT = 111_132.0
NO_LAW_LINE = ("no link law (give a mission, a run folder or --links): lambda_2 from positions "
               "and the link checks skipped")
HOLD = 4 << 16 | 3 << 24  # PX4 AUTO.LOITER
OFFBOARD = 6 << 16
ARMED = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
#: Vehicle 3 sends nothing from 4 s to 9 s: lost after 3 s of silence, back at 9 s.
SILENT = (4.0, 9.0)


def east_north(sid: int, t: float) -> tuple[float, float]:
    return 5.0 * sid + 0.5 * t, 2.0 * sid


def fleet_tlog(path: Path, seconds: int = 14) -> None:
    """Three PX4-like quadrotors (system ids 1-3): heartbeats (armed at 1 s, OFFBOARD from
    2 s), GLOBAL_POSITION_INT at 5 Hz, one HOME_POSITION and one STATUSTEXT."""
    links = {sid: mavlink2.MAVLink(None, srcSystem=sid, srcComponent=1) for sid in (1, 2, 3)}
    for mav in links.values():
        mav.WIRE_PROTOCOL_VERSION = "2.0"
    m_per_deg_lon = 111_320.0 * np.cos(np.radians(HOME[0]))
    out = bytearray()

    def add(t: float, sid: int, msg) -> None:
        out.extend(struct.pack(">Q", int((T0 + t) * 1e6)) + msg.pack(links[sid]))

    add(0.0, 1, mavlink2.MAVLink_home_position_message(
        int(HOME[0] * 1e7), int(HOME[1] * 1e7), int(HOME[2] * 1e3), 0, 0, 0, [1, 0, 0, 0],
        0, 0, 0, 0))
    for tick in range(seconds * 5):
        t = tick / 5
        for sid in (1, 2, 3):
            if sid == 3 and SILENT[0] <= t < SILENT[1]:
                continue
            if tick % 5 == 0:
                add(t, sid, mavlink2.MAVLink_heartbeat_message(
                    mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4,
                    ARMED if t >= 1.0 else mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                    OFFBOARD if t >= 2.0 else HOLD, mavlink2.MAV_STATE_ACTIVE, 3))
            e, n = east_north(sid, t)
            add(t + 0.001 * sid, sid, mavlink2.MAVLink_global_position_int_message(
                int(t * 1000), int((HOME[0] + n / M_PER_DEG_LAT) * 1e7),
                int((HOME[1] + e / m_per_deg_lon) * 1e7), int((HOME[2] + 10.0) * 1e3),
                10_000, 0, 0, 0, 0))
    add(6.0, 2, mavlink2.MAVLink_statustext_message(mavlink2.MAV_SEVERITY_WARNING,
                                                    b"Low battery"))
    path.write_bytes(bytes(out))


def analyze(*argv: str) -> subprocess.CompletedProcess:
    return subprocess.run([console_script("groundstation"), "analyze", *argv],
                          capture_output=True, text=True, timeout=120)


def test_a_fleet_log_without_a_law_gives_tracks_and_events_and_says_what_it_skipped(tmp_path):
    log = tmp_path / "fleet.tlog"
    fleet_tlog(log)
    out = tmp_path / "analysis"
    done = analyze(str(log), "--out", str(out))
    assert done.returncode == 0, done.stdout + done.stderr
    assert NO_LAW_LINE in done.stdout.splitlines(), done.stdout
    assert "Traceback" not in done.stderr, done.stderr
    doc = json.loads((out / "analysis.json").read_text())
    assert doc["vehicles"] == ["mav1", "mav2", "mav3"] and doc["links_from"] is None
    # what needs the law is absent, not a column of nulls, and said so
    assert doc["lambda2_positions"] is None and doc["lambda2_gap"] is None
    assert doc["skipped"]["why"] == NO_LAW_LINE
    assert "spoof_suspected" in doc["skipped"]["event_kinds"]
    # tracks: every vehicle where it flew, mav3 absent while silent
    tracks = pq.read_table(out / "tracks.parquet").to_pydict()
    t = np.array(tracks["t_s"]) - T0

    def row(v: str, at: float) -> int:  # the grid time nearest ``at``
        mine = np.flatnonzero(np.array(tracks["vehicle_id"]) == v)
        return int(mine[np.argmin(np.abs(t[mine] - at))])

    assert set(tracks["vehicle_id"]) == {"mav1", "mav2", "mav3"}
    k = row("mav2", 10.0)
    e, n = east_north(2, t[k] - 0.002)  # the fix in force, sent 2 ms after its tick
    assert tracks["present"][k]
    assert tracks["east_m"][k] == pytest.approx(e, abs=0.15)  # a 0.2 s tick moves 0.1 m
    assert tracks["north_m"][k] == pytest.approx(n, abs=0.05)
    k = row("mav3", 8.0)
    assert not tracks["present"][k] and not np.isfinite(tracks["east_m"][k])
    # events without a law: lost and back, modes, arming, the autopilot's text
    kinds = {(e["kind"], tuple(e["vehicles"])) for e in doc["events"]}
    assert {("vehicle_lost", ("mav3",)), ("vehicle_back", ("mav3",)), ("armed", ("mav1",)),
            ("statustext", ("mav2",))} <= kinds
    assert any(e["kind"] == "mode" and "offboard" in e["detail"].lower() for e in doc["events"])
    lost = next(e["t_s"] - T0 for e in doc["events"] if e["kind"] == "vehicle_lost")
    assert SILENT[0] + 3.0 <= lost <= SILENT[0] + 3.5
    assert not any(e["kind"] in doc["skipped"]["event_kinds"] for e in doc["events"])
    # the files it lists exist; no lambda_2 figure without any lambda_2
    for name in doc["files"]["figures"]:
        assert (out / name).stat().st_size > 0
    assert "lambda2.png" not in doc["files"]["figures"] and not (out / "lambda2.png").exists()
    report = (out / "report.md").read_text()
    assert "**Not computed**" in report and "nan" not in report.lower()
    assert "| mav3 |" in report


def test_the_same_log_with_links_gives_lambda2_and_no_skip_line(tmp_path):
    log = tmp_path / "fleet.tlog"
    fleet_tlog(log)
    done = analyze(str(log), "--links", "same_team=1,30,5", "--out", str(tmp_path / "a"))
    assert done.returncode == 0, done.stdout + done.stderr
    assert NO_LAW_LINE not in done.stdout
    doc = json.loads((tmp_path / "a" / "analysis.json").read_text())
    assert doc["skipped"] is None and doc["links_from"] == "--links"
    assert any(x is not None for x in doc["lambda2_positions"])
    assert "lambda2.png" in doc["files"]["figures"]
