"""Sessions in client mode reach each other through a router (zenohd's role)."""

import json
import time

import pytest
import zenoh

from groundstation.drill.supervise import free_tcp_port
from groundstation.transport.zenoh_link import ZenohLinkError, open_session

pytestmark = pytest.mark.integration


def test_clients_talk_through_a_router():
    port = free_tcp_port()
    cfg = zenoh.Config()
    cfg.insert_json5("mode", '"router"')
    cfg.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    router = zenoh.open(cfg)
    a = open_session(connect=[f"tcp/127.0.0.1:{port}"], mode="client")
    b = open_session(connect=[f"tcp/127.0.0.1:{port}"], mode="client")
    try:
        got: list[bytes] = []
        sub = b.declare_subscriber("picture/**", lambda s: got.append(s.payload.to_bytes()))
        deadline = time.monotonic() + 5
        while not got and time.monotonic() < deadline:
            a.put("picture/uav/track/uav1", b"{}")
            time.sleep(0.05)
        assert got and got[0] == b"{}"
        sub.undeclare()
    finally:
        for s in (a, b, router):
            s.close()


def test_client_mode_needs_a_router():
    with pytest.raises(ZenohLinkError, match="needs a router"):
        open_session(mode="client")
