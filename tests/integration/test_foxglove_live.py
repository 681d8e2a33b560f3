"""A short drill with ``--foxglove`` on a free port, watched by a Foxglove WebSocket client:
the advertised channels, at least one scene, location fix and lambda_2 per wall second; the
drill exits 0 and its drill.mcap holds the scene, every channel validating."""

from __future__ import annotations

import base64
import json
import os
import re
import signal
import struct
import subprocess
import threading
import time
from collections import Counter
from pathlib import Path

import pytest
from mcap_schemas import decode_proto, validate_mcap
from proc_helpers import console_script
from websockets.sync.client import connect

pytestmark = [pytest.mark.integration, pytest.mark.xdist_group("drills")]

ROOT = Path(__file__).resolve().parents[2]
CASE = ROOT / "missions" / "paper_case_study.toml"
#: Subprotocols of the Foxglove WebSocket protocol the SDK's server accepts.
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
WINDOWS_S = 4  # wall seconds counted
#: Message Data (spec): opcode 0x01, uint32 LE subscription id, uint64 LE log time, payload.
MESSAGE_DATA = 0x01
HEAD = struct.Struct("<BIQ")


@pytest.fixture
def drill(tmp_path):
    out = tmp_path / "drill"
    argv = [console_script("groundstation"), "drill", str(CASE), "--speedup", "5", "--updates",
            "4", "--foxglove", "127.0.0.1:0", "--out", str(out), "--no-team-optimal",
            "--attack", "none"]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True)
    reader.start()
    yield proc, lines, out
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)
    try:  # children left behind: their groups, by pid
        procs = json.loads((out / "processes.json").read_text())
    except (OSError, ValueError):
        procs = []
    for p in procs:
        try:
            os.killpg(p["pid"], signal.SIGKILL)
        except (ProcessLookupError, PermissionError, KeyError, TypeError):
            pass


def _url(proc, lines: list[str], timeout_s: float = 60.0) -> str:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for line in list(lines):
            m = re.search(r"foxglove: (ws://127\.0\.0\.1:\d+)", line)
            if m:
                return m.group(1)
        assert proc.poll() is None, "".join(lines)
        time.sleep(0.05)
    raise AssertionError("the drill printed no foxglove URL:\n" + "".join(lines))


def test_live_view_streams_scene_location_and_lambda2_every_second(drill):
    proc, lines, out = drill
    url = _url(proc, lines)
    channels: dict[int, dict] = {}
    subs: dict[int, str] = {}
    per_window: Counter[tuple[int, str]] = Counter()
    wanted = ("/scene", "/lambda2", "/location/uav1", "/location/ugv6")
    scene_sample = None
    with connect(url, subprotocols=SUBPROTOCOLS, max_size=None, open_timeout=20) as ws:
        assert ws.subprotocol in SUBPROTOCOLS
        deadline = time.monotonic() + 90
        t0 = None
        while True:
            assert time.monotonic() < deadline, (sorted(c["topic"] for c in channels.values()),
                                                 "".join(lines))
            frame = ws.recv(timeout=30)
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg["op"] == "advertise":
                    fresh = []
                    for ch in msg["channels"]:
                        channels[ch["id"]] = ch
                        if ch["topic"] in wanted:
                            subs[len(subs) + 1] = ch["topic"]
                            fresh.append({"id": len(subs), "channelId": ch["id"]})
                    if fresh:
                        ws.send(json.dumps({"op": "subscribe", "subscriptions": fresh}))
                    if len(subs) == len(wanted) and t0 is None:
                        t0 = time.monotonic() + 1.0  # let a frame pass, then count
                continue
            if frame[0] != MESSAGE_DATA:
                continue
            _, sub_id, log_ns = HEAD.unpack_from(frame)
            topic = subs[sub_id]
            if topic == "/scene" and scene_sample is None:
                scene_sample = frame[HEAD.size:]
            now = time.monotonic()
            if t0 is not None and now >= t0:
                window = int(now - t0)
                if window >= WINDOWS_S:
                    break
                per_window[(window, topic)] += 1
    by_topic = {c["topic"]: c for c in channels.values()}
    assert by_topic["/scene"]["schemaName"] == "foxglove.SceneUpdate"
    assert by_topic["/scene"]["encoding"] == "protobuf"
    assert by_topic["/location/uav1"]["schemaName"] == "foxglove.LocationFix"
    assert by_topic["/lambda2"]["encoding"] == "json"
    assert {"/tf", "/log"} <= set(by_topic)
    for w in range(WINDOWS_S):
        for topic in wanted:
            assert per_window[(w, topic)] >= 1, (w, topic, per_window)
    scene_ch = by_topic["/scene"]
    fds = base64.b64decode(scene_ch["schema"]) if scene_ch.get("schemaEncoding") == "protobuf" \
        else scene_ch["schema"].encode()
    scene = decode_proto("foxglove.SceneUpdate", fds, scene_sample)
    assert any(e.id == "links" for e in scene.entities)

    proc.wait(timeout=120)
    assert proc.returncode == 0, "".join(lines)
    counts = validate_mcap(out / "drill.mcap")
    assert counts["/scene"] >= 10 and counts["/lambda2"] >= 10
    assert counts["/location/uav1"] >= 1 and any(t.startswith("sim/truth/") for t in counts)
