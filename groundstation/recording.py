"""Drill recorders: MAVLink telemetry logs (.tlog, as MAVProxy writes them) and Zenoh traffic as MCAP."""

from __future__ import annotations

import functools
import json
import os
import queue
import threading
import time
from collections import Counter
from collections.abc import Callable, Sequence
from typing import Any, BinaryIO

from groundstation.protocol import all_payloads, keys
from groundstation.protocol.payload import PayloadError, decode, json_schema
from groundstation.protocol.tlog import record_stamp, split_frames
from groundstation.transport.zenoh_link import undeclare_all

#: Zenoh key expressions an :class:`McapRecorder` records by default.
DEFAULT_KEY_EXPRS = keys.RECORDED
#: Samples larger than this are not recorded (counted as dropped).
MAX_SAMPLE_BYTES = 1 << 20
#: Samples waiting for the writer thread; beyond this they are dropped (counted).
QUEUE_MAX = 100_000


class RecordingError(OSError):
    """A recording file cannot be written; the message names the file."""


class TlogWriter:
    """Write a MAVLink telemetry log (.tlog) in MAVProxy's format.

    Each record is an 8-byte big-endian unsigned timestamp, microseconds since the
    Unix epoch, followed by one raw MAVLink packet (v1 or v2, signature included).
    pymavlink's ``mavlogfile`` (``mavutil.mavlink_connection("x.tlog")``) reads it
    back, setting ``msg._timestamp`` (seconds) and ``msg._link`` from the two low
    bits of the timestamp, where MAVProxy keeps its link number; so MAVProxy,
    MAVExplorer and ``mavlogdump.py`` open it. The reader expects exactly one packet
    per record, so :meth:`write` splits a datagram of several packets (as simulators
    batch them) into one record each, and drops bytes that are no packet, counting them
    in ``junk_bytes``. Thread-safe; a context manager.

    Parameters
    ----------
    path : str or os.PathLike
        File to create (truncated if it exists).
    clock : callable
        Unix seconds, for records written without ``t_unix_s`` (default ``time.time``).
    """

    def __init__(self, path: str | os.PathLike[str],
                 clock: Callable[[], float] = time.time) -> None:
        self.path = os.fspath(path)
        self._clock = clock
        self._lock = threading.Lock()
        self.records = 0
        self.junk_bytes = 0
        try:
            self._file: BinaryIO | None = open(self.path, "wb")
        except OSError as exc:
            raise RecordingError(f"{self.path}: cannot create the tlog: {exc.strerror}") from None

    def write(self, raw: bytes, t_unix_s: float | None = None, *, link: int | None = None) -> None:
        """Append the MAVLink packet(s) of ``raw`` (a packet or a datagram of several),
        received or sent at Unix time ``t_unix_s`` (None: now), one record each.

        ``link`` (0-3) replaces the timestamp's two low bits, as MAVProxy marks its links;
        None keeps the full microsecond timestamp. ValueError for an empty packet, a
        negative time or a link out of range; RecordingError after :meth:`close`.
        """
        if not raw:
            raise ValueError("tlog: empty MAVLink packet")
        stamp = record_stamp(self._clock() if t_unix_s is None else float(t_unix_s), link)
        frames, junk = split_frames(raw)
        with self._lock:
            if self._file is None:
                raise RecordingError(f"{self.path}: tlog already closed")
            if frames:
                self._file.write(b"".join(stamp + f for f in frames))
            self.records += len(frames)
            self.junk_bytes += junk

    def flush(self) -> None:
        """Push buffered records to the OS."""
        with self._lock:
            if self._file is not None:
                self._file.flush()

    def close(self) -> None:
        """Close the file; safe to call twice."""
        with self._lock:
            if self._file is not None:
                self._file.close()
                self._file = None

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class TlogTap:
    """One :class:`TlogWriter` per vehicle, ``<directory>/<vehicle>.tlog``, fed by a C2 link's
    ``tap(vehicle_id, direction, datagram)`` (both directions go to the same log, as
    MAVProxy writes them). Files are created at once; :meth:`close` closes them all.
    """

    def __init__(self, directory: str | os.PathLike[str], vehicle_ids: Sequence[str],
                 clock: Callable[[], float] = time.time) -> None:
        os.makedirs(directory, exist_ok=True)
        self.writers: dict[str, TlogWriter] = {}
        try:
            for v in vehicle_ids:
                self.writers[v] = TlogWriter(os.path.join(directory, f"{v}.tlog"), clock)
        except RecordingError:
            self.close()
            raise

    def __call__(self, vehicle_id: str, direction: str, datagram: bytes) -> None:
        self.writers[vehicle_id].write(datagram)

    def close(self) -> None:
        """Close every log; safe to call twice."""
        for w in self.writers.values():
            w.close()


_PERMISSIVE = {"type": "object", "additionalProperties": True}
#: Schema name of JSON objects that are no valid payload of the protocol registry.
UNKNOWN_JSON_SCHEMA = "groundstation.UnknownJson"
#: Message encoding of payloads that are not a JSON object (recorded verbatim).
RAW_ENCODING = "application/octet-stream"


#: How :func:`~groundstation.protocol.payload.encode` starts every payload: ``{"v":1,"kind":"``.
_ENCODED_HEAD = b'{"v":1,"kind":"'


@functools.cache
def _schema_of(cls: type) -> dict[str, Any]:
    return json_schema(cls)


def classify(key: str, payload: bytes) -> tuple[str, dict[str, Any] | None]:
    """Schema name and JSON Schema under which a sample on ``key`` is recorded (pure).

    Payloads of the protocol registry (``swarm/**``, ``sim/**``, ``picture/**``) that
    decode get their kind's strict schema ``groundstation.<Class>``; other JSON objects
    :data:`UNKNOWN_JSON_SCHEMA`; anything else ``("", None)``: recorded verbatim on a
    raw channel. A payload as our encoder writes it (kind first) is decoded once, by
    its kind read from the raw head; any other goes through a JSON parse first.
    """
    known = all_payloads()
    if payload[:len(_ENCODED_HEAD)] == _ENCODED_HEAD and keys.space_of(key):
        end = payload.find(b'"', len(_ENCODED_HEAD))
        kind = payload[len(_ENCODED_HEAD):end].decode("ascii", "replace") if end > 0 else ""
        if kind in known:
            try:
                decode(kind, payload)
            except PayloadError:
                pass  # not a valid payload of its kind: classified below, as any other
            else:
                cls = known[kind].cls
                return f"groundstation.{cls.__name__}", _schema_of(cls)
    try:
        doc = json.loads(payload)
    except (ValueError, RecursionError):
        return "", None
    if not isinstance(doc, dict):
        return "", None
    kind = doc.get("kind")
    if keys.space_of(key) and isinstance(kind, str) and kind in known:
        try:
            decode(kind, payload)
        except PayloadError:
            pass
        else:
            cls = known[kind].cls
            return f"groundstation.{cls.__name__}", _schema_of(cls)
    return UNKNOWN_JSON_SCHEMA, dict(_PERMISSIVE, title="UnknownJson")


class McapRecorder:
    """Record every Zenoh sample on some key expressions to an MCAP file (Foxglove opens it).

    One channel per key (topic = the key, message encoding ``json``) and schema: a
    JSON Schema (schema encoding ``jsonschema``) per payload kind, see :func:`classify`.
    Payloads that are not a JSON object are recorded verbatim on a channel of the same
    topic with message encoding :data:`RAW_ENCODING` and no schema. ``log_time`` is the
    receipt time, ``publish_time`` the sample's Zenoh timestamp when the publisher set
    one (else the receipt time), both in ns since the Unix epoch. Zenoh callbacks only
    enqueue; one writer thread writes. Thread-safe; a context manager.

    Parameters
    ----------
    path : str or os.PathLike
        MCAP file to create.
    session : zenoh.Session or None
        Open session to subscribe on; None: only :meth:`record` feeds it (until
        :meth:`listen`).
    key_exprs : sequence of str
        Key expressions to subscribe to.
    clock_ns : callable
        Unix nanoseconds for ``log_time`` (default ``time.time_ns``).
    """

    def __init__(self, path: str | os.PathLike[str], session: Any = None,
                 key_exprs: Sequence[str] = DEFAULT_KEY_EXPRS, *,
                 clock_ns: Callable[[], int] = time.time_ns) -> None:
        from mcap.writer import CompressionType, Writer

        self.path = os.fspath(path)
        self.key_exprs = tuple(key_exprs)
        self._clock_ns = clock_ns
        self._lock = threading.Lock()
        self.counts: Counter[str] = Counter()  # schema name ("raw" for raw) -> messages
        self.dropped: Counter[str] = Counter()  # reason -> samples not recorded
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._queued = 0
        self._closed = False
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, str], int] = {}
        self._sequence: Counter[int] = Counter()
        try:
            self._file = open(self.path, "wb")
        except OSError as exc:
            raise RecordingError(f"{self.path}: cannot create the MCAP file: "
                                 f"{exc.strerror}") from None
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="groundstation McapRecorder")
        self._writer.add_metadata("zenoh", {"key_exprs": " ".join(self.key_exprs),
                                            "started_unix_ns": str(clock_ns())})
        self._thread = threading.Thread(target=self._drain, name="mcap-recorder", daemon=True)
        self._thread.start()
        self._subs = []
        if session is not None:
            self.listen(session)

    def listen(self, session: Any) -> None:
        """Subscribe on ``session`` to :attr:`key_exprs`: record their traffic from now on."""
        for ke in self.key_exprs:
            self._subs.append(session.declare_subscriber(ke, self._on_sample))

    def _on_sample(self, sample: Any) -> None:
        ts = sample.timestamp
        published = ts.get_time_as_ntp64().as_nanos() if ts is not None else None
        self.record(str(sample.key_expr), sample.payload.to_bytes(), publish_time_ns=published)

    def record(self, key: str, payload: bytes, log_time_ns: int | None = None,
               publish_time_ns: int | None = None) -> None:
        """Queue one sample for writing (from any thread; never raises)."""
        log_ns = self._clock_ns() if log_time_ns is None else int(log_time_ns)
        with self._lock:
            if self._closed:
                self.dropped["after close"] += 1
                return
            if len(payload) > MAX_SAMPLE_BYTES:
                self.dropped["too large"] += 1
                return
            if self._queued >= QUEUE_MAX:
                self.dropped["queue full"] += 1
                return
            self._queued += 1
            self._queue.put((key, bytes(payload), log_ns,
                             log_ns if publish_time_ns is None else int(publish_time_ns)))

    def record_encoded(self, topic: str, schema: tuple[str, str, bytes], message_encoding: str,
                       data: bytes, log_time_ns: int | None = None) -> None:
        """Queue one message already encoded under its own schema (from any thread; never
        raises): ``schema`` is ``(name, encoding, data)``, e.g. ``("foxglove.SceneUpdate",
        "protobuf", <FileDescriptorSet>)``; the channel is ``topic`` with ``message_encoding``.
        Counted in :attr:`counts` under the schema name. Used for the Foxglove scene."""
        log_ns = self._clock_ns() if log_time_ns is None else int(log_time_ns)
        with self._lock:
            if self._closed:
                self.dropped["after close"] += 1
                return
            if self._queued >= QUEUE_MAX:
                self.dropped["queue full"] += 1
                return
            self._queued += 1
            self._queue.put((topic, bytes(data), log_ns, log_ns,
                             (schema[0], schema[1], bytes(schema[2]), message_encoding)))

    def _encoded_channel(self, topic: str, schema: tuple[str, str, bytes, str]) -> tuple[int, str]:
        name, encoding, data, message_encoding = schema
        ident_s = f"{encoding}:{name}"
        if ident_s not in self._schemas:
            self._schemas[ident_s] = self._writer.register_schema(name, encoding, data)
        ident = (topic, ident_s)
        if ident not in self._channels:
            self._channels[ident] = self._writer.register_channel(topic, message_encoding,
                                                                  self._schemas[ident_s])
        return self._channels[ident], name

    def _channel(self, key: str, payload: bytes) -> tuple[int, str]:
        name, schema = classify(key, payload)
        if schema is None:
            ident = (key, "")
            if ident not in self._channels:
                self._channels[ident] = self._writer.register_channel(key, RAW_ENCODING, 0)
            return self._channels[ident], "raw"
        if name not in self._schemas:
            self._schemas[name] = self._writer.register_schema(
                name, "jsonschema", json.dumps(schema).encode())
        ident = (key, name)
        if ident not in self._channels:
            self._channels[ident] = self._writer.register_channel(key, "json",
                                                                  self._schemas[name])
        return self._channels[ident], name

    def _drain(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            key, payload, log_ns, pub_ns, *encoded = item
            try:
                channel, name = (self._encoded_channel(key, encoded[0]) if encoded
                                 else self._channel(key, payload))
                self._writer.add_message(channel, log_ns, payload, pub_ns,
                                         self._sequence[channel] & 0xFFFFFFFF)
                self._sequence[channel] += 1
                outcome, bucket = name, self.counts
            except Exception as exc:  # disk full, a time out of range: count, keep going
                outcome, bucket = f"write error: {type(exc).__name__}: {exc}", self.dropped
            with self._lock:
                self._queued -= 1
                bucket[outcome] += 1

    def close(self) -> None:
        """Stop subscribing, write what is queued, finish the file; safe to call twice."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        undeclare_all(self._subs)
        self._queue.put(None)
        self._thread.join()
        try:
            self._writer.finish()
        finally:
            self._file.close()

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
