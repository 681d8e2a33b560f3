"""`groundstation analyze` on a real fleet's log: PX4-like vehicles that send no neighbour
table, no mission file, the link law from --links and the frame from the first
HOME_POSITION. The tlog is written in the test with the project's codec from known
trajectories; lambda_2 is computed here from those trajectories, independently."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
from proc_helpers import console_script

from groundstation.mission import Origin
from groundstation.protocol import mavlink_codec as mc
from groundstation.protocol.mavlink_codec import C, MavlinkCodec
from groundstation.protocol.tlog import record_stamp

pytestmark = pytest.mark.integration

T0 = 1_800_000_000.0
HOME = (47.3977, 8.5456, 488.0)
ORIGIN = Origin(*HOME)
#: Three vehicles: 1 and 2 parked 2 m apart, 3 drives from 1 m to 4 m east of 2.
LAW = (1.0, 3.0, 5.0)  # rho1, rho2, alpha


def position(sid: int, t: float) -> np.ndarray:
    return {1: np.array([0.0, 0.0, 10.0]), 2: np.array([2.0, 0.0, 10.0]),
            3: np.array([3.0 + 0.3 * t, 0.0, 10.0])}[sid]


def law(d: float) -> float:
    r1, r2, a = LAW
    return 1.0 if d < r1 else float(np.exp(-a * (d - r1) / (r2 - r1))) if d <= r2 else 0.0


def lambda2(t: float) -> float:
    x = [position(s, t) for s in (1, 2, 3)]
    w = np.array([[0.0 if i == j else law(float(np.linalg.norm(x[i] - x[j])))
                   for j in range(3)] for i in range(3)])
    return float(np.linalg.eigvalsh(np.diag(w.sum(axis=1)) - w)[1])


def fleet_tlog(path: Path, seconds: int = 10) -> None:
    codecs = {s: MavlinkCodec(s, 1) for s in (1, 2, 3)}
    out = bytearray()

    def add(t: float, sid: int, msg) -> None:
        out.extend(record_stamp(T0 + t) + codecs[sid].encode(msg))

    add(0.0, 1, C.MAVLink_home_position_message(
        int(HOME[0] * 1e7), int(HOME[1] * 1e7), int(HOME[2] * 1e3), 0, 0, 0, [1, 0, 0, 0],
        0, 0, 0, 0))
    for tick in range(seconds * 10):
        t = tick / 10
        for sid in (1, 2, 3):
            if tick % 10 == 0:
                add(t, sid, C.MAVLink_heartbeat_message(
                    C.MAV_TYPE_QUADROTOR, C.MAV_AUTOPILOT_PX4,
                    C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4 << 16 | 3 << 24,
                    C.MAV_STATE_ACTIVE, 3))
            add(t + 0.001 * sid, sid, mc.global_position_int(tick * 100, position(sid, t),
                                                             (0.0, 0.0, 0.0), ORIGIN))
    path.write_bytes(bytes(out))


def test_a_fleet_without_tables_or_mission_gives_tracks_and_lambda2_from_positions(tmp_path):
    log = tmp_path / "fleet.tlog"
    fleet_tlog(log)
    out = tmp_path / "analysis"
    done = subprocess.run([console_script("groundstation"), "analyze", str(log), "--links",
                           "same_team=" + ",".join(map(str, LAW)), "--out", str(out)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    doc = json.loads((out / "analysis.json").read_text())
    assert doc["vehicles"] == ["mav1", "mav2", "mav3"] and doc["time_base"] == "unix"
    assert all(x is None for x in doc["lambda2_measured"])  # no tables: positions only
    assert not any(e["kind"] in ("link_lost", "node_isolated", "spoof_suspected")
                   for e in doc["events"])
    t = np.array(doc["t_s"]) - T0
    got = np.array([np.nan if x is None else x for x in doc["lambda2_positions"]])
    inside = (t >= 0.5) & (t <= 9.5)
    # each grid time holds the latest fix at or before it: mav3's is stamped 3 ms after its tick
    held = np.floor((t[inside] - 0.003) * 10 + 1e-9) / 10
    expected = np.array([lambda2(s) for s in held])
    assert got[inside] == pytest.approx(expected, abs=1e-3)
    assert not any(v["has_tables"] for v in doc["summary"].values())
    assert "No vehicle logged a neighbour table" in (out / "report.md").read_text()
