"""MavlinkForward on loopback: telemetry out unchanged, back only frames signed with the team
key (signed by pymavlink itself, not by our codec), every refusal counted, a dead forward
harmless; and the hook in MavlinkTeamLink (relay both ways, tlog tap, exit line)."""

from __future__ import annotations

import socket
import time

import pytest
from pymavlink.dialects.v20 import common as C  # noqa: N812

from groundstation.drill.supervise import free_udp_ports
from groundstation.transport.c2 import C2Spec, GeoOrigin
from groundstation.transport.mavlink_forward import MavlinkForward
from groundstation.transport.mavlink_link import LinkAddressError
from groundstation.transport.mavlink_team import MavlinkTeamLink

KEY, OTHER_KEY = bytes(range(32)), bytes(range(1, 33))
TEAM = (1, 2, 3)


def gcs_socket() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(2.0)
    return s


def packer(key: bytes | None, system_id: int = 255) -> C.MAVLink:
    """pymavlink's own encoder, signing with ``key`` (stamped now) when given."""
    mav = C.MAVLink(None, srcSystem=system_id, srcComponent=190)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.link_id = 0
        mav.signing.timestamp = int((time.time() - 1420070400) * 100_000)
        mav.signing.sign_outgoing = True
    return mav


def disarm(mav: C.MAVLink, target: int) -> bytes:
    msg = C.MAVLink_command_long_message(target, 1, C.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                         0, 0, 0, 0, 0, 0, 0)
    return bytes(msg.pack(mav))


class Rig:
    """A MavlinkForward to one plain UDP socket (the GCS); deliveries are recorded."""

    def __init__(self, key: bytes | None = KEY, extra_urls: tuple[str, ...] = ()) -> None:
        self.gcs = gcs_socket()
        self.delivered: list[tuple[int, bytes]] = []
        url = f"udpout://127.0.0.1:{self.gcs.getsockname()[1]}"
        self.fwd = MavlinkForward([url, *extra_urls], TEAM, key, self._deliver, time.time())
        self.port = self.fwd.ports[0]

    def _deliver(self, system_id: int, frame: bytes) -> bool:
        self.delivered.append((system_id, frame))
        return True

    def judged(self) -> int:
        """Frames back the forward has decided on (relayed, refused, malformed, unrouted)."""
        c = self.port.counters.as_dict()
        return sum(n for name, n in c.items()
                   if name not in ("relayed_out", "unreachable", "send_errors"))

    def send_back(self, datagram: bytes) -> None:
        """The GCS answers the forward's address, then the forward reads until it counted it."""
        before = self.judged()
        self.gcs.sendto(datagram, self.port.local_address)
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            self.fwd.poll()
            if self.judged() > before:
                return
            time.sleep(0.005)

    def close(self) -> None:
        self.fwd.close()
        self.gcs.close()


@pytest.fixture
def rig():
    made: list[Rig] = []

    def make(*args, **kwargs) -> Rig:
        made.append(Rig(*args, **kwargs))
        return made[-1]

    yield make
    for r in made:
        r.close()


def test_every_uav_datagram_goes_out_unchanged_to_every_forward(rig):
    second = gcs_socket()
    try:
        r = rig(extra_urls=(f"udpout://127.0.0.1:{second.getsockname()[1]}",))
        datagrams = [disarm(packer(KEY, system_id=k), 0) for k in (1, 2)] + [b"not even mavlink"]
        for d in datagrams:
            r.fwd.relay_out(d)
        assert [r.gcs.recv(65535) for _ in datagrams] == datagrams
        assert [second.recv(65535) for _ in datagrams] == datagrams
        assert [p.counters.relayed_out for p in r.fwd.ports] == [3, 3]
    finally:
        second.close()


def test_an_unsigned_command_is_refused(rig):
    r = rig()
    r.send_back(disarm(packer(None), 1))
    assert r.delivered == []
    assert r.port.counters.refused_unsigned == 1 and r.port.counters.relayed_back == 0


def test_an_unsigned_heartbeat_is_refused_too(rig):
    r = rig()
    hb = C.MAVLink_heartbeat_message(C.MAV_TYPE_GCS, C.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3)
    r.send_back(bytes(hb.pack(packer(None))))
    assert r.delivered == [] and r.port.counters.refused_unsigned == 1


def test_a_signed_command_goes_to_its_target_with_its_bytes(rig):
    r = rig()
    frame = disarm(packer(KEY), 2)
    r.send_back(frame)
    assert r.delivered == [(2, frame)]
    assert r.port.counters.relayed_back == 1


def test_target_zero_and_untargeted_frames_go_to_every_uav(rig):
    r = rig()
    mav = packer(KEY)
    broadcast = disarm(mav, 0)
    hb = bytes(C.MAVLink_heartbeat_message(C.MAV_TYPE_GCS, 8, 0, 0, 4, 3).pack(mav))
    r.send_back(broadcast)
    r.send_back(hb)
    assert r.delivered == [(k, broadcast) for k in TEAM] + [(k, hb) for k in TEAM]
    assert r.port.counters.relayed_back == 6


def test_a_signed_frame_for_a_stranger_is_unrouted(rig):
    r = rig()
    r.send_back(disarm(packer(KEY), 9))
    assert r.delivered == [] and r.port.counters.unrouted == 1


def test_bad_signatures_and_replays_are_refused(rig):
    r = rig()
    r.send_back(disarm(packer(OTHER_KEY), 1))  # another key
    good = disarm(packer(KEY), 1)
    tampered = good[:-1] + bytes([good[-1] ^ 0xFF])  # last byte of the signature
    r.send_back(tampered)
    r.send_back(good)
    r.send_back(good)  # the same timestamp again: a replay
    assert r.delivered == [(1, good)]
    assert r.port.counters.refused_bad_signature == 2
    assert r.port.counters.refused_replayed == 1


def test_a_second_ground_station_a_little_behind_the_first_is_relayed(rig):
    r = rig()
    first = packer(KEY)
    first.signing.timestamp += 100  # 1 ms ahead of the second client's clock
    second = packer(KEY, system_id=250)
    ahead, behind = disarm(first, 1), disarm(second, 1)
    r.send_back(ahead)
    r.send_back(behind)  # a stream of its own: within the minute MAVLink allows
    r.send_back(behind)  # and once accepted, the same stamp again is a replay
    assert r.delivered == [(1, ahead), (1, behind)]
    assert r.port.counters.refused_replayed == 1 and r.port.counters.refused_bad_signature == 0


def test_a_new_gcs_stream_a_minute_behind_is_a_replay(rig):
    r = rig()
    old = packer(KEY, system_id=250)
    old.signing.timestamp -= 61 * 100_000  # recorded off the air over a minute ago
    r.send_back(disarm(old, 1))
    assert r.delivered == [] and r.port.counters.refused_replayed == 1


@pytest.mark.parametrize("source", TEAM)
def test_the_teams_own_frames_reflected_are_refused_even_when_signed(rig, source):
    r = rig()
    hb = C.MAVLink_heartbeat_message(C.MAV_TYPE_QUADROTOR, C.MAV_AUTOPILOT_PX4, 0, 0, 4, 3)
    mav = packer(KEY, system_id=source)  # exactly what a UAV of the team signs and sends
    r.send_back(bytes(hb.pack(mav)))  # its telemetry echoed back
    r.send_back(disarm(mav, 1))  # a command claiming to come from a vehicle
    r.send_back(disarm(packer(None, system_id=source), 0))  # unsigned as well
    assert r.delivered == []
    c = r.port.counters
    assert c.refused_reflected == 3 and c.relayed_back == c.refused_unsigned == 0
    assert c.refused_bad_signature == c.refused_replayed == 0
    frame = disarm(packer(KEY), 1)  # the ground station's own command still goes through
    r.send_back(frame)
    assert r.delivered == [(1, frame)]


def test_reflected_frames_do_not_move_the_forwards_stamps(rig):
    r = rig()
    gcs = packer(KEY)
    ahead = packer(KEY, system_id=2)
    ahead.signing.timestamp = gcs.signing.timestamp + 30 * 100_000  # a vehicle 30 s ahead
    r.send_back(disarm(ahead, 1))
    frame = disarm(gcs, 1)  # a new GCS stream stamped now: newer than all that was accepted
    r.send_back(frame)
    assert r.delivered == [(1, frame)] and r.port.counters.refused_reflected == 1


def test_malformed_bytes_are_counted(rig):
    r = rig()
    good = disarm(packer(KEY), 1)
    bad_crc = good[:10] + bytes([good[10] ^ 0x01]) + good[11:]  # a payload byte: CRC fails
    r.send_back(b"\x00\x01garbage")
    r.send_back(bad_crc)
    r.send_back(good[:15])  # cut short
    assert r.delivered == [] and r.port.counters.malformed == 3


def test_an_unsigned_team_relays_nothing_back(rig):
    r = rig(key=None)
    r.send_back(disarm(packer(KEY), 1))
    r.send_back(disarm(packer(None), 1))
    assert r.delivered == [] and r.port.counters.refused_unsigned == 2


def test_a_dead_forward_is_counted_and_the_live_one_still_served(rig):
    dead = gcs_socket()
    dead_port = dead.getsockname()[1]
    dead.close()  # nobody listens there: the kernel answers ICMP port unreachable
    r = rig(extra_urls=(f"udpout://127.0.0.1:{dead_port}",))
    gone = r.fwd.ports[1]
    deadline = time.monotonic() + 2.0
    sent = 0
    while gone.counters.unreachable == 0 and time.monotonic() < deadline:
        r.fwd.relay_out(b"telemetry")
        sent += 1
        time.sleep(0.01)
        r.fwd.poll()
    assert gone.counters.unreachable >= 1
    assert [r.gcs.recv(65535) for _ in range(sent)] == [b"telemetry"] * sent
    frame = disarm(packer(KEY), 3)
    r.send_back(frame)
    assert r.delivered == [(3, frame)]


def test_a_forward_must_be_udpout():
    with pytest.raises(LinkAddressError, match="--mavlink-out must be udpout://HOST:PORT"):
        MavlinkForward(["udpin://127.0.0.1:14550"], TEAM, KEY, lambda *_: True, time.time())


def test_the_team_link_relays_both_ways_taps_and_reports(capsys):
    base = free_udp_ports(2)
    gcs = gcs_socket()
    url = f"udpout://127.0.0.1:{gcs.getsockname()[1]}"
    tapped: list[tuple[str, str, bytes]] = []
    spec = C2Spec(team="uav", transport="mavlink", vehicle_ids=("uav1", "uav2"),
                  mission_vehicle_ids=("uav1", "uav2"), origin=GeoOrigin(47.4, 8.5, 488.0),
                  address=f"udpin://127.0.0.1:{base}", signing_key=KEY, forward=(url,),
                  tap=lambda v, d, b: tapped.append((v, d, b)))
    link = MavlinkTeamLink(spec)
    uav2 = gcs_socket()  # a vehicle: sends to base + 1 like uav2
    link.start()
    try:
        hb = C.MAVLink_heartbeat_message(C.MAV_TYPE_QUADROTOR, C.MAV_AUTOPILOT_PX4, 0, 0, 4, 3)
        telemetry = bytes(hb.pack(packer(KEY, system_id=2)))
        uav2.sendto(telemetry, ("127.0.0.1", base + 1))
        out, reply_to = gcs.recvfrom(65535)
        assert out == telemetry
        command = disarm(packer(KEY), 2)
        gcs.sendto(command, reply_to)
        seen = []
        while command not in seen:  # the planner's own heartbeats come here too
            seen.append(uav2.recv(65535))
        deadline = time.monotonic() + 2.0  # the tap is written just after the send
        while ("uav2", "tx", command) not in tapped and time.monotonic() < deadline:
            time.sleep(0.01)
        assert ("uav2", "rx", telemetry) in tapped and ("uav2", "tx", command) in tapped
        gcs.sendto(disarm(packer(None), 2), reply_to)
        gcs.sendto(disarm(packer(None), 1), reply_to)
        deadline = time.monotonic() + 2.0
        while link._forward.ports[0].counters.refused_unsigned < 2 and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        link.close()
        link.close()
        uav2.close()
        gcs.close()
    lines = [ln for ln in capsys.readouterr().out.splitlines() if "forward" in ln]
    assert lines == [f"uav planner: forward {url}: relayed_out=1 relayed_back=1 "
                     "refused_unsigned=2 refused_reflected=0 refused_bad_signature=0 "
                     "refused_replayed=0 malformed=0 unrouted=0 unreachable=0 send_errors=0"]
