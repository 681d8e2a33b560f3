"""MavlinkCodec(wanted=...): frames of other ids are skipped by their header, the wanted ones
decoded and checked as before; a datagram that is not whole frames is parsed as it is."""

from __future__ import annotations

from groundstation.protocol import mavlink_codec as mc
from groundstation.protocol.mavlink_codec import C

KEY = bytes(range(32))
UNIX_S = 1_800_000_000.0


def _vehicle(key: bytes | None = KEY) -> mc.MavlinkCodec:
    return mc.MavlinkCodec(7, 1, key=key, link_id=7, timestamp=mc.signing_timestamp(UNIX_S))


def _frames(tx: mc.MavlinkCodec) -> list[bytes]:
    return [tx.encode(C.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3), UNIX_S),
            tx.encode(C.MAVLink_attitude_message(10, 0.1, 0.2, 0.3, 0, 0, 0), UNIX_S),
            tx.encode(mc.local_position_ned(20, (1.0, 2.0, 3.0), (0, 0, 0)), UNIX_S)]


WANTED = (C.MAVLINK_MSG_ID_HEARTBEAT, C.MAVLINK_MSG_ID_LOCAL_POSITION_NED)


def test_unwanted_ids_are_skipped_and_wanted_ones_decoded():
    rx = mc.MavlinkCodec(255, 190, key=KEY, wanted=WANTED)
    got = rx.parse(b"".join(_frames(_vehicle())))
    assert [r.name for r in got] == ["HEARTBEAT", "LOCAL_POSITION_NED"]
    assert mc.enu_from_local_position_ned(got[1].message) == (1.0, 2.0, 3.0)
    assert all(r.signed and r.system_id == 7 for r in got)
    assert (rx.counters.skipped, rx.counters.accepted, rx.counters.malformed) == (1, 2, 0)


def test_a_wanted_frame_still_needs_its_signature_an_unwanted_one_is_not_read():
    rx = mc.MavlinkCodec(255, 190, key=KEY, wanted=WANTED)
    got = rx.parse(b"".join(_frames(_vehicle(bytes(32)))))  # the wrong key
    assert got == []
    assert rx.counters.rejected_bad_signature == 2  # both wanted frames carry a wrong signature
    assert rx.counters.skipped == 1


def test_a_datagram_with_junk_is_parsed_whole():
    rx = mc.MavlinkCodec(255, 190, key=KEY, wanted=WANTED)
    frames = _frames(_vehicle())
    got = rx.parse(b"".join(frames) + b"\x00\x01")
    assert rx.counters.skipped == 0
    assert [r.name for r in got] == ["HEARTBEAT", "ATTITUDE", "LOCAL_POSITION_NED"]


def test_without_wanted_every_frame_is_read():
    rx = mc.MavlinkCodec(255, 190, key=KEY)
    assert len(rx.parse(b"".join(_frames(_vehicle())))) == 3
    assert rx.counters.skipped == 0


def test_unsigned_frames_of_unread_ids_are_counted_as_refused_by_a_signing_endpoint():
    rx = mc.MavlinkCodec(255, 190, key=KEY, wanted=WANTED)
    plain = _vehicle(None)  # nobody's key: every frame unsigned
    gpi = plain.encode(C.MAVLink_global_position_int_message(1, 2, 3, 4, 5, 0, 0, 0, 0), UNIX_S)
    sys_status = plain.encode(C.MAVLink_sys_status_message(0, 0, 0, 0, 0, -1, -1, 0, 0, 0, 0,
                                                           0, 0), UNIX_S)
    got = rx.parse(b"".join(_frames(plain) + [gpi, sys_status]))
    assert [r.name for r in got] == ["HEARTBEAT"] and not got[0].signed  # allowed unsigned
    # ATTITUDE, GLOBAL_POSITION_INT, SYS_STATUS unread yet refused; LOCAL_POSITION_NED read
    # and refused
    assert rx.counters.rejected_unsigned == 4 and rx.counters.skipped == 0
    unkeyed = mc.MavlinkCodec(255, 190, wanted=WANTED)  # no signing: simply not read
    unkeyed.parse(b"".join(_frames(plain) + [gpi, sys_status]))
    assert unkeyed.counters.rejected_unsigned == 0 and unkeyed.counters.skipped == 3
