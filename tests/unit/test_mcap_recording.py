"""McapRecorder without a network: classification, concurrent writers, raw payloads, read-back."""

from __future__ import annotations

import json
import threading
from pathlib import Path

import pytest
from mcap.reader import make_reader

from groundstation.protocol.payload import encode
from groundstation.protocol.picture import PictureTrack
from groundstation.protocol.swarm import Command, Setpoint
from groundstation.recording import (
    RAW_ENCODING,
    UNKNOWN_JSON_SCHEMA,
    McapRecorder,
    RecordingError,
    classify,
)


def read(path: Path):
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        return reader.get_summary(), list(reader.iter_messages())


def test_classify_by_key_and_payload():
    assert classify("swarm/ugv/ugv1/setpoint", encode(Setpoint((1, 2, 0), 0.0)))[0] == \
        "groundstation.Setpoint"
    assert classify("swarm/ugv/ugv1/cmd", b'{"v": 1, "kind": "cmd", "command": "fly"}')[0] == \
        UNKNOWN_JSON_SCHEMA  # a Command that does not decode is not labelled Command
    track = PictureTrack("uav", "uav1", 1.0, (0, 0, 3), {"ugv1": 0.5}, "hold", True, True, 0.0)
    name, schema = classify("picture/uav/track/uav1", encode(track))
    assert name == "groundstation.PictureTrack" and schema["additionalProperties"] is False
    assert set(schema["required"]) >= {"position_enu_m", "neighbours", "healthy"}
    assert classify("picture/uav/track/uav1", b'{"v": 1, "kind": "track", "x": 1}')[0] == \
        UNKNOWN_JSON_SCHEMA
    assert classify("picture/x", b'{"v": 1}')[0] == UNKNOWN_JSON_SCHEMA
    assert classify("sim/truth/uav1", b"\xff\x00") == ("", None)
    assert classify("sim/truth/uav1", b"[1, 2]") == ("", None)


def test_concurrent_record_calls_all_land_in_order_per_channel(tmp_path: Path):
    path = tmp_path / "many.mcap"
    ticks = iter(range(10**9, 10**9 + 10**6))
    lock = threading.Lock()

    def clock_ns() -> int:
        with lock:
            return next(ticks)

    rec = McapRecorder(path, None, clock_ns=clock_ns)
    payload = encode(Command("arm", 0.0))

    def burst(k: int) -> None:
        for _ in range(200):
            rec.record(f"swarm/ugv/ugv{k}/cmd", payload)

    threads = [threading.Thread(target=burst, args=(k,)) for k in range(1, 5)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    rec.record("sim/junk", b"\x00\x01binary", log_time_ns=5, publish_time_ns=4)
    rec.close()
    rec.close()
    rec.record("swarm/late", payload)
    assert rec.counts == {"groundstation.Command": 800, "raw": 1}
    assert rec.dropped == {"after close": 1}

    summary, messages = read(path)
    assert summary.statistics.message_count == 801
    by_topic: dict[str, list] = {}
    for schema, channel, message in messages:
        by_topic.setdefault(channel.topic, []).append((schema, channel, message))
    assert sorted(by_topic) == ["sim/junk"] + [f"swarm/ugv/ugv{k}/cmd" for k in range(1, 5)]
    for k in range(1, 5):
        rows = by_topic[f"swarm/ugv/ugv{k}/cmd"]
        assert len(rows) == 200
        assert [m.sequence for _, _, m in rows] == list(range(200))
        schema, channel, message = rows[0]
        assert schema.name == "groundstation.Command" and schema.encoding == "jsonschema"
        assert json.loads(schema.data)["properties"]["command"]["enum"][0] == "arm"
        assert channel.message_encoding == "json"
        assert json.loads(message.data) == {"v": 1, "kind": "cmd", "command": "arm", "t_s": 0.0}
        assert message.publish_time == message.log_time >= 10**9
    (schema, channel, message), = by_topic["sim/junk"]
    assert schema is None and channel.message_encoding == RAW_ENCODING
    assert (message.data, message.log_time, message.publish_time) == (b"\x00\x01binary", 5, 4)


def test_oversized_and_unwritable(tmp_path: Path):
    with McapRecorder(tmp_path / "big.mcap") as rec:
        rec.record("sim/huge", b"{" + b" " * (2 << 20) + b"}")
    assert rec.dropped == {"too large": 1} and not rec.counts
    with pytest.raises(RecordingError, match="cannot create"):
        McapRecorder(tmp_path / "missing" / "x.mcap")
