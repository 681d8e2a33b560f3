"""A drill with ``--foxglove`` on a free port, watched by a Foxglove WebSocket client while
it plays (the calm drill of conftest.py): the advertised channels and a stream of scenes,
location fixes and lambda_2; the drill exits 0 and its drill.mcap holds the scene, every
channel validating."""

from __future__ import annotations

import base64

import pytest
from foxglove_watch import FOXGLOVE_PER_TOPIC, FOXGLOVE_TOPICS, SUBPROTOCOLS
from mcap_schemas import decode_proto, validate_mcap

pytestmark = [pytest.mark.integration, pytest.mark.drill, pytest.mark.xdist_group("drills")]


def test_live_view_streams_scene_location_and_lambda2(calm_drill):
    watch = calm_drill.watch
    watch.join()
    assert watch.subprotocol in SUBPROTOCOLS
    by_topic = {c["topic"]: c for c in watch.channels.values()}
    assert by_topic["/scene"]["schemaName"] == "foxglove.SceneUpdate"
    assert by_topic["/scene"]["encoding"] == "protobuf"
    assert by_topic["/location/uav1"]["schemaName"] == "foxglove.LocationFix"
    assert by_topic["/lambda2"]["encoding"] == "json"
    assert {"/tf", "/log"} <= set(by_topic)
    # a live stream: every watched topic kept coming, each message newer than the last
    for topic in FOXGLOVE_TOPICS:
        stamps = watch.log_ns[topic]
        assert len(stamps) >= FOXGLOVE_PER_TOPIC, (topic, stamps)
        assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps), (topic, stamps)
    scene_ch = by_topic["/scene"]
    fds = base64.b64decode(scene_ch["schema"]) if scene_ch.get("schemaEncoding") == "protobuf" \
        else scene_ch["schema"].encode()
    scene = decode_proto("foxglove.SceneUpdate", fds, watch.first["/scene"])
    assert any(e.id == "links" for e in scene.entities)

    assert calm_drill.code == 0, calm_drill.text
    counts = validate_mcap(calm_drill.out / "drill.mcap")
    assert counts["/scene"] >= 10 and counts["/lambda2"] >= 10
    assert counts["/location/uav1"] >= 1 and any(t.startswith("sim/truth/") for t in counts)
