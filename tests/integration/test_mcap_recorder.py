"""McapRecorder on a real Zenoh session records another session's puts (loopback)."""

from __future__ import annotations

import json
import time
from collections import Counter
from pathlib import Path

import pytest
from mcap.reader import make_reader

from groundstation.protocol.payload import encode
from groundstation.protocol.picture import PictureTrack, PlanRecord
from groundstation.protocol.sim import AdversaryReport, Beacon, GnssSpoof, Jam, Truth
from groundstation.protocol.swarm import Command, Setpoint, VehicleState
from groundstation.recording import McapRecorder
from groundstation.transport.zenoh_link import listen_locators, open_session

pytestmark = [pytest.mark.integration, pytest.mark.timeout(60)]

STATE = VehicleState("ugv1", "ugv", 1.5, (1.0, 2.0, 0.0), 47.0, 8.0, 488.0, (0.1, 0.0, 0.0),
                     6, 18, 0.7, {"ugv2": 0.8}, "offboard", True, 0)
PUTS = [
    ("swarm/ugv/ugv1/state", encode(STATE), "groundstation.VehicleState"),
    ("swarm/ugv/ugv1/setpoint", encode(Setpoint((1.0, 2.0, 0.0), 2.0)), "groundstation.Setpoint"),
    ("swarm/ugv/ugv1/cmd", encode(Command("offboard", 2.0)), "groundstation.Command"),
    ("sim/truth/ugv1", encode(Truth("ugv1", "ugv", 2.0, (1.0, 2.0, 0.0), (0.0, 0.0, 0.0))),
     "groundstation.Truth"),
    ("sim/beacon/ugv1", encode(Beacon("ugv1", "ugv", 2.0, (1.0, 2.0, 0.0))),
     "groundstation.Beacon"),
    ("sim/jam/jammer1", encode(Jam((("uav1", "ugv2"),), (), 9.0, 2.0)), "groundstation.Jam"),
    ("sim/gnss/ugv2", encode(GnssSpoof("ugv2", "spoofer", -80.0, (3.0, 3.0, 0.0), None, 2.0)),
     "groundstation.GnssSpoof"),
    ("picture/uav/track/uav1", encode(PictureTrack("uav", "uav1", 2.0, (1.0, 2.0, 3.0),
                                                   {"ugv1": 0.6}, "offboard", True, True, 0.1)),
     "groundstation.PictureTrack"),
    ("picture/uav/plan", encode(PlanRecord("uav", 3, 4.0, 1.0, 1.1, 0.9, "moved", "", 10.0, 8.0,
                                           20.0, {"uav1": (1.0, 2.0, 3.0)}, (), ())),
     "groundstation.PlanRecord"),
    ("picture/ugv/plan", json.dumps({"v": 1, "kind": "plan", "k": 3}).encode(),
     "groundstation.UnknownJson"),
    ("swarm/ugv/ugv2/state", b'{"v": 1, "kind": "state"}', "groundstation.UnknownJson"),
    ("sim/truth/ugv3", b"\x00not json", None),
]
#: The probe that waits for the routes: of a schema none of PUTS has, so probes still in
#: flight when PUTS go out are told apart by the recorder's per-schema counts.
PROBE = ("sim/adversary/probe", encode(AdversaryReport("probe", "jam_link", ("ugv1", "ugv2"),
                                                       True, 0.0, 0.0, None, "link", {})),
         "groundstation.AdversaryReport")


def test_records_every_key_expression_with_schemas(tmp_path: Path):
    path = tmp_path / "drill.mcap"
    rec_session = open_session()
    pub_session = open_session(connect=listen_locators(rec_session))
    try:
        t_start = time.time_ns()
        recorder = McapRecorder(path, rec_session)
        try:
            deadline = time.monotonic() + 10
            while not recorder.counts[PROBE[2]]:  # until the routes exist both ways
                pub_session.put(PROBE[0], PROBE[1])
                assert time.monotonic() < deadline, "recorder never heard the probe"
                time.sleep(0.05)
            assert set(recorder.counts) == {PROBE[2]}, recorder.counts
            for key, payload, _ in PUTS:
                pub_session.put(key, payload)
            pub_session.put("other/topic", b'{"v": 1}')  # outside the key expressions
            wanted = Counter(name or "raw" for _, _, name in PUTS)
            deadline = time.monotonic() + 10
            while any(recorder.counts[name] < n for name, n in wanted.items()):
                assert time.monotonic() < deadline, dict(recorder.counts)
                time.sleep(0.02)
        finally:
            recorder.close()
        t_end = time.time_ns()
    finally:
        pub_session.close()
        rec_session.close()

    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        rows = [(s, c, m) for s, c, m in reader.iter_messages() if c.topic != PROBE[0]]
        metadata = list(reader.iter_metadata())
    by_topic = {c.topic: (s, c, m) for s, c, m in rows}
    assert len(rows) == len(by_topic) == len(PUTS)
    assert set(by_topic) == {key for key, _, _ in PUTS}
    for key, payload, schema_name in PUTS:
        schema, channel, message = by_topic[key]
        assert t_start <= message.log_time <= t_end
        assert message.publish_time > 0
        assert message.data == payload
        if schema_name is None:
            assert schema is None and channel.message_encoding == "application/octet-stream"
            continue
        assert schema.name == schema_name and schema.encoding == "jsonschema"
        assert channel.message_encoding == "json"
        assert json.loads(message.data) == json.loads(payload)
        assert json.loads(schema.data)["type"] == "object"
    assert metadata[0].name == "zenoh"
    assert metadata[0].metadata["key_exprs"] == "swarm/** picture/** sim/**"
