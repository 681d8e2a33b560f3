"""The MAVLink UDP link on loopback: address strings, udpout -> udpin, replies, the team link's tap."""

from __future__ import annotations

import time

import pytest

from groundstation.transport.mavlink_link import LinkAddressError, UdpLink, parse_address

pytestmark = pytest.mark.integration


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
        batches: list[list[bytes]] = []
        deadline = time.monotonic() + 10
        while sum(map(len, batches)) < 20:  # every datagram, read at most 5 a call
            assert time.monotonic() < deadline, batches
            if got := server.receive(limit=5):
                batches.append(got)
            else:
                time.sleep(0.005)
        assert all(len(b) <= 5 for b in batches) and len(batches) >= 4, batches
        assert [d for b in batches for d in b] == [bytes([i]) for i in range(20)]


def test_team_link_taps_every_datagram_both_ways_and_keeps_to_its_clocks():
    """MavlinkTeamLink hands each raw datagram, in and out, to the spec's tap, stamps
    tracks on the injected monotonic clock and signs with the injected Unix clock."""
    from groundstation.drill.supervise import free_udp_ports
    from groundstation.protocol import mavlink_codec as mc
    from groundstation.transport.c2 import C2Spec, GeoOrigin, open_team_link

    key = bytes(range(32))
    unix_s = 1.8e9
    mono = [500.0]
    tapped: list[tuple[str, str, bytes]] = []
    base = free_udp_ports(1)
    spec = C2Spec(team="uav", transport="mavlink", vehicle_ids=("uav1",),
                  mission_vehicle_ids=("uav1", "ugv1"), origin=GeoOrigin(47.4, 8.5, 488.0),
                  address=f"udpin://127.0.0.1:{base}", signing_key=key, clock=lambda: mono[0],
                  unix=lambda: unix_s, tap=lambda *a: tapped.append(a))
    link = open_team_link("pymavlink", spec)
    link.start()
    try:
        with UdpLink(f"udpout://127.0.0.1:{base}") as uav:
            vehicle = mc.MavlinkCodec(1, 1, key=key, timestamp=mc.signing_timestamp(unix_s - 5))
            position = vehicle.encode(mc.local_position_ned(1000, (1.0, 2.0, 3.0), (0, 0, 0)),
                                      unix_s - 5)
            hb = vehicle.encode(vehicle.build("HEARTBEAT", type=2, autopilot=12, base_mode=0,
                                              custom_mode=0, system_status=3,
                                              mavlink_version=3), unix_s - 5)
            assert uav.send(position + hb)  # two frames in one datagram, as simulators batch
            track = wait_for(lambda: link.tracks().get("uav1"))
            assert track.position_enu_m == pytest.approx((1.0, 2.0, 3.0), abs=1e-4)
            assert track.received_s == 500.0  # the injected clock, not time.monotonic()
            assert ("uav1", "rx", position + hb) in tapped
            mono[0] += 2.0  # a second passes on the link's clock: its GCS heartbeat is due
            sent = wait_for(lambda: uav.receive())

            def tx() -> list[bytes]:
                return [d for v, direction, d in list(tapped) if direction == "tx"]

            # the link taps a frame once it is sent: it may reach the vehicle first
            wait_for(lambda: all(d in tx() for d in sent))  # the tap saw exactly what was sent
            [r, *_] = vehicle.parse(sent[0])
            assert r.name == "HEARTBEAT" and r.system_id == 255 and r.signed
            stamp = int.from_bytes(sent[0][-12:-6], "little")  # signature: link, stamp, sig
            assert stamp >= (int(unix_s) - 1_420_070_400) * 100_000  # the injected Unix clock
            assert stamp < (int(unix_s) + 60 - 1_420_070_400) * 100_000
    finally:
        link.close()
    assert {v for v, _, _ in tapped} == {"uav1"}


def wait_for(get, timeout_s: float = 10.0):
    deadline = time.monotonic() + timeout_s
    while not (got := get()):
        assert time.monotonic() < deadline, f"nothing within {timeout_s} s"
        time.sleep(0.02)
    return got


def test_a_signing_team_applies_no_unsigned_heartbeat():
    """With signing on, an unsigned HEARTBEAT of a team's system id (anyone can send one)
    neither keeps the vehicle alive nor changes its armed state or mode."""
    from groundstation.drill.supervise import free_udp_ports
    from groundstation.protocol import mavlink_codec as mc
    from groundstation.transport.c2 import C2Spec, GeoOrigin, open_team_link

    key, unix_s, mono = bytes(range(32)), 1.8e9, [500.0]
    base = free_udp_ports(1)
    spec = C2Spec(team="uav", transport="mavlink", vehicle_ids=("uav1",),
                  mission_vehicle_ids=("uav1", "ugv1"), origin=GeoOrigin(47.4, 8.5, 488.0),
                  address=f"udpin://127.0.0.1:{base}", signing_key=key, clock=lambda: mono[0],
                  unix=lambda: unix_s)
    link = open_team_link("pymavlink", spec)
    link.start()

    def heartbeat(codec: mc.MavlinkCodec, armed: bool) -> bytes:
        return codec.encode(codec.build(
            "HEARTBEAT", type=2, autopilot=12, system_status=3, mavlink_version=3,
            base_mode=(mc.C.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
            | mc.C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            custom_mode=mc.px4_custom_mode("OFFBOARD") if armed else 0), unix_s - 5)

    try:
        with UdpLink(f"udpout://127.0.0.1:{base}") as uav:
            vehicle = mc.MavlinkCodec(1, 1, key=key, timestamp=mc.signing_timestamp(unix_s - 5))
            uav.send(vehicle.encode(mc.local_position_ned(1000, (1.0, 2.0, 3.0), (0, 0, 0)),
                                    unix_s - 5) + heartbeat(vehicle, armed=False))
            before = wait_for(lambda: link.tracks().get("uav1"))
            assert not before.armed and before.received_s == 500.0
            mono[0] = 530.0  # 30 s later, from someone without the key
            stranger = mc.MavlinkCodec(1, 1)
            unsigned_position = stranger.encode(
                mc.local_position_ned(2000, (9.0, 9.0, 3.0), (0, 0, 0)), unix_s)
            uav.send(heartbeat(stranger, armed=True) + unsigned_position)
            # the codec refuses the unsigned position after the heartbeat before it: once it
            # has, both were read
            codec = link._v["uav1"].codec  # noqa: SLF001 - the test reads the link's counters
            wait_for(lambda: codec.counters.rejected_unsigned >= 1)
            after = link.tracks()["uav1"]
            assert not after.armed and after.mode == before.mode
            assert after.received_s == 500.0  # not kept alive by the stranger
            assert after.position_enu_m == before.position_enu_m
    finally:
        link.close()
