"""MAVLink telemetry log (.tlog) records -> numpy batches (pure): one scan, checked frames.

:func:`scan_records` walks the records once (8-byte stamp + one MAVLink packet each) and
keeps only their offsets, resynchronising after damage; :func:`decode` then checks the
X.25 checksums and unpacks the payloads of the few message ids the analysis needs with
numpy, one batch per id (field layout and ``crc_extra`` from pymavlink's message classes).
"""

from __future__ import annotations

import functools
import re
import struct
from array import array
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from groundstation.protocol.mavlink_codec import C

__all__ = ["Batch", "scan_records", "decode", "MESSAGE_IDS"]

HEARTBEAT, LOCAL_NED, GLOBAL_INT = 0, 32, 33
HOME, NAMED_FLOAT, STATUSTEXT = 242, 251, 253
#: The message ids the reader decodes.
MESSAGE_IDS = (HEARTBEAT, LOCAL_NED, GLOBAL_INT, HOME, NAMED_FLOAT, STATUSTEXT)
_DAY_US = 86_400 * 1_000_000
_MAGIC = re.compile(b"[\xfd\xfe]")
_STAMP = struct.Struct(">Q").unpack_from
_CTYPES = {"uint8_t": "u1", "int8_t": "i1", "uint16_t": "<u2", "int16_t": "<i2",
           "uint32_t": "<u4", "int32_t": "<i4", "uint64_t": "<u8", "int64_t": "<i8",
           "float": "<f4", "double": "<f8"}


@dataclass(frozen=True)
class Batch:
    """Every intact frame of one message id: ``offset`` (k,) record offsets in the file,
    ``t_s`` (k,) record stamps in Unix seconds (link bits cleared), ``system_id`` and
    ``component_id`` (k,), ``fields`` (k,) a structured array named as pymavlink names
    the message's fields (truncated MAVLink 2 payloads zero-padded)."""

    msg_id: int
    offset: np.ndarray
    t_s: np.ndarray
    system_id: np.ndarray
    component_id: np.ndarray
    fields: np.ndarray


def _plausible(data: bytes, i: int, prev_us: int | None) -> int:
    """Size of a plausible record at ``i`` (a magic, fits the file, stamp within a day of
    ``prev_us``), else 0."""
    if i < 0 or i + 11 > len(data) or data[i + 8] not in (0xFD, 0xFE):
        return 0
    v2 = data[i + 8] == 0xFD
    size = data[i + 9] + ((33 if data[i + 10] & 1 else 20) if v2 else 16)
    if i + size > len(data):
        return 0
    if prev_us is not None and abs(_STAMP(data, i)[0] - prev_us) > _DAY_US:
        return 0
    return size


def _checksum(data: bytes, i: int) -> bool | None:
    """Whether the frame of the record at ``i`` passes its X.25 checksum (None: an id
    outside the common dialect, so it cannot be checked). Scalar: only for resyncing."""
    v2 = data[i + 8] == 0xFD
    mid = int.from_bytes(data[i + 15:i + 18], "little") if v2 else data[i + 13]
    cls = C.mavlink_map.get(mid)
    if cls is None:
        return None
    end = i + (18 if v2 else 14) + data[i + 9]
    crc = _x25(np.frombuffer(data, np.uint8, end - i - 9, i + 9)[:, None], cls.crc_extra)
    return int(crc[0]) == int.from_bytes(data[end:end + 2], "little")


def _resync(data: bytes, start: int, prev_us: int | None) -> int | None:
    """The first ``j >= start`` holding a plausible record (its checksum good where it can
    be checked) followed by another plausible record, or ending the file (then its stamp
    within a day of ``prev_us``, or its checksum checked); None if there is none."""
    n = len(data)
    for hit in _MAGIC.finditer(data, start + 8):
        j = hit.start() - 8
        size = _plausible(data, j, prev_us)
        if not size:
            continue
        crc = _checksum(data, j)
        if crc is False:
            continue
        if j + size == n:
            if prev_us is not None or crc:
                return j
        elif _plausible(data, j + size, _STAMP(data, j)[0]):
            return j
    return None


def scan_records(data: bytes) -> tuple[np.ndarray, list[tuple[int, int, str]]]:
    """Offsets (int64, increasing) of the records of a .tlog, and its damaged stretches
    ``(offset, skipped bytes, reason)``. A stretch that is no record (bad magic, a length
    running past the end, a stamp more than a day from the previous record's) is skipped
    up to the next plausible record (pure)."""
    n = len(data)
    offsets = array("q")
    damage: list[tuple[int, int, str]] = []
    i = _resync(data, 0, None)
    if i is None:
        return np.zeros(0, np.int64), ([(0, n, "no MAVLink record")] if n else [])
    if i > 0:
        damage.append((0, i, "no MAVLink record"))
    prev = _STAMP(data, i)[0]
    append, stamp = offsets.append, _STAMP
    while i < n:
        if i + 11 <= n:
            m = data[i + 8]
            if m == 0xFD:
                size = data[i + 9] + (33 if data[i + 10] & 1 else 20)
            elif m == 0xFE:
                size = data[i + 9] + 16
            else:
                size = 0
            if size and i + size <= n:
                t = stamp(data, i)[0]
                if -_DAY_US <= t - prev <= _DAY_US:
                    append(i)
                    prev = t
                    i += size
                    continue
                reason = "timestamp more than a day from the previous record's"
            elif size:
                reason = "length runs past the end of the file"
            else:
                reason = "no MAVLink magic"
        else:
            reason = "truncated record at the end of the file"
        j = _resync(data, i + 1, prev)
        if j is None:  # nothing within a day of the last good stamp: the clock may have jumped
            j = _resync(data, i, None)
            if j is not None and j == i:
                prev = stamp(data, i)[0]
                continue
        if j is None and reason.startswith("length"):
            reason = "truncated record at the end of the file"
        damage.append((i, (n if j is None else j) - i, reason))
        if j is None:
            break
        i, prev = j, stamp(data, j)[0]
    return np.frombuffer(offsets, np.int64).copy(), damage


# --- batch decoding --------------------------------------------------------------------------

@functools.cache
def _dtype(cls: type) -> np.dtype:
    """numpy layout of a pymavlink message class's payload (wire order, full length)."""
    fields = []
    for j, fname in enumerate(cls.ordered_fieldnames):  # array_lengths: wire order
        ctype = cls.fieldtypes[cls.fieldnames.index(fname)].replace("_mavlink_version", "")
        n = cls.array_lengths[j]
        if ctype == "char":
            fields.append((fname, f"S{max(n, 1)}"))
        else:
            fields.append((fname, _CTYPES[ctype], (n,)) if n else (fname, _CTYPES[ctype]))
    dt = np.dtype(fields)
    if dt.itemsize != cls.unpacker.size:
        raise AssertionError(f"{cls.msgname}: layout {dt.itemsize} != {cls.unpacker.size} bytes")
    return dt


def _window(u8: np.ndarray, start: np.ndarray, width: int) -> np.ndarray:
    """(k, width) bytes from each ``start``, zeros past the end of ``u8``."""
    short = start > u8.size - width
    if not short.any():
        return sliding_window_view(u8, width)[start]
    out = np.zeros((start.size, width), np.uint8)
    for r in np.flatnonzero(short).tolist():
        tail = u8[start[r]:start[r] + width]
        out[r, :tail.size] = tail
    if not short.all():
        out[~short] = sliding_window_view(u8, width)[start[~short]]
    return out


def _x25(cols: np.ndarray, crc_extra: int) -> np.ndarray:
    """MAVLink's X.25 checksum of each column of ``cols`` (L, k) followed by ``crc_extra``."""
    crc = np.full(cols.shape[1], 0xFFFF, np.uint16)
    for b in [*cols, np.uint8(crc_extra)]:
        tmp = b ^ crc.astype(np.uint8)
        tmp ^= tmp << 4
        t = tmp.astype(np.uint16)
        crc = (crc >> 8) ^ (t << 8) ^ (t << 3) ^ (t >> 4)
    return crc


def decode(data: bytes, offsets: np.ndarray, msg_ids: Sequence[int], *,
           keep_system: Callable[[int], bool] | None = None
           ) -> tuple[dict[int, Batch], list[tuple[int, int, str]]]:
    """Check and unpack the frames of ``msg_ids`` (of the common dialect) at the record
    ``offsets`` (pure); ``keep_system(system id)``, asked once per system of the file,
    may leave systems out. Returns one :class:`Batch` per id (empty when none) and the
    frames dropped for a failed checksum as ``(offset, record bytes, reason)``."""
    u8 = np.frombuffer(data, np.uint8)
    h = _window(u8, np.asarray(offsets, np.int64), 18)  # stamp and MAVLink 1/2 header
    v2 = h[:, 8] == 0xFD
    msgid = np.where(v2, h[:, 15].astype(np.int32) | (h[:, 16].astype(np.int32) << 8)
                     | (h[:, 17].astype(np.int32) << 16), h[:, 13])
    keep = np.isin(msgid, msg_ids)
    if keep_system is not None:
        sysid = np.where(v2, h[:, 13], h[:, 11])
        present = np.flatnonzero(np.bincount(sysid, minlength=256)).tolist()
        keep &= np.isin(sysid, [s for s in present if keep_system(s)])
    del h
    sel, v2, msgid = np.asarray(offsets, np.int64)[keep], v2[keep], msgid[keep]
    out: dict[int, Batch] = {}
    bad: list[tuple[int, int, str]] = []
    for mid in msg_ids:
        cls = C.mavlink_map[mid]
        dt = _dtype(cls)
        rows = msgid == mid
        off, is2 = sel[rows], v2[rows]
        plen = u8[off + 9].astype(np.int64)
        head = np.where(is2, 10, 6)
        ok = np.zeros(off.size, bool)
        cover = head - 1 + plen
        for width in np.unique(cover):
            r = np.flatnonzero(cover == width)
            cols = np.ascontiguousarray(_window(u8, off[r] + 9, int(width) + 2).T)
            stored = cols[-2].astype(np.uint16) | (cols[-1].astype(np.uint16) << 8)
            ok[r] = _x25(cols[:-2], cls.crc_extra) == stored
        signed = is2 & ((u8[off + 10] & 1) == 1)
        size = cover + 11 + np.where(signed, 13, 0)
        bad.extend((o, z, f"checksum failed ({cls.msgname})")
                   for o, z in zip(off[~ok].tolist(), size[~ok].tolist(), strict=True))
        off, is2, plen, head = off[ok], is2[ok], plen[ok], head[ok]
        pay = _window(u8, off + 8 + head, dt.itemsize)
        pay[np.arange(dt.itemsize)[None, :] >= plen[:, None]] = 0
        stamps = np.ascontiguousarray(_window(u8, off, 8)).view(">u8").ravel()
        out[mid] = Batch(mid, off, (stamps & ~np.uint64(3)).astype(np.float64) / 1e6,
                         u8[off + np.where(is2, 13, 11)], u8[off + np.where(is2, 14, 12)],
                         np.ascontiguousarray(pay).view(dt).ravel())
    bad.sort()
    return out, bad


# --- per vehicle -----------------------------------------------------------------------------

