"""read_tlog: positions, tables, modes, notes and stamps of known flights; damage; parity."""

from __future__ import annotations

import math
import random
import struct
from types import SimpleNamespace

import numpy as np
import pytest

from groundstation.analyze.logdata import Damage
from groundstation.analyze.tlog_read import (
    MESSAGE_IDS,
    TlogError,
    decode,
    parse_tlog,
    read_tlog,
    scan_records,
)
from groundstation.protocol import mavlink_codec as mc
from groundstation.protocol import mavlink_neighbours as nb
from groundstation.protocol.geodesy import enu_to_geodetic, geodetic_to_enu
from groundstation.protocol.mavlink_codec import C, MavlinkCodec
from groundstation.protocol.tlog import record_stamp

T0 = 1_797_000_000.0
ORIGIN = SimpleNamespace(lat_deg=47.3977, lon_deg=8.5456, alt_m=488.0)
IDS = ["scout_alpha", "uav2", "uav3"]  # nb_scout_alpha is too long: sent as nb#1
NAMES = {1: ("scout_alpha", "uav"), 2: ("uav2", "uav"), 3: ("uav3", "uav")}
START = {1: np.array([0.0, 0.0, 5.0]), 2: np.array([30.0, -10.0, 4.0]),
         3: np.array([-5.0, 20.0, 3.0])}
VEL = {1: np.array([1.5, 0.5, 0.1]), 2: np.array([-1.0, 2.0, 0.0]), 3: np.array([0.3, 0.0, -0.2])}
HOLD, OFFBOARD = mc.px4_custom_mode("HOLD"), mc.px4_custom_mode("OFFBOARD")
ODD_MODE = 9 << 16  # main mode 9: no PX4 mode
FAILSAFE = "Failsafe: offboard setpoints lost, holding"


def stamp_s(t_unix_s: float) -> float:
    """The time a reader must report: the record stamp in microseconds, link bits cleared."""
    return (int(round(t_unix_s * 1e6)) & ~3) / 1e6


def table_of(sid: int, snap: int) -> dict[str, float]:
    return {v: round(0.1 * j + 0.01 * snap + 0.05 * sid, 3) for j, v in enumerate(IDS)
            if j + 1 != sid}


class Tlog:
    """Records (stamp + frame) in the order they were added."""

    def __init__(self) -> None:
        self.records: list[tuple[float, bytes, int | None]] = []
        self.codecs = {s: MavlinkCodec(s, 1) for s in (1, 2, 3, 255)}

    def add(self, t_s: float, sid: int, msg, link: int | None = None) -> None:
        self.records.append((T0 + t_s, self.codecs[sid].encode(msg), link))

    def data(self) -> bytes:
        return b"".join(record_stamp(t, link) + raw for t, raw, link in self.records)

    def offsets(self) -> list[int]:
        out, at = [], 0
        for _, raw, _ in self.records:
            out.append(at)
            at += 8 + len(raw)
        return out


def flight(tables_from=(1, 2), drop_entry_at: float | None = 2.0) -> Tlog:
    """Three UAVs on straight lines for 6 s; 1 and 2 send GLOBAL_POSITION_INT and tables,
    3 only LOCAL_POSITION_NED; 1 changes mode and reports a failsafe; a GCS talks too."""
    log = Tlog()
    for tick in range(60):
        t = tick / 10
        if tick % 10 == 0:
            mode = HOLD if t < 2 else OFFBOARD if t < 4 else ODD_MODE
            armed = C.MAV_MODE_FLAG_SAFETY_ARMED if t >= 1 else 0
            log.add(t, 1, C.MAVLink_heartbeat_message(
                C.MAV_TYPE_QUADROTOR, C.MAV_AUTOPILOT_PX4,
                C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | armed, mode, C.MAV_STATE_ACTIVE, 3))
            log.add(t + 0.001, 2, C.MAVLink_heartbeat_message(
                C.MAV_TYPE_QUADROTOR, C.MAV_AUTOPILOT_PX4, 0, HOLD, C.MAV_STATE_STANDBY, 3))
            log.add(t + 0.002, 255, mc.gcs_heartbeat())
        if tick == 1:
            log.add(t, 1, C.MAVLink_home_position_message(
                473977000, 85456000, 488000, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0, 0))
            log.add(t, 1, C.MAVLink_statustext_message(C.MAV_SEVERITY_INFO, b"ready"))
        if tick == 30:
            log.add(t, 1, C.MAVLink_statustext_message(C.MAV_SEVERITY_WARNING, FAILSAFE.encode()))
        for sid in (1, 2, 3):
            p, v = START[sid] + VEL[sid] * t, VEL[sid]
            if sid == 3:
                log.add(t + 0.003 * sid, sid, mc.local_position_ned(tick * 100, p, v), link=2)
            else:
                log.add(t + 0.003 * sid, sid, mc.global_position_int(tick * 100, p, v, ORIGIN),
                        link=sid)
            if sid in tables_from and tick % 5 == 0:
                msgs = nb.encode_neighbours(tick * 100, table_of(sid, tick // 5), IDS)
                if sid == 2 and drop_entry_at is not None and math.isclose(t, drop_entry_at):
                    msgs = msgs[1:]  # a lost datagram: the snapshot is incomplete
                for m in msgs:
                    log.add(t + 0.004, sid, m)
        log.add(t + 0.005, 255, mc.global_position_int(tick * 100, (99, 99, 99), (0, 0, 0),
                                                       ORIGIN))
    return log


def read(data: bytes, **kw):
    return parse_tlog(data, "f.tlog", vehicle_of=NAMES.get, vehicle_ids=IDS, **kw)


def test_positions_times_and_home_of_a_known_flight(tmp_path):
    path = tmp_path / "f.tlog"
    path.write_bytes(flight().data())
    log = read_tlog(path, vehicle_of=NAMES.get, vehicle_ids=IDS)
    assert log.time_base == "unix" and log.damage == ()
    assert log.home_lla == (47.3977, 8.5456, 488.0)
    assert sorted(log.vehicles) == ["scout_alpha", "uav2", "uav3"]
    for sid, (vid, team) in NAMES.items():
        v = log.vehicles[vid]
        assert v.team == team and v.source == str(path)
        t_mission = np.arange(60) / 10
        expect_t = [stamp_s(T0 + t + 0.003 * sid) for t in t_mission]
        np.testing.assert_array_equal(v.t_s, expect_t)
        truth = START[sid] + VEL[sid] * t_mission[:, None]
        err = np.linalg.norm(v.position_enu_m - truth, axis=1)
        limit = 1e-5 if sid == 3 else 0.01  # float32 NED / 1e-7 deg and mm quantisation
        assert err.max() < limit
    # the GLOBAL_POSITION_INT path agrees with the scalar geodesy of the wire values
    for k, p in enumerate(log.vehicles["uav2"].position_enu_m[::7]):
        lat, lon, alt = enu_to_geodetic(START[2] + VEL[2] * (7 * k / 10), ORIGIN.lat_deg,
                                        ORIGIN.lon_deg, ORIGIN.alt_m)
        wire = (round(lat * 1e7) / 1e7, round(lon * 1e7) / 1e7, round(alt * 1000) / 1000)
        ref = geodetic_to_enu(*wire, ORIGIN.lat_deg, ORIGIN.lon_deg, ORIGIN.alt_m)
        assert np.abs(p - ref).max() < 1e-6


def test_origin_defaults_to_the_first_fix_without_home_and_can_be_given():
    log = flight()
    log.records = [r for r in log.records if r[1][7] != 242]  # drop HOME_POSITION (id byte)
    data = log.data()
    first = read(data)
    assert first.home_lla is None
    # scout_alpha's first fix is at START[1]: positions are relative to it
    p = first.vehicles["scout_alpha"].position_enu_m
    np.testing.assert_allclose(p[0], 0.0, atol=1e-9)
    np.testing.assert_allclose(p[10] - p[0], VEL[1], atol=0.01)
    shifted = read(data, origin_lla=enu_to_geodetic(np.array([10.0, 0, 0]), ORIGIN.lat_deg,
                                                    ORIGIN.lon_deg, ORIGIN.alt_m))
    truth = START[2] + VEL[2] * 1.0 - [10.0, 0, 0]
    assert np.abs(shifted.vehicles["uav2"].position_enu_m[10] - truth).max() < 0.01


def test_neighbour_tables_only_complete_snapshots_and_nb_index_names():
    log = read(flight().data())
    a, b, c = (log.vehicles[v] for v in IDS)
    assert len(a.tables) == 12 and len(b.tables) == 11  # b lost an entry of the 2.0 s one
    for v, sid in ((a, 1), (b, 2)):
        snaps = [s for s in range(12) if not (sid == 2 and s == 4)]
        np.testing.assert_array_equal(v.table_t_s, [stamp_s(T0 + s / 2 + 0.004) for s in snaps])
        for got, s in zip(v.tables, snaps, strict=True):
            want = {k: float(np.float32(q)) for k, q in table_of(sid, s).items()}
            assert got == want
    assert "scout_alpha" in b.tables[0]  # nb#1 resolved through the mission order
    assert [n[1:] for n in b.notes if n[1] == "tables_incomplete"] == [
        ("tables_incomplete", "1 incomplete neighbour tables")]
    assert c.table_t_s.size == 0 and c.tables == ()


def test_modes_armed_and_status_notes():
    log = read(flight().data())
    a = log.vehicles["scout_alpha"]
    assert a.modes == ((stamp_s(T0), "hold"), (stamp_s(T0 + 2), "offboard"),
                       (stamp_s(T0 + 4), f"mode{ODD_MODE}"))
    assert a.notes == ((stamp_s(T0), "disarmed", ""), (stamp_s(T0 + 0.1), "statustext", "ready"),
                       (stamp_s(T0 + 1), "armed", ""), (stamp_s(T0 + 3), "statustext", FAILSAFE),
                       (stamp_s(T0 + 3), "failsafe", FAILSAFE))
    assert log.vehicles["uav2"].modes == ((stamp_s(T0 + 0.001), "hold"),)
    assert log.vehicles["uav3"].modes == ()


def test_gcs_frames_are_ignored_unless_named():
    data = flight().data()
    default = parse_tlog(data, "f.tlog")
    assert sorted(default.vehicles) == ["mav1", "mav2", "mav3"]
    assert len(default.vehicles["mav1"].t_s) == 60
    named = parse_tlog(data, "f.tlog", vehicle_of=lambda s: (f"s{s}", "x"))
    assert named.vehicles["s255"].t_s.size == 60 and named.vehicles["s255"].modes == ()


def test_no_neighbour_tables_give_empty_tables():
    log = read(flight(tables_from=()).data())
    for v in log.vehicles.values():
        assert v.table_t_s.size == 0 and v.tables == ()
        assert not [n for n in v.notes if n[1] == "tables_incomplete"]


def _accounted(data: bytes) -> None:
    """Every byte is either a record or in a damaged stretch."""
    offsets, damage = scan_records(data)
    sizes = [_record_bytes(data, o) for o in offsets.tolist()]
    assert sum(sizes) + sum(n for _, n, _ in damage) == len(data)


def _record_bytes(data: bytes, o: int) -> int:
    if data[o + 8] == 0xFE:
        return 8 + 8 + data[o + 9]
    return 8 + 12 + data[o + 9] + (13 if data[o + 10] & 1 else 0)


def test_a_file_truncated_inside_a_record_is_read_up_to_it():
    log = flight()
    data, offs = log.data(), log.offsets()
    k = len(offs) // 2
    cut = data[:offs[k] + 15]
    got = read(cut)
    assert got.damage == (Damage("f.tlog", offs[k], 15, "truncated record at the end of the file"),)
    offsets, _ = scan_records(cut)
    assert offsets.tolist() == offs[:k]
    fixes_before = sum(1 for t, raw, _ in log.records[:k] if raw[5] == 2 and raw[7] == 33)
    assert got.vehicles["uav2"].t_s.size == fixes_before
    _accounted(cut)


@pytest.mark.parametrize("into", [0, 12])  # at a record boundary; inside a record's header
def test_garbage_bytes_are_skipped_and_reported(into):
    log = flight()
    data, offs = log.data(), log.offsets()
    k = 200
    junk = random.Random(7).randbytes(100)
    at = offs[k] + into
    bad = data[:at] + junk + data[at:]
    offsets, damage = scan_records(bad)
    after = [o + 100 for o in offs[k + 1:]]
    assert offsets.tolist()[-len(after):] == after  # everything after the damage is read
    _accounted(bad)
    if into == 0:
        assert offsets.tolist() == offs[:k] + [offs[k] + 100] + after
        assert read(bad).damage == (Damage("f.tlog", offs[k], 100, damage[0][2]),)
        clean, dirty = read(data), read(bad)
        for v in IDS:
            np.testing.assert_array_equal(clean.vehicles[v].position_enu_m,
                                          dirty.vehicles[v].position_enu_m)
            assert clean.vehicles[v].tables == dirty.vehicles[v].tables
    else:
        assert len(damage) == 1 and offs[k] <= damage[0][0] < offs[k + 1] + 100


def test_a_flipped_payload_byte_drops_that_frame_only():
    log = flight()
    data, offs = bytearray(log.data()), log.offsets()
    k = next(i for i, (_, raw, _) in enumerate(log.records) if raw[5] == 2 and raw[7] == 33)
    data[offs[k] + 8 + 10 + 4] ^= 0x40  # a byte of lat
    got = read(bytes(data))
    size = 8 + len(log.records[k][1])
    assert got.damage == (Damage("f.tlog", offs[k], size, "checksum failed (GLOBAL_POSITION_INT)"),)
    t = got.vehicles["uav2"].t_s
    assert t.size == 59 and stamp_s(log.records[k][0]) not in t.tolist()


def test_a_stamp_a_day_off_is_damage_and_reading_goes_on():
    log = flight()
    data, offs = bytearray(log.data()), log.offsets()
    k = 100
    data[offs[k]:offs[k] + 8] = record_stamp(T0 + 3 * 86_400)
    offsets, damage = scan_records(bytes(data))
    assert offsets.tolist() == offs[:k] + offs[k + 1:]
    assert [(o, n) for o, n, _ in damage] == [(offs[k], offs[k + 1] - offs[k])]
    assert "day" in damage[0][2]


def test_a_clock_that_jumps_for_good_loses_no_record():
    log = flight()
    k = 100
    log.records = [(t + (86_400 * 30 if i >= k else 0), raw, link)
                   for i, (t, raw, link) in enumerate(log.records)]
    offsets, damage = scan_records(log.data())
    assert offsets.tolist() == log.offsets() and damage == []


def test_unreadable_files_raise_one_line_errors(tmp_path):
    with pytest.raises(TlogError, match=r"nope\.tlog: cannot read"):
        read_tlog(tmp_path / "nope.tlog")
    for name, content in (("empty.tlog", b""), ("junk.tlog", random.Random(1).randbytes(5000))):
        (tmp_path / name).write_bytes(content)
        with pytest.raises(TlogError, match=rf"{name}: holds no MAVLink") as e:
            read_tlog(tmp_path / name)
        assert "\n" not in str(e.value)


def every_kind_of_frame() -> list[bytes]:
    """Frames of every decoded id: MAVLink 2 (truncated payloads), signed, and MAVLink 1."""
    plain, v1mav = MavlinkCodec(7, 1), C.MAVLink(None, srcSystem=8, srcComponent=3)
    signed = MavlinkCodec(9, 2, key=bytes(range(32)), timestamp=5)
    msgs = [C.MAVLink_heartbeat_message(2, 12, 129, OFFBOARD, 4, 3),
            C.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3),
            C.MAVLink_global_position_int_message(1234, -473977420, 1785455940, -491000, 3000,
                                                  -10, 20, 0, 0),  # trailing zeros: truncated
            C.MAVLink_global_position_int_message(2**32 - 1, 1, 2, 3, 4, 5, 6, 7, 35999),
            C.MAVLink_local_position_ned_message(99, 1.5, -2.25, -3.125, 0.5, 0.0, 0.0),
            C.MAVLink_home_position_message(473977000, 85456000, 488000, 1.0, 2.0, -3.0,
                                            [0.5, 0.5, -0.5, 0.5], 0.1, 0.2, 0.3, 2**40 + 7),
            C.MAVLink_home_position_message(1, 2, 3, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0, 0),
            C.MAVLink_named_value_float_message(77, b"nb_uav12", 0.875),
            C.MAVLink_named_value_float_message(0, b"nb_n", 0.0),
            C.MAVLink_statustext_message(4, b"x" * 50, 3, 1),
            C.MAVLink_statustext_message(6, b"hi", 0, 0),
            C.MAVLink_attitude_message(1, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)]
    out = []
    for m in msgs:
        out += [plain.encode(m), signed.encode(m, T0), bytes(m.pack(v1mav, force_mavlink1=True))]
    return out


def test_batches_agree_with_pymavlinks_generic_parser():
    frames = every_kind_of_frame()
    data = b"".join(record_stamp(T0 + k) + f for k, f in enumerate(frames))
    offsets, damage = scan_records(data)
    assert damage == [] and offsets.size == len(frames)
    batches, bad = decode(data, offsets, MESSAGE_IDS)
    assert bad == []
    seen = 0
    for off, frame in zip(offsets.tolist(), frames, strict=True):
        parser = C.MAVLink(None)
        parser.robust_parsing = True
        (msg,) = parser.parse_buffer(frame)
        if msg.get_msgId() not in MESSAGE_IDS:
            continue
        b = batches[msg.get_msgId()]
        (row,) = np.flatnonzero(b.offset == off)
        hdr = msg.get_header()
        assert (b.system_id[row], b.component_id[row]) == (hdr.srcSystem, hdr.srcComponent)
        for name in msg.get_fieldnames():
            want, got = getattr(msg, name), b.fields[row][name]
            if isinstance(want, str | bytes):
                assert nb.c_string(got) == nb.c_string(want), name
            else:
                assert np.asarray(got).tolist() == want, name
        seen += 1
    assert seen == 3 * 11
    assert sum(b.offset.size for b in batches.values()) == seen
    assert batches[0].t_s.tolist() == [stamp_s(T0 + k) for k in range(6)]


def test_neighbour_rules_match_the_assembler_on_a_messy_stream():
    rng = random.Random(3)
    ids = ["a", "b", "c", "far_away_one"]
    codec, stream, t_ms = MavlinkCodec(5, 1), [], 0
    for snap in range(300):
        table = {v: rng.choice([0.25, 0.5, math.nan]) for v in ids if rng.random() < 0.7}
        if rng.random() > 0.2:  # else the same boot time as the last one (a drill's warm-up)
            t_ms = snap * 500 + rng.choice([0, 0, 0, 1])
        msgs = nb.encode_neighbours(t_ms, table, ids)
        if rng.random() < 0.2:
            msgs.pop(rng.randrange(len(msgs)))
        if rng.random() < 0.1:
            msgs[-1].time_boot_ms += 1  # the count of another snapshot
        if rng.random() < 0.1:
            msgs.insert(0, msgs[0])  # a duplicated entry
        if rng.random() < 0.1:
            msgs.insert(0, C.MAVLink_named_value_float_message(0, b"other", 1.0))
        if rng.random() < 0.1:
            msgs.append(C.MAVLink_named_value_float_message(snap, b"nb#9", 1.0))
        stream += msgs
    oracle, want = nb.NeighbourAssembler(ids), []
    for m in stream:
        table = oracle.feed(5, m)
        if table is not None:
            want.append(table)
    data = b"".join(record_stamp(T0 + k * 1e-3) + codec.encode(m) for k, m in enumerate(stream))
    v = parse_tlog(data, "n.tlog", vehicle_ids=ids).vehicles["mav5"]
    assert len(want) > 50 and oracle.incomplete > 20
    assert [{k: q for k, q in t.items()} for t in v.tables] == want
    (note,) = [n for n in v.notes if n[1] == "tables_incomplete"]
    assert note[2] == f"{oracle.incomplete} incomplete neighbour tables"


def test_link_bits_are_cleared_from_stamps():
    codec = MavlinkCodec(4, 1)
    data = b"".join(record_stamp(T0 + 0.5 * k, link=3) + codec.encode(
        mc.local_position_ned(k, (k, 0, 0), (0, 0, 0))) for k in range(4))
    v = parse_tlog(data, "l.tlog").vehicles["mav4"]
    assert struct.unpack(">Q", data[:8])[0] & 3 == 3
    assert v.t_s.tolist() == [stamp_s(T0 + 0.5 * k) for k in range(4)]
    assert v.position_enu_m[:, 0].tolist() == [0, 1, 2, 3]
