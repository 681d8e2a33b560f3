"""Read a drill's ``drill.mcap`` (:class:`~groundstation.recording.McapRecorder`) back as
:class:`~groundstation.analyze.logdata.LogData` on the MISSION time base.

Channels are Zenoh keys carrying our JSON payloads. Only the channels the analysis needs are
decoded (``swarm/<team>/<id>/state``, ``sim/truth/<id>``, ``sim/adversary/<name>``,
``picture/<team>/{plan,alert}`` and, on request, ``picture/<team>/track/<id>``); beacons,
setpoints, commands and the rest are skipped before any JSON is parsed. Every payload goes
through the protocol's strict decoder; one that fails (or names another vehicle or team
than its key) is dropped and counted per topic.

The file is read record by record (the MCAP framing; chunks, channels and messages parsed
with the ``mcap`` package's record classes), so a file that was cut off or damaged is read
up to the damage, including the complete records of a truncated zstd chunk, and the rest
is reported as a :class:`~groundstation.analyze.logdata.Damage`. Only a file that cannot
be opened or is no MCAP at all raises :class:`McapError`.
"""

from __future__ import annotations

import os
import struct
import zlib
from collections import Counter
from io import BytesIO
from typing import Any, BinaryIO

import numpy as np
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError as _McapLibError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk

from groundstation.analyze.logdata import (
    MISSION,
    Damage,
    LogData,
    LoggedAlert,
    PlanUpdate,
    VehicleLog,
)
from groundstation.analyze.mcap_rows import state_log, track_log
from groundstation.protocol import keys
from groundstation.protocol.payload import PayloadError, decode
from groundstation.protocol.picture import Alert, PictureTrack, PlanRecord
from groundstation.protocol.sim import AdversaryReport, Truth
from groundstation.protocol.swarm import VehicleState

#: The 8 bytes every MCAP file starts (and ends) with.
MAGIC = b"\x89MCAP0\r\n"
_RECORD_HEAD = struct.Struct("<BQ")  # opcode, record length
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_CHUNK_HEAD = struct.Struct("<QQQI")  # start time, end time, uncompressed size, crc
#: Errors the record parsers raise on bytes that are no valid record.
_PARSE_ERRORS = (_McapLibError, struct.error, UnicodeDecodeError, ValueError, zstandard.ZstdError,
                 OverflowError)


class McapError(ValueError):
    """An MCAP file cannot be read at all; the message names the file and the reason."""


class _Corrupt(Exception):
    """A record that cannot be parsed (internal; becomes a Damage)."""


class _BadIndex(_Corrupt):
    """A message index that does not match the chunk before it (redundant data: reported,
    the reading goes on)."""


def read_mcap(path: str | os.PathLike[str], *, picture_vehicles: bool = False) -> LogData:
    """Read a drill's MCAP recording (mission time base: every time is a payload's ``t_s``).

    Parameters
    ----------
    path : str or os.PathLike
        The ``drill.mcap`` file.
    picture_vehicles : bool
        Also return, from ``picture/<team>/track/<id>``, every vehicle that has no
        ``swarm/.../state`` of its own (a MAVLink team, whose telemetry is in .tlog files):
        its healthy tracks are its fixes and neighbour tables, with its modes; a track the
        planner marks unhealthy is no fix (notes ``track_lost`` / ``track_back``).

    Returns
    -------
    LogData
        ``vehicles`` one VehicleLog per ``swarm/<team>/<id>/state`` key (samples sorted by
        ``t_s``; a neighbour table per state; ``modes`` at each change; notes
        ``armed``/``disarmed`` at each change and ``("dropped_payloads", "<n>")`` when the
        vehicle's ``dropped`` count grows by n); ``truth`` from ``sim/truth/<id>`` (team
        from the payload, no tables); ``plans``, ``alerts``, ``adversary`` from the
        picture and the adversaries' reports, sorted by time; ``damage``: per topic
        ``"N malformed payloads on <topic>"`` (offset -1); a message index that does
        not match its chunk (that record's stretch; the reading goes on, the chunk's
        messages were read); and for a cut or corrupt file the stretch from the first
        unreadable record to the end.

    Raises
    ------
    McapError
        ``"<path>: <reason>"`` when the file cannot be opened or read, or is not MCAP.
    """
    name = os.fspath(path)
    try:
        f = open(name, "rb")
    except OSError as exc:
        raise McapError(f"{name}: cannot open: {exc.strerror or exc}") from None
    sink = _Sink(name, picture_vehicles)
    try:
        with f:
            size = os.fstat(f.fileno()).st_size
            head = f.read(len(MAGIC))
            if head != MAGIC:
                why = "empty file" if not head else "bad magic"
                raise McapError(f"{name}: not an MCAP file ({why})")
            damage = _scan(f, size, sink)
    except OSError as exc:
        raise McapError(f"{name}: cannot read: {exc.strerror or exc}") from None
    return sink.log_data(damage)


def _scan(f: BinaryIO, size: int, sink: _Sink) -> list[Damage]:
    """Feed every top-level record after the magic to ``sink``; the Damage found (the last
    one is where the reading stopped, unless the data end was reached)."""
    offset = len(MAGIC)
    found: list[Damage] = []

    def damage(at: int, reason: str) -> list[Damage]:
        return [*found, Damage(sink.source, at, size - at, reason)]

    while True:
        head = f.read(_RECORD_HEAD.size)
        if not head:
            return damage(offset, "no data end record: the recording was not finished "
                          "(cut at a record boundary)")
        if len(head) < _RECORD_HEAD.size:
            return damage(offset, f"file cut in a record header at byte {offset}")
        opcode, length = _RECORD_HEAD.unpack(head)
        what = _opcode_name(opcode)
        if opcode == 0:
            return damage(offset, f"corrupt record header at byte {offset} (opcode 0)")
        end = offset + _RECORD_HEAD.size + length
        if end > size:
            reason = f"file cut in a {what} record at byte {offset} ({length} bytes long)"
            if opcode == Opcode.CHUNK:
                n = sink.salvage_chunk(f.read())
                reason += f"; {n} messages recovered from it"
            return damage(offset, reason)
        body = f.read(length)
        if len(body) < length:
            return damage(offset, f"file cut in a {what} record at byte {offset}")
        try:
            done = sink.record(opcode, body)
        except _BadIndex as exc:  # the framing holds and the chunk was read: go on
            found.append(Damage(sink.source, offset, end - offset,
                                f"corrupt message index at byte {offset} ({exc}); "
                                "ignored, the chunk's messages were read"))
            done = False
        except _Corrupt as exc:
            return damage(offset, f"corrupt {what} record at byte {offset}: {exc}")
        if done:
            return found
        offset = end


def _opcode_name(opcode: int) -> str:
    try:
        return Opcode(opcode).name.lower().replace("_", " ")
    except ValueError:
        return f"unknown (opcode {opcode:#04x})"


def _route(topic: str, picture_vehicles: bool) -> tuple[str, str, str] | None:
    """``(kind, team or '', id or name)`` of a topic the reader decodes; None to skip it."""
    parts = topic.split("/")
    if parts[0] == keys.SWARM and len(parts) == 4 and parts[3] == keys.STATE:
        return "state", parts[1], parts[2]
    if parts[0] == keys.SIM and len(parts) >= 3:
        if parts[1] == keys.TRUTH and len(parts) == 3:
            return "truth", "", parts[2]
        if parts[1] == keys.ADVERSARY:
            return "adversary", "", "/".join(parts[2:])
    if parts[0] == keys.PICTURE and len(parts) >= 3:
        if len(parts) == 3 and parts[2] in (keys.PLAN, keys.ALERT):
            return parts[2], parts[1], ""
        if picture_vehicles and len(parts) == 4 and parts[2] == keys.TRACK:
            return "track", parts[1], parts[3]
    return None


class _Sink:
    """Collects the decoded samples of the records it is fed (the MCAP contents)."""

    def __init__(self, source: str, picture_vehicles: bool) -> None:
        self.source = source
        self.picture_vehicles = picture_vehicles
        self.routes: dict[int, tuple[str, str, str, str] | None] = {}
        self.states: dict[str, tuple[str, list[Any]]] = {}
        self.tracks: dict[str, tuple[str, list[Any]]] = {}
        self.truth: dict[str, tuple[str, list[Any]]] = {}
        self.plans: list[PlanUpdate] = []
        self.alerts: list[LoggedAlert] = []
        self.adversary: list[tuple[float, str, tuple[str, ...], bool]] = []
        self.malformed: Counter[str] = Counter()
        self.orphans: Counter[int] = Counter()  # messages on a channel never declared
        self.messages = 0
        self.in_chunk: dict[int, tuple[int, int]] = {}  # last chunk: offset -> channel, time

    # -- framing ------------------------------------------------------------------------
    def record(self, opcode: int, body: bytes | memoryview) -> bool:
        """Take one record; True once the data section is over."""
        if opcode == Opcode.MESSAGE:
            self._message(body)
        elif opcode == Opcode.CHANNEL:
            self._channel(body)
        elif opcode == Opcode.CHUNK:
            self._chunk(body)
        elif opcode == Opcode.MESSAGE_INDEX:
            self._index(body)
        return opcode in (Opcode.DATA_END, Opcode.FOOTER)

    def _records(self, data: bytes, complete: bool) -> None:
        """The records of a chunk's (decompressed) data; ``complete`` False: a prefix of it,
        whose last record may be cut (it is ignored)."""
        view, pos, n = memoryview(data), 0, len(data)
        while pos < n:
            if pos + _RECORD_HEAD.size > n:
                if complete:
                    raise _Corrupt("a record header runs past the chunk's end")
                return
            opcode, length = _RECORD_HEAD.unpack_from(view, pos)
            start = pos + _RECORD_HEAD.size
            if start + length > n:
                if complete:
                    raise _Corrupt(f"a record of {length} bytes runs past the chunk's end")
                return
            if opcode == Opcode.MESSAGE and length >= _MESSAGE_HEAD.size:
                channel, _, log_time, _ = _MESSAGE_HEAD.unpack_from(view, start)
                self.in_chunk[pos] = (channel, log_time)
            self.record(opcode, view[start:start + length])
            pos = start + length

    def _chunk(self, body: bytes | memoryview) -> None:
        try:
            chunk = Chunk.read(ReadDataStream(BytesIO(body)))
            if chunk.compression == "zstd":
                data = zstandard.ZstdDecompressor().decompress(
                    chunk.data, max_output_size=chunk.uncompressed_size)
            elif chunk.compression == "":
                data = chunk.data
            else:
                raise _Corrupt(f"unsupported compression {chunk.compression!r:.20}")
        except _PARSE_ERRORS as exc:
            raise _Corrupt(str(exc)[:80] or type(exc).__name__) from None
        if len(data) != chunk.uncompressed_size:
            raise _Corrupt(f"{len(data)} bytes of data, {chunk.uncompressed_size} announced")
        if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
            raise _Corrupt("CRC mismatch")
        self.in_chunk = {}
        self._records(data, complete=True)

    def _index(self, body: bytes | memoryview) -> None:
        """Check a message index against the chunk just read (each entry: the log time and
        chunk offset of one of its messages on the index's channel)."""
        if len(body) < 6:
            raise _BadIndex(f"{len(body)} bytes")
        channel, n = struct.unpack_from("<HI", body, 0)
        if n % 16 or 6 + n != len(body):
            raise _BadIndex(f"{n} bytes of entries in a record of {len(body)}")
        for log_time, at in struct.iter_unpack("<QQ", body[6:]):
            if self.in_chunk.get(at) != (channel, log_time):
                raise _BadIndex(f"no message of channel {channel} at {log_time} ns, "
                                f"chunk offset {at}")

    def salvage_chunk(self, rest: bytes) -> int:
        """Read the complete records of a cut chunk record (``rest``: its bytes after the
        record header up to the end of the file); how many messages it held."""
        before = self.messages
        try:
            (n,) = struct.unpack_from("<I", rest, _CHUNK_HEAD.size)  # after the fixed fields
            at = _CHUNK_HEAD.size + 4
            compression = rest[at:at + n].decode()
            data = rest[at + n + 8:]
            if compression == "zstd":
                data = zstandard.ZstdDecompressor().decompressobj().decompress(data)
            elif compression != "":
                return 0
            self._records(data, complete=False)
        except (_Corrupt, *_PARSE_ERRORS):
            pass
        return self.messages - before

    def _channel(self, body: bytes | memoryview) -> None:
        try:
            ch = Channel.read(ReadDataStream(BytesIO(body)))
        except _PARSE_ERRORS as exc:
            raise _Corrupt(f"channel: {str(exc)[:60] or type(exc).__name__}") from None
        route = _route(ch.topic, self.picture_vehicles)
        self.routes[ch.id] = None if route is None else (*route, ch.topic)

    def _message(self, body: bytes | memoryview) -> None:
        if len(body) < _MESSAGE_HEAD.size:
            raise _Corrupt(f"a message of {len(body)} bytes")
        self.messages += 1
        (channel,) = struct.unpack_from("<H", body, 0)
        route = self.routes.get(channel, False)
        if route is False:
            self.orphans[channel] += 1
        elif route is not None:
            try:
                self._take(*route, body[_MESSAGE_HEAD.size:])
            except PayloadError:
                self.malformed[route[3]] += 1

    # -- payloads -----------------------------------------------------------------------
    def _take(self, kind: str, team: str, ident: str, topic: str, data: memoryview) -> None:
        """Decode one payload into the collections; PayloadError if it is malformed."""
        if kind == "state":
            s = decode(VehicleState, data)
            _same(topic, (s.team, s.vehicle_id), (team, ident))
            row = (s.t_s, s.position_enu_m, s.neighbours, str(s.mode), s.armed, s.dropped)
            self.states.setdefault(ident, (team, []))[1].append(row)
        elif kind == "truth":
            t = decode(Truth, data)
            _same(topic, t.vehicle_id, ident)
            self.truth.setdefault(ident, (t.team, []))[1].append((t.t_s, t.position_enu_m))
        elif kind == "track":
            p = decode(PictureTrack, data)
            _same(topic, (p.team, p.vehicle_id), (team, ident))
            row = (p.t_s, p.position_enu_m, p.neighbours, str(p.mode), p.armed, p.healthy,
                   p.age_s)
            self.tracks.setdefault(ident, (team, []))[1].append(row)
        elif kind == "plan":
            r = decode(PlanRecord, data)
            _same(topic, r.team, team)
            self.plans.append(PlanUpdate(r.team, r.k, r.t_s, r.status, r.lambda2_before,
                                         r.lambda2_expected, r.solve_ms, r.latency_ms))
        elif kind == "alert":
            a = decode(Alert, data)
            _same(topic, a.team, team)
            self.alerts.append(LoggedAlert(a.team, a.t_s, a.k, str(a.alert_kind), a.targets,
                                           a.active, a.text))
        else:
            r = decode(AdversaryReport, data)
            _same(topic, r.source, ident)
            self.adversary.append((r.t_s, str(r.action), r.targets, r.active))

    def log_data(self, damage: list[Damage]) -> LogData:
        """Everything collected, as LogData."""
        vehicles = {v: state_log(v, team, rows, self.source)
                    for v, (team, rows) in self.states.items()}
        for v, (team, rows) in self.tracks.items():
            if v not in vehicles:
                log = track_log(v, team, rows, self.source)
                if log is not None:
                    vehicles[v] = log
        truth = {}
        for v, (team, rows) in self.truth.items():
            rows.sort(key=lambda r: r[0])
            truth[v] = VehicleLog(v, team, np.array([r[0] for r in rows], dtype=float),
                                  np.array([r[1] for r in rows], dtype=float).reshape(-1, 3),
                                  source=self.source)
        found = [Damage(self.source, -1, 0, f"{n} malformed payloads on {topic}")
                 for topic, n in sorted(self.malformed.items())]
        found += [Damage(self.source, -1, 0, f"{n} messages on undeclared channel {c}")
                  for c, n in sorted(self.orphans.items())]
        found += damage
        return LogData(
            MISSION, vehicles, truth,
            tuple(sorted(self.plans, key=lambda u: (u.t_s, u.team))),
            tuple(sorted(self.alerts, key=lambda a: a.t_s)),
            tuple(sorted(self.adversary, key=lambda r: r[0])),
            tuple(found))


def _same(topic: str, got: object, expected: object) -> None:
    if got != expected:
        raise PayloadError(f"{topic}: payload names {got!r:.60}, the key {expected!r:.60}")
