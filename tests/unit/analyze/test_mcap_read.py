"""drill.mcap reader: known samples come back exactly; damage is read up to and reported."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from groundstation.analyze.logdata import MISSION
from groundstation.analyze.mcap_read import McapError, read_mcap
from groundstation.protocol import keys
from groundstation.protocol.payload import encode
from groundstation.protocol.picture import Alert, PictureTrack, PlanRecord
from groundstation.protocol.sim import AdversaryReport, Beacon, Truth
from groundstation.protocol.swarm import Command, Setpoint, VehicleState
from groundstation.protocol.vocab import AdversaryAction, AlertKind, CommandKind, Mode
from groundstation.recording import McapRecorder

MAGIC = b"\x89MCAP0\r\n"


def state(v, t, pos, nb, mode="hold", armed=False, dropped=0, team="ugv"):
    return VehicleState(v, team, float(t), tuple(map(float, pos)), 47.0, 8.0, 400.0,
                        (0.0, 0.0, 0.0), 3, 12, 0.8, dict(nb), Mode(mode), armed, dropped)


def track(v, t, pos, nb, mode="offboard", healthy=True, age=0.1, team="uav", armed=True):
    return PictureTrack(team, v, float(t), tuple(map(float, pos)), dict(nb), Mode(mode), armed,
                        healthy, age)


def plan(team, k, t, before, after):
    return PlanRecord(team, k, t, before, after, None, "moved", "", 12.5, 10.0, 30.25,
                      {f"{team}1": (1.0, 2.0, 0.0)}, (), ())


def record(path, samples):
    """Record ``(key, payload bytes)`` samples with the drill's recorder, in this order."""
    with McapRecorder(path) as rec:
        for i, (key, data) in enumerate(samples):
            rec.record(key, data, log_time_ns=1_000_000_000 + i)
    return path


# ugv1's states in time order: (t, position, neighbours, mode, armed, dropped)
UGV1 = [(0.0, (0, 0, 0), {"ugv2": 0.5}, "hold", False, 0),
        (1.0, (1, 0.5, 0), {"ugv2": 0.25, "uav1": 0.125}, "offboard", True, 0),
        (2.0, (2, 1.0, 0), {}, "offboard", True, 2),
        (3.0, (2.5, 1.5, 0), {"uav1": 1.0}, "hold", True, 3)]
UGV2 = [(0.5, (5, 5, 0), {"ugv1": 0.5}, "hold", False, 0),
        (1.5, (6, 5, 0), {"ugv1": 0.75}, "hold", False, 0)]
UAV1 = [(0.0, (0, 0, 10), {"ugv1": 0.2}, "offboard", True, 0.1),
        (1.0, (1, 0, 10), {"ugv1": 0.3}, "offboard", True, 0.2),
        (2.0, (2, 0, 10), {}, "hold", False, 2.5),  # the planner lost it: no fix
        (3.0, (3, 0, 10), {"ugv2": 0.4}, "hold", True, 0.1)]


def drill_samples():
    s = []
    for t, pos, nb, mode, armed, dropped in UGV1:
        s.append((keys.state_key("ugv", "ugv1"), encode(state("ugv1", t, pos, nb, mode, armed,
                                                               dropped))))
    for t, pos, nb, mode, armed, dropped in reversed(UGV2):  # received out of order
        s.append((keys.state_key("ugv", "ugv2"), encode(state("ugv2", t, pos, nb, mode, armed,
                                                               dropped))))
    for t, pos, nb, mode, healthy, age in UAV1:
        s.append((keys.track_key("uav", "uav1"),
                  encode(track("uav1", t, pos, nb, mode, healthy, age))))
    s.append((keys.track_key("ugv", "ugv1"),  # ugv1 has its own telemetry: its track is ignored
              encode(track("ugv1", 0.25, (9, 9, 9), {}, team="ugv"))))
    s.append((keys.track_key("uav", "uav9"),  # never healthy: no fix, no vehicle
              encode(track("uav9", 1.0, (0, 0, 0), {}, healthy=False, age=9.0))))
    s.append((keys.truth_key("ugv1"), encode(Truth("ugv1", "ugv", 0.0, (0.0, 0.1, 0.0),
                                                   (0.0, 0.0, 0.0)))))
    s.append((keys.truth_key("uav1"), encode(Truth("uav1", "uav", 1.0, (1.0, 0.0, 10.0),
                                                   (1.0, 0.0, 0.0)))))
    s.append((keys.truth_key("uav1"), encode(Truth("uav1", "uav", 0.0, (0.0, 0.0, 10.0),
                                                   (1.0, 0.0, 0.0)))))
    s.append((keys.plan_key("uav"), encode(plan("uav", 1, 2.0, 0.125, 0.5))))
    s.append((keys.plan_key("ugv"), encode(plan("ugv", 1, 1.0, 0.0625, 0.25))))
    s.append((keys.alert_key("uav"), encode(Alert(
        "uav", 2.5, 2, AlertKind.JAMMING, ("uav1", "ugv1"), True, {"distance_m": 1.5},
        "link uav1-ugv1 cut"))))
    s.append((keys.adversary_key("jam-jammer1"), encode(AdversaryReport(
        "jam-jammer1", AdversaryAction.JAM_LINK, ("uav1", "ugv1"), True, 2.25, 2.25, 4.0,
        "link", {}))))
    # malformed: an incomplete state, bytes that are no JSON, another vehicle's state
    s.append((keys.state_key("ugv", "ugv1"), b'{"v":1,"kind":"state"}'))
    s.append((keys.state_key("ugv", "ugv1"), b"\xff\x00 not json"))
    s.append((keys.state_key("ugv", "ugv1"), encode(state("ugv2", 9.0, (0, 0, 0), {}))))
    s.append((keys.truth_key("ugv1"), b'{"v":1,"kind":"truth","t_s":"soon"}'))
    s.append((keys.track_key("uav", "uav1"), b'{"v":1,"kind":"track"}'))
    # skipped channels: never decoded, so their malformed payloads count for nothing
    s.append((keys.beacon_key("ugv1"), encode(Beacon("ugv1", "ugv", 0.0, (0.0, 0.0, 0.0)))))
    s.append((keys.beacon_key("ugv9"), b"garbage"))
    s.append((keys.setpoint_key("ugv", "ugv1"), encode(Setpoint((1.0, 1.0, 0.0), 0.5))))
    s.append((keys.setpoint_key("ugv", "ugv1"), b"{}"))
    s.append((keys.cmd_key("ugv", "ugv1"), encode(Command(CommandKind.ARM, 0.5))))
    return s


@pytest.fixture(scope="module")
def drill_file(tmp_path_factory):
    return record(tmp_path_factory.mktemp("mcap") / "drill.mcap", drill_samples())


def test_states_come_back_exactly(drill_file):
    data = read_mcap(drill_file)
    assert data.time_base == MISSION
    assert sorted(data.vehicles) == ["ugv1", "ugv2"]  # tracks not asked for, beacons skipped
    v = data.vehicles["ugv1"]
    assert (v.vehicle_id, v.team, v.source) == ("ugv1", "ugv", str(drill_file))
    np.testing.assert_array_equal(v.t_s, [r[0] for r in UGV1])
    np.testing.assert_array_equal(v.position_enu_m, np.array([r[1] for r in UGV1], float))
    np.testing.assert_array_equal(v.table_t_s, [r[0] for r in UGV1])
    assert v.tables == tuple(r[2] for r in UGV1)
    assert v.modes == ((0.0, "hold"), (1.0, "offboard"), (3.0, "hold"))
    # armed at t=1; dropped 0 -> 2 at t=2 and 2 -> 3 at t=3
    assert v.notes == ((1.0, "armed", ""), (2.0, "dropped_payloads", "2"),
                       (3.0, "dropped_payloads", "1"))
    w = data.vehicles["ugv2"]  # recorded out of order, returned in time order
    np.testing.assert_array_equal(w.t_s, [0.5, 1.5])
    np.testing.assert_array_equal(w.position_enu_m, [[5, 5, 0], [6, 5, 0]])
    assert w.tables == ({"ugv1": 0.5}, {"ugv1": 0.75})
    assert w.modes == ((0.5, "hold"),) and w.notes == ()


def test_truth_picture_and_adversary_come_back_exactly(drill_file):
    data = read_mcap(drill_file)
    assert sorted(data.truth) == ["uav1", "ugv1"]
    u = data.truth["uav1"]
    assert u.team == "uav" and u.tables == () and u.table_t_s.size == 0
    np.testing.assert_array_equal(u.t_s, [0.0, 1.0])
    np.testing.assert_array_equal(u.position_enu_m, [[0, 0, 10], [1, 0, 10]])
    np.testing.assert_array_equal(data.truth["ugv1"].position_enu_m, [[0, 0.1, 0]])
    assert [(p.team, p.k, p.t_s, p.lambda2_before, p.lambda2_after) for p in data.plans] == [
        ("ugv", 1, 1.0, 0.0625, 0.25), ("uav", 1, 2.0, 0.125, 0.5)]
    assert {(p.status, p.solve_ms, p.latency_ms) for p in data.plans} == {("moved", 12.5, 30.25)}
    assert len(data.alerts) == 1
    a = data.alerts[0]
    assert (a.team, a.t_s, a.k, a.kind, a.targets, a.active, a.text) == (
        "uav", 2.5, 2, "jamming", ("uav1", "ugv1"), True, "link uav1-ugv1 cut")
    assert data.adversary == ((2.25, "jam_link", ("uav1", "ugv1"), True),)
    assert data.home_lla is None


def test_malformed_payloads_are_counted_per_topic(drill_file):
    data = read_mcap(drill_file)
    found = {(d.source, d.offset, d.skipped_bytes, d.reason) for d in data.damage}
    src = str(drill_file)
    assert found == {(src, -1, 0, f"3 malformed payloads on {keys.state_key('ugv', 'ugv1')}"),
                     (src, -1, 0, f"1 malformed payloads on {keys.truth_key('ugv1')}")}
    with_tracks = read_mcap(drill_file, picture_vehicles=True)
    assert {d.reason for d in with_tracks.damage} - {d[3] for d in found} == {
        f"1 malformed payloads on {keys.track_key('uav', 'uav1')}"}


def test_picture_vehicles_adds_a_mavlink_teams_tracks(drill_file):
    data = read_mcap(drill_file, picture_vehicles=True)
    assert sorted(data.vehicles) == ["uav1", "ugv1", "ugv2"]
    u = data.vehicles["uav1"]
    healthy = [r for r in UAV1 if r[4]]
    assert u.team == "uav"
    np.testing.assert_array_equal(u.t_s, [r[0] for r in healthy])
    np.testing.assert_array_equal(u.position_enu_m, np.array([r[1] for r in healthy], float))
    np.testing.assert_array_equal(u.table_t_s, [r[0] for r in healthy])
    assert u.tables == tuple(r[2] for r in healthy)
    assert u.modes == ((0.0, "offboard"), (3.0, "hold"))
    assert [(n[0], n[1]) for n in u.notes] == [(0.0, "armed"), (2.0, "track_lost"),
                                               (3.0, "track_back")]
    # ugv1 keeps its own telemetry (its track at t=0.25 is not merged in)
    np.testing.assert_array_equal(data.vehicles["ugv1"].t_s, [r[0] for r in UGV1])


def _frames(blob):
    """(offset, opcode, end) of each top-level record (the MCAP framing, from the spec)."""
    out, pos = [], len(MAGIC)
    while pos + 9 <= len(blob):
        opcode, length = struct.unpack_from("<BQ", blob, pos)
        out.append((pos, opcode, pos + 9 + length))
        pos += 9 + length
    return out


def _write_states(path, n, *, chunk_size, finish=True, table_size=1):
    """ugv1's states t = i/10 at (i, 2i, 0), random tables; the bytes (finished or only
    flushed)."""
    rng = np.random.default_rng(11)
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        w.start()
        sid = w.register_schema("groundstation.VehicleState", "jsonschema", b"{}")
        cid = w.register_channel(keys.state_key("ugv", "ugv1"), "json", sid)
        for i in range(n):
            nb = {f"ugv{k + 2}": float(q) for k, q in enumerate(rng.random(table_size))}
            w.add_message(cid, log_time=i, publish_time=i,
                          data=encode(state("ugv1", i / 10, (i, 2 * i, 0), nb)))
        if finish:
            w.finish()
        else:
            w.flush()
    return path.read_bytes()


def _assert_prefix(log, n):
    """The states read are the first ones written, exactly."""
    m = log.t_s.size
    np.testing.assert_array_equal(log.t_s, np.arange(m) / 10)
    np.testing.assert_array_equal(log.position_enu_m, [[i, 2 * i, 0] for i in range(m)])
    assert m < n
    return m


def test_a_cut_file_is_read_up_to_the_damage(tmp_path):
    n = 400
    blob = _write_states(tmp_path / "full.mcap", n, chunk_size=4096)
    cut = int(len(blob) * 0.6)
    path = tmp_path / "cut.mcap"
    path.write_bytes(blob[:cut])
    with open(tmp_path / "full.mcap", "rb") as f:  # the chunks entirely before the cut
        chunks = make_reader(f).get_summary().chunk_indexes
    whole = [c for c in chunks if c.chunk_start_offset + c.chunk_length <= cut]
    assert 0 < len(whole) < len(chunks)
    start = next(pos for pos, _, end in _frames(blob) if pos <= cut < end)

    data = read_mcap(path)
    m = _assert_prefix(data.vehicles["ugv1"], n)
    assert m >= max(c.message_end_time for c in whole) + 1  # every message of a whole chunk
    assert len(data.damage) == 1
    d = data.damage[0]
    assert (d.source, d.offset, d.skipped_bytes) == (str(path), start, cut - start)
    assert "cut" in d.reason


def test_a_cut_chunk_gives_back_its_complete_records(tmp_path):
    n = 1500  # one chunk of about 1.2 MB: several zstd blocks
    blob = _write_states(tmp_path / "full.mcap", n, chunk_size=1 << 24, table_size=20)
    chunk_at = [(pos, end) for pos, opcode, end in _frames(blob) if opcode == 0x06]
    assert len(chunk_at) == 1
    cut = int(len(blob) * 0.6)
    assert chunk_at[0][0] < cut < chunk_at[0][1]
    path = tmp_path / "cut.mcap"
    path.write_bytes(blob[:cut])
    data = read_mcap(path)
    m = _assert_prefix(data.vehicles["ugv1"], n)
    assert m > 0  # nothing would be read without the chunk's salvage
    (d,) = data.damage
    assert (d.offset, d.skipped_bytes) == (chunk_at[0][0], cut - chunk_at[0][0])
    assert f"{m} messages recovered" in d.reason


def test_a_corrupt_chunk_stops_the_reading_there(tmp_path):
    blob = bytearray(_write_states(tmp_path / "full.mcap", 300, chunk_size=4096))
    with open(tmp_path / "full.mcap", "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    bad = chunks[2]
    blob[bad.chunk_start_offset + bad.chunk_length // 2] ^= 0xFF
    path = tmp_path / "bad.mcap"
    path.write_bytes(bytes(blob))
    data = read_mcap(path)
    assert data.vehicles["ugv1"].t_s.size == chunks[1].message_end_time + 1
    _assert_prefix(data.vehicles["ugv1"], 300)
    (d,) = data.damage
    assert (d.offset, d.skipped_bytes) == (bad.chunk_start_offset,
                                           len(blob) - bad.chunk_start_offset)
    assert "corrupt chunk" in d.reason


def test_zeroed_bytes_anywhere_in_the_data_are_reported(tmp_path):
    """64 zero bytes at any place of the data section (chunks, their message indexes, the
    record headers) is reported as damage; a zeroed message index loses no message."""
    blob = _write_states(tmp_path / "full.mcap", 300, chunk_size=4096)
    frames = _frames(blob)
    data_end = next(pos for pos, opcode, _ in frames if opcode == 0x0F)
    indexes = [(pos, end) for pos, opcode, end in frames if opcode == 0x07]
    assert indexes  # the writer indexes its chunks
    path = tmp_path / "bad.mcap"
    for at in range(len(MAGIC) + 1, data_end - 64, 53):
        bad = bytearray(blob)
        bad[at:at + 64] = bytes(64)
        path.write_bytes(bytes(bad))
        data = read_mcap(path)
        assert data.damage, at
        inside = [(p, e) for p, e in indexes if p + 9 <= at and at + 64 <= e]
        if inside:  # only a message index hit: every message still read
            (d,) = data.damage
            assert (d.offset, d.skipped_bytes) == (inside[0][0], inside[0][1] - inside[0][0])
            assert "message index" in d.reason
            np.testing.assert_array_equal(data.vehicles["ugv1"].t_s, np.arange(300) / 10)


def test_an_unfinished_recording_is_read_whole_and_reported(tmp_path):
    blob = _write_states(tmp_path / "open.mcap", 50, chunk_size=4096, finish=False)
    data = read_mcap(tmp_path / "open.mcap")
    np.testing.assert_array_equal(data.vehicles["ugv1"].t_s, np.arange(50) / 10)
    (d,) = data.damage
    assert (d.offset, d.skipped_bytes) == (len(blob), 0)


def test_garbage_after_the_magic_is_damage_not_an_error(tmp_path):
    rng = np.random.default_rng(7)
    path = tmp_path / "junk.mcap"
    path.write_bytes(MAGIC + b"\x06" + b"\xff" * 8 + rng.bytes(500))
    data = read_mcap(path)
    assert data.vehicles == {} and data.truth == {}
    (d,) = data.damage
    assert (d.offset, d.skipped_bytes) == (8, 509)


def test_a_file_that_is_no_mcap_raises_mcap_error_naming_it(tmp_path):
    rng = np.random.default_rng(3)
    path = tmp_path / "random.mcap"
    path.write_bytes(rng.bytes(4096))
    with pytest.raises(McapError, match=f"^{path}: not an MCAP file"):
        read_mcap(path)
    (tmp_path / "empty.mcap").write_bytes(b"")
    with pytest.raises(McapError, match="empty.mcap: not an MCAP file"):
        read_mcap(tmp_path / "empty.mcap")
    with pytest.raises(McapError, match="missing.mcap: cannot open"):
        read_mcap(tmp_path / "missing.mcap")
    assert issubclass(McapError, ValueError)
