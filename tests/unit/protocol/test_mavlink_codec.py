"""Bytes-level tests of the MAVLink 2 codec: framing, signing streams and stamps, frames, neighbours."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink2

from groundstation.mission import Origin
from groundstation.protocol import mavlink_codec as mc
from groundstation.protocol import mavlink_neighbours as nb

KEY = bytes(range(32))
OTHER_KEY = bytes(range(1, 33))
ORIGIN = Origin(47.397742, 8.545594, 488.0)
NOW = 1.76e9


def command(codec: mc.MavlinkCodec, cmd: int = 400, p1: float = 1.0,
            now: float | None = NOW) -> bytes:
    msg = codec.build("COMMAND_LONG", target_system=1, target_component=1, command=cmd,
                      confirmation=0, param1=p1, param2=0, param3=0, param4=0, param5=0,
                      param6=0, param7=0)
    return codec.encode(msg, now)


def heartbeat(codec: mc.MavlinkCodec) -> bytes:
    return codec.encode(codec.build("HEARTBEAT", type=2, autopilot=12, base_mode=129,
                                    custom_mode=mc.px4_custom_mode("OFFBOARD"),
                                    system_status=4, mavlink_version=3), NOW)


def test_round_trip_unsigned_mavlink2():
    tx, rx = mc.MavlinkCodec(3, 1), mc.MavlinkCodec(255, 190)
    frame = heartbeat(tx)
    assert frame[0] == 0xFD  # MAVLink 2 magic
    [r] = rx.parse(frame)
    assert (r.name, r.system_id, r.component_id, r.signed) == ("HEARTBEAT", 3, 1, False)
    assert r.message.custom_mode == 6 << 16 and r.message.base_mode == 129
    assert rx.counters.accepted == 1 and rx.counters.malformed == 0


def test_several_frames_in_one_datagram_and_sequence_numbers():
    tx, rx = mc.MavlinkCodec(1, 1), mc.MavlinkCodec(255, 190)
    data = command(tx, 400) + command(tx, 511) + heartbeat(tx)
    got = rx.parse(data)
    assert [r.name for r in got] == ["COMMAND_LONG", "COMMAND_LONG", "HEARTBEAT"]
    assert [r.message.get_seq() for r in got] == [0, 1, 2]
    assert got[1].message.command == 511


def test_truncated_and_garbage_frames_are_dropped_and_counted():
    tx, rx = mc.MavlinkCodec(1, 1), mc.MavlinkCodec(255, 190)
    frame = command(tx)
    assert rx.parse(frame[:-4]) == []
    assert rx.counters.malformed == 1
    corrupt = bytearray(frame)
    corrupt[12] ^= 0xFF  # payload byte: CRC no longer matches
    assert rx.parse(bytes(corrupt)) == []
    assert rx.parse(b"\x00\x01garbage") == []
    assert rx.counters.malformed == 3
    # the parser is not wedged by earlier junk: a good frame still decodes
    assert [r.name for r in rx.parse(command(tx))] == ["COMMAND_LONG"]


def test_unknown_message_id_is_counted():
    tx, rx = mc.MavlinkCodec(1, 1), mc.MavlinkCodec(255, 190)
    frame = bytearray(heartbeat(tx))
    frame[7:10] = (60000).to_bytes(3, "little")  # an id no dialect defines
    assert rx.parse(bytes(frame)) == []
    assert rx.counters.unknown + rx.counters.malformed == 1


def test_signing_accepts_the_right_key():
    gcs = mc.MavlinkCodec(255, 190, key=KEY, timestamp=mc.signing_timestamp(NOW))
    uav = mc.MavlinkCodec(1, 1, key=KEY)
    frame = command(gcs)
    assert frame[2] & 0x01  # incompat flag: signed
    assert len(frame) == len(command(mc.MavlinkCodec(255, 190))) + 13
    [r] = uav.parse(frame)
    assert r.signed and r.message.command == 400
    assert uav.counters.rejected == 0


def test_signing_rejects_unsigned_and_wrong_key_but_allows_heartbeat():
    uav = mc.MavlinkCodec(1, 1, key=KEY)
    assert uav.parse(command(mc.MavlinkCodec(255, 190))) == []
    assert uav.counters.rejected_unsigned == 1
    assert uav.parse(command(mc.MavlinkCodec(255, 190, key=OTHER_KEY))) == []
    assert uav.counters.rejected_bad_signature == 1
    [r] = uav.parse(heartbeat(mc.MavlinkCodec(255, 190)))  # unsigned heartbeats are harmless
    assert r.name == "HEARTBEAT" and not r.signed
    for name in ("SET_POSITION_TARGET_LOCAL_NED", "PARAM_SET"):
        assert mc.C.__dict__[f"MAVLINK_MSG_ID_{name}"] not in uav.unsigned_allowed


def test_signing_rejects_replay_and_forged_stamp_does_not_poison_stream():
    gcs = mc.MavlinkCodec(255, 190, key=KEY, timestamp=mc.signing_timestamp(NOW))
    uav = mc.MavlinkCodec(1, 1, key=KEY)
    frame = command(gcs)
    assert len(uav.parse(frame)) == 1
    assert uav.parse(frame) == []  # same timestamp again: replay
    assert uav.counters.rejected_replayed == 1 and uav.counters.rejected_bad_signature == 0
    forger = mc.MavlinkCodec(255, 190, key=OTHER_KEY, timestamp=mc.signing_timestamp(NOW + 1e6))
    assert uav.parse(command(forger)) == []
    assert uav.counters.rejected_bad_signature == 1
    assert len(uav.parse(command(gcs))) == 1  # the genuine stream still goes through


def test_signing_rejects_a_stale_new_stream():
    uav = mc.MavlinkCodec(1, 1, key=KEY, timestamp=mc.signing_timestamp(NOW))
    old = mc.MavlinkCodec(255, 190, key=KEY, timestamp=mc.signing_timestamp(NOW - 3600))
    assert uav.parse(command(old, now=None)) == []
    assert uav.counters.rejected_stale_stream == 1 and uav.counters.rejected == 1
    fresh = mc.MavlinkCodec(255, 190, key=KEY, timestamp=mc.signing_timestamp(NOW - 10))
    assert len(uav.parse(command(fresh, now=None))) == 1


def test_no_key_accepts_signed_frames_unverified():
    [r] = mc.MavlinkCodec(1, 1).parse(command(mc.MavlinkCodec(255, 190, key=KEY)))
    assert r.message.command == 400 and not r.signed


def test_parse_signing_key(tmp_path):
    assert mc.parse_signing_key(KEY.hex() + "\n") == KEY
    for bad in ("", "ab" * 31, "zz" * 32, KEY.hex() + "00"):
        with pytest.raises(mc.SigningKeyError, match="signing key"):
            mc.parse_signing_key(bad, "k.txt")
    f = tmp_path / "team.key"
    f.write_text(KEY.hex().upper())
    assert mc.load_signing_key(f) == KEY
    with pytest.raises(mc.SigningKeyError, match="cannot read"):
        mc.load_signing_key(tmp_path / "missing.key")
    with pytest.raises(ValueError):
        mc.MavlinkCodec(1, 1, key=b"short")


def test_signing_timestamp_epoch():
    assert mc.signing_timestamp(mc.SIGNING_EPOCH_UNIX_S + 1.5) == 150_000
    assert mc.signing_timestamp(0) == 0


def test_enu_ned_conversion():
    assert mc.enu_to_ned((1.0, 2.0, 3.0)) == (2.0, 1.0, -3.0)
    assert mc.ned_to_enu((2.0, 1.0, -3.0)) == (1.0, 2.0, 3.0)


@given(st.tuples(*[st.floats(-1e4, 1e4)] * 3))
def test_enu_ned_round_trip(v):
    assert mc.ned_to_enu(mc.enu_to_ned(v)) == pytest.approx(v)


def test_local_position_ned_bytes_round_trip():
    tx, rx = mc.MavlinkCodec(2, 1), mc.MavlinkCodec(255, 190)
    frame = tx.encode(mc.local_position_ned(1234, (1.5, -2.0, 3.0), (0.5, 0.25, -1.0)))
    [r] = rx.parse(frame)
    m = r.message
    assert (m.x, m.y, m.z) == pytest.approx((-2.0, 1.5, -3.0))
    assert (m.vx, m.vy, m.vz) == pytest.approx((0.25, 0.5, 1.0))
    assert mc.enu_from_local_position_ned(m) == pytest.approx((1.5, -2.0, 3.0))


def test_global_position_int_about_origin():
    tx, rx = mc.MavlinkCodec(2, 1), mc.MavlinkCodec(255, 190)
    [r] = rx.parse(tx.encode(mc.global_position_int(5, (0.0, 0.0, 3.0), (0, 0, 0), ORIGIN, 90)))
    m = r.message
    assert m.lat == round(ORIGIN.lat_deg * 1e7) and m.lon == round(ORIGIN.lon_deg * 1e7)
    assert m.alt == 491000 and m.relative_alt == 3000 and m.hdg == 9000
    # 100 m north: latitude grows by about 100 / 111 km
    [r] = rx.parse(tx.encode(mc.global_position_int(5, (10.0, 100.0, 2.5), (1, 2, 0.5), ORIGIN)))
    m = r.message
    assert (m.lat / 1e7 - ORIGIN.lat_deg) * 111_200 == pytest.approx(100.0, rel=0.01)
    assert (m.vx, m.vy, m.vz, m.hdg) == (200, 100, -50, 65535)
    assert mc.enu_from_global_position_int(m, ORIGIN) == pytest.approx((10, 100, 2.5), abs=0.02)


def test_px4_modes():
    assert mc.px4_custom_mode("OFFBOARD") == 6 << 16
    assert mc.px4_custom_mode("HOLD") == (4 << 16) | (3 << 24)
    assert mc.px4_mode_name(6, 0) == "OFFBOARD"
    assert mc.px4_mode_name(4, 3) == "HOLD" and mc.px4_mode_name(4, 6) == "LAND"
    assert mc.px4_mode_name(4, 0) == "HOLD"
    assert mc.px4_mode_name(3, 0) == "POSCTL"
    assert mc.px4_mode_name(42, 0) is None


IDS = ("uav1", "uav2", "uav3", "ugv1", "ugv2", "longteam12")


def _through_bytes(msgs):
    tx, rx = mc.MavlinkCodec(4, 1), mc.MavlinkCodec(255, 190)
    return [r.message for m in msgs for r in rx.parse(tx.encode(m))]


def test_neighbour_table_round_trip_through_bytes():
    table = {"uav2": 0.75, "ugv1": 1.0, "longteam12": 0.125}
    msgs = _through_bytes(nb.encode_neighbours(777, table, IDS))
    names = [nb.c_string(m.name) for m in msgs]
    assert names == ["nb#6", "nb_uav2", "nb_ugv1", "nb_n"]  # sorted by id, count last
    asm = nb.NeighbourAssembler(IDS)
    results = [asm.feed(4, m) for m in msgs]
    assert results[:-1] == [None] * 3
    assert results[-1] == pytest.approx(table)


def test_empty_neighbour_table_and_lost_entry():
    asm = nb.NeighbourAssembler(IDS)
    [count] = _through_bytes(nb.encode_neighbours(1, {}, IDS))
    assert asm.feed(1, count) == {}
    msgs = _through_bytes(nb.encode_neighbours(2, {"uav2": 0.5, "uav3": 0.25}, IDS))
    assert asm.feed(1, msgs[0]) is None and asm.feed(1, msgs[2]) is None  # msgs[1] lost
    assert asm.incomplete == 1
    # other NAMED_VALUE_FLOATs are ignored
    other = _through_bytes([mc.C.MAVLink_named_value_float_message(3, b"temp", 20.0)])[0]
    assert asm.feed(1, other) is None


def test_neighbour_tables_kept_per_sender():
    asm = nb.NeighbourAssembler(IDS)
    a = _through_bytes(nb.encode_neighbours(10, {"uav2": 0.5}, IDS))
    b = _through_bytes(nb.encode_neighbours(10, {"uav1": 0.5}, IDS))
    asm.feed(1, a[0])
    asm.feed(2, b[0])
    assert asm.feed(1, a[1]) == {"uav2": 0.5}
    assert asm.feed(2, b[1]) == {"uav1": 0.5}


def test_build_rejects_unknown_message():
    with pytest.raises(ValueError, match="no MAVLink message"):
        mc.MavlinkCodec.build("NOT_A_MESSAGE")


_VALID = [command(mc.MavlinkCodec(255, 190)), heartbeat(mc.MavlinkCodec(1, 1)),
          mc.MavlinkCodec(1, 1).encode(mc.local_position_ned(1, (1, 2, 3), (0, 0, 0)))]


@settings(max_examples=300, deadline=None)
@given(st.lists(st.one_of(
    st.binary(max_size=300),
    st.sampled_from(_VALID).flatmap(lambda f: st.integers(0, len(f)).map(lambda n: f[:n])),
    st.sampled_from(_VALID).flatmap(
        lambda f: st.tuples(st.integers(0, len(f) - 1), st.integers(0, 255)).map(
            lambda p: f[:p[0]] + bytes([p[1]]) + f[p[0] + 1:]))), max_size=6),
    st.booleans())
def test_parse_never_raises(chunks, keyed):
    rx = mc.MavlinkCodec(1, 1, key=KEY if keyed else None)
    got = rx.parse(b"".join(chunks))
    assert all(isinstance(r, mc.Received) for r in got)
    # and a valid frame after the junk still decodes
    assert len(rx.parse(_VALID[1])) == 1


def test_mission_values_survive_float32():
    msgs = _through_bytes(nb.encode_neighbours(1, {"uav2": 1 / 3}, IDS))
    assert math.isclose(msgs[0].value, 1 / 3, rel_tol=1e-6)
    assert np.isfinite(msgs[0].value)


def test_planner_side_builders_through_bytes():
    [sp] = _through_bytes([mc.setpoint_local_ned(3, (1.0, 2.0, 3.0))])
    assert (sp.target_system, sp.coordinate_frame) == (3, mc.C.MAV_FRAME_LOCAL_NED)
    assert (sp.x, sp.y, sp.z) == (2.0, 1.0, -3.0)
    assert sp.type_mask & 0b111 == 0 and sp.type_mask & mc.C.POSITION_TARGET_TYPEMASK_YAW_IGNORE
    [sp] = _through_bytes([mc.setpoint_local_ned(3, (1.0, 2.0, 3.0), yaw_rad=0.5)])
    assert not sp.type_mask & mc.C.POSITION_TARGET_TYPEMASK_YAW_IGNORE and sp.yaw == 0.5
    [cmd] = _through_bytes([mc.command_long(2, 400, 1)])
    assert (cmd.target_system, cmd.command, cmd.param1) == (2, 400, 1.0)
    assert math.isnan(cmd.param2) and math.isnan(cmd.param7)
    with pytest.raises(ValueError):
        mc.command_long(2, 400, *range(8))
    [hb] = _through_bytes([mc.gcs_heartbeat()])
    assert hb.type == mc.C.MAV_TYPE_GCS
    assert mc.px4_mode_of_heartbeat(mc.px4_custom_mode("OFFBOARD")) == "OFFBOARD"
    assert mc.px4_mode_of_heartbeat(mc.px4_custom_mode("LAND")) == "LAND"


def test_global_position_int_clamps_absurd_points():
    [m] = _through_bytes([mc.global_position_int(1, (0.0, 0.0, 1e12), (1e9, 0, 0), ORIGIN,
                                                 float("nan"))])
    assert m.relative_alt == 2**31 - 1 and m.vy == 32767 and m.hdg == 65535


# --- signing streams and timestamps, on bytes signed by pymavlink itself ---------------------

#: 2015-01-01T00:00:00Z, the MAVLink signing epoch (MAVLink 2 spec), and NOW in its 10 us units
SIGNING_EPOCH = 1_420_070_400
T_NOW = (int(NOW) - SIGNING_EPOCH) * 100_000


def signed_by_pymavlink(link_id: int, stamp: int, system_id: int = 255,
                        component_id: int = 190, key: bytes = KEY) -> bytes:
    """A COMMAND_LONG signed by pymavlink's own signer with a chosen stream and timestamp."""
    mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = stamp
    return bytes(mavlink2.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav))


def signature_of(frame: bytes) -> tuple[int, int]:
    """(link id, timestamp) of a signed MAVLink 2 frame: its last 13 bytes are
    link id (1), timestamp (6, little endian), signature (6)."""
    assert frame[2] & 0x01, "not signed"
    return frame[-13], int.from_bytes(frame[-12:-6], "little")


def test_signing_streams_are_kept_per_link_system_and_component():
    uav = mc.MavlinkCodec(1, 1, key=KEY, timestamp=T_NOW)
    assert len(uav.parse(signed_by_pymavlink(0, T_NOW + 100))) == 1
    # another (link id, system, component) is a new stream, accepted when newer than every
    # stamp accepted so far; its stamps then count on their own
    for k, (link_id, sysid, compid) in enumerate(((1, 255, 190), (0, 254, 190), (0, 255, 191))):
        assert len(uav.parse(signed_by_pymavlink(link_id, T_NOW + 200 + k, sysid, compid))) == 1
    assert uav.counters.rejected == 0
    # within one stream a stamp at or below the last accepted one is a replay
    assert uav.parse(signed_by_pymavlink(0, T_NOW + 100)) == []
    assert uav.parse(signed_by_pymavlink(0, T_NOW + 99)) == []
    assert uav.parse(signed_by_pymavlink(1, T_NOW + 200)) == []
    assert uav.counters.rejected_replayed == 3 and uav.counters.rejected == 3
    # a known stream may go on below another stream's stamps: only its own must grow
    assert len(uav.parse(signed_by_pymavlink(0, T_NOW + 101))) == 1
    assert len(uav.parse(signed_by_pymavlink(1, T_NOW + 201))) == 1


def test_a_new_live_stream_a_little_behind_another_is_taken():
    uav = mc.MavlinkCodec(1, 1, key=KEY, timestamp=T_NOW)
    assert len(uav.parse(signed_by_pymavlink(0, T_NOW + 500))) == 1
    # a ground station joining through a forward: its first frame, stamped 4 ms before
    # the planner's latest, arrives after it; it opens its own stream (the C library's rule:
    # a minute behind ours at most), and that stream must then grow on its own
    for link_id, sysid, compid in ((3, 255, 190), (0, 250, 190), (0, 255, 1)):
        assert len(uav.parse(signed_by_pymavlink(link_id, T_NOW + 100, sysid, compid))) == 1
        assert uav.parse(signed_by_pymavlink(link_id, T_NOW + 100, sysid, compid)) == []
    assert uav.counters.rejected_replayed == 3 and uav.counters.rejected == 3
    assert uav.accepted_timestamp == T_NOW + 500
    # more than a minute behind what this endpoint stamps: no stream of its own
    assert uav.parse(signed_by_pymavlink(4, T_NOW + 500 - 60 * 100_000 - 1)) == []
    assert uav.counters.rejected_stale_stream == 1


def test_a_restarted_endpoint_given_its_last_accepted_stamp_refuses_replays():
    heard = [signed_by_pymavlink(0, T_NOW + k) for k in (10, 20, 30)]
    before = mc.MavlinkCodec(1, 1, key=KEY, timestamp=T_NOW)
    assert [len(before.parse(f)) for f in heard] == [1, 1, 1]
    saved = before.accepted_timestamp
    # restarted: a fresh endpoint knows no stream, so each replay would open one
    naive = mc.MavlinkCodec(1, 1, key=KEY, timestamp=T_NOW)
    assert len(naive.parse(heard[0])) == 1
    restarted = mc.MavlinkCodec(1, 1, key=KEY, timestamp=T_NOW, accepted_timestamp=saved)
    assert [restarted.parse(f) for f in heard] == [[], [], []]
    assert restarted.counters.rejected_stale_stream == 3
    # the ground station goes on with the wall clock: newer, accepted
    assert len(restarted.parse(signed_by_pymavlink(0, T_NOW + 100_000))) == 1
    # and a restarted endpoint's own stamps never start below what it had accepted
    fresh = mc.MavlinkCodec(1, 1, key=KEY, timestamp=T_NOW, accepted_timestamp=saved)
    assert signature_of(fresh.encode(mc.gcs_heartbeat()))[1] >= saved > T_NOW


def test_outgoing_signing_timestamps_never_go_backwards():
    gcs = mc.MavlinkCodec(255, 190, key=KEY, link_id=7)
    # the wall clock steps back an hour, repeats itself, then moves on; None: no clock
    times = [NOW, NOW + 1.0, NOW - 3600.0, NOW - 3600.0, None, NOW + 0.5, NOW + 2.0]
    sigs = [signature_of(command(gcs, now=t)) for t in times]
    assert {link for link, _ in sigs} == {7}
    stamps = [s for _, s in sigs]
    assert stamps[0] == T_NOW and stamps[1] == T_NOW + 100_000
    assert stamps[2:6] == [stamps[1] + 1, stamps[1] + 2, stamps[1] + 3, stamps[1] + 4]
    assert stamps[6] == T_NOW + 200_000
    # and each of them verifies at a receiver, in order (none is a replay)
    uav = mc.MavlinkCodec(1, 1, key=KEY)
    gcs2 = mc.MavlinkCodec(255, 190, key=KEY, link_id=7)
    assert [len(uav.parse(command(gcs2, now=t))) for t in times] == [1] * len(times)


def test_a_later_stamp_heard_moves_our_own_stamps_past_it():
    gcs = mc.MavlinkCodec(255, 190, key=KEY, timestamp=T_NOW)
    ahead = T_NOW + 30 * 100_000  # a vehicle whose clock is 30 s ahead
    assert len(gcs.parse(signed_by_pymavlink(0, ahead, system_id=1, component_id=1))) == 1
    assert signature_of(command(gcs, now=NOW))[1] >= ahead  # not back at T_NOW
