"""The MAVLink UDP link on loopback: address strings, udpout -> udpin, replies to the peer."""

from __future__ import annotations

import time

import pytest

from groundstation.transport.mavlink_link import LinkAddressError, UdpLink, parse_address


def receive(link: UdpLink, timeout_s: float = 2.0) -> list[bytes]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        got = link.receive()
        if got:
            return got
        time.sleep(0.005)
    return []


def test_parse_address():
    a = parse_address("udpout://127.0.0.1:14540")
    assert (a.mode, a.host, a.port) == ("udpout", "127.0.0.1", 14540)
    assert str(a.with_port(14541)) == "udpout://127.0.0.1:14541"
    for bad in ("udp://127.0.0.1:1", "udpin://127.0.0.1", "udpin://:5", "udpout://0.0.0.0:5",
                "udpin://127.0.0.1:70000", "127.0.0.1:5"):
        with pytest.raises(LinkAddressError):
            parse_address(bad)


def test_udpout_to_udpin_and_reply():
    with UdpLink("udpin://127.0.0.1:0") as server:
        port = server.local_address[1]
        assert server.send(b"nobody yet") is False  # no peer until someone talks
        with UdpLink(f"udpout://127.0.0.1:{port}") as client:
            assert client.send(b"hello") and client.send(b"world")
            got = receive(server)
            got += receive(server, 0.2) if len(got) < 2 else []
            assert got == [b"hello", b"world"]
            assert server.peer == client.local_address
            assert server.send(b"reply")
            assert receive(client) == [b"reply"]


def test_receive_is_bounded():
    with UdpLink("udpin://127.0.0.1:0") as server, \
            UdpLink(f"udpout://127.0.0.1:{server.local_address[1]}") as client:
        for i in range(20):
            client.send(bytes([i]))
        time.sleep(0.1)
        assert len(server.receive(limit=5)) == 5
        assert len(server.receive()) == 15
