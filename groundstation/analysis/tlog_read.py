"""MAVLink telemetry logs (.tlog) -> :class:`LogData`, fast: one scan, then numpy batches.

:func:`scan_records` walks the records once (8-byte stamp + one MAVLink packet each) and
keeps only their offsets, resynchronising after damage; :func:`decode` then checks the
X.25 checksums and unpacks the payloads of the few message ids the analysis needs with
numpy, one batch per id (field layout and ``crc_extra`` from pymavlink's message classes);
:func:`parse_tlog` turns the batches into per-vehicle positions, neighbour tables, modes
and notes. Only :func:`read_tlog` touches the file system.
"""

from __future__ import annotations

import functools
import re
import struct
from array import array
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from groundstation.analysis.logdata import UNIX, Damage, LogData, VehicleLog
from groundstation.protocol import mavlink_neighbours as nb
from groundstation.protocol.mavlink_codec import C, px4_mode_of_heartbeat

__all__ = ["TlogError", "Batch", "read_tlog", "parse_tlog", "scan_records", "decode",
           "MESSAGE_IDS"]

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


class TlogError(ValueError):
    """A .tlog that cannot be read at all (one line: the file and the reason)."""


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


def read_tlog(path: str | Path, *,
              vehicle_of: Callable[[int], tuple[str, str] | None] | None = None,
              origin_lla: tuple[float, float, float] | None = None,
              vehicle_ids: Sequence[str] = ()) -> LogData:
    """Read one .tlog file; see :func:`parse_tlog` for the parameters and the result.

    Raises
    ------
    TlogError
        When the file cannot be read or holds no MAVLink record at all (damage inside a
        file is reported in ``LogData.damage``, never raised).
    """
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise TlogError(f"{path}: cannot read: {exc.strerror or exc}") from None
    return parse_tlog(data, str(path), vehicle_of=vehicle_of, origin_lla=origin_lla,
                      vehicle_ids=vehicle_ids)


def parse_tlog(data: bytes, source: str, *,
               vehicle_of: Callable[[int], tuple[str, str] | None] | None = None,
               origin_lla: tuple[float, float, float] | None = None,
               vehicle_ids: Sequence[str] = ()) -> LogData:
    """The vehicles' samples in a .tlog's bytes (pure), on the UNIX time base.

    Parameters
    ----------
    data : bytes
        The file's content; ``source`` names it in errors and ``Damage`` entries.
    vehicle_of : callable, optional
        ``system id -> (vehicle id, team)``, or None to ignore that system. By default
        system k is ``("mav<k>", "mav")`` and ids >= 250 (ground stations) are ignored.
    origin_lla : (lat deg, lon deg, alt m), optional
        ENU origin of the positions; by default the first HOME_POSITION of the file, else
        its first GLOBAL_POSITION_INT fix.
    vehicle_ids : sequence of str
        Mission order, to resolve ``nb#<k>`` neighbour-table names.

    Returns
    -------
    LogData
        One VehicleLog per named system: GLOBAL_POSITION_INT fixes (LOCAL_POSITION_NED
        where it sent none), complete neighbour tables, PX4 modes in lower case (else
        ``mode<N>``), notes ``armed``/``disarmed`` (the first state, then each change),
        ``statustext``, ``failsafe``, ``signing_rejected`` and ``tables_incomplete`` (how
        many snapshots were incomplete); ``home_lla``; ``damage``.
    """
    offsets, stretches = scan_records(data)
    if offsets.size == 0:
        raise TlogError(f"{source}: holds no MAVLink records")
    name = _default_vehicle if vehicle_of is None else vehicle_of
    named: dict[int, tuple[str, str]] = {}

    def keep(system_id: int) -> bool:
        v = name(system_id)
        if v is not None:
            named[system_id] = v
        return v is not None

    batches, bad = decode(data, offsets, MESSAGE_IDS, keep_system=keep)
    damage = [Damage(source, o, n, r) for o, n, r in sorted(stretches + bad)]
    home = _first_lla(batches[HOME], "latitude", "longitude", "altitude")
    origin = (origin_lla if origin_lla is not None
              else home or _first_lla(batches[GLOBAL_INT], "lat", "lon", "alt"))
    vehicles: dict[str, VehicleLog] = {}
    for vid in dict.fromkeys(v for v, _ in named.values()):
        sids = np.array([s for s, (v, _) in named.items() if v == vid])
        parts = {k: _rows(b, sids) for k, b in batches.items()}
        if not any(p.size for p in parts.values()):
            continue
        vehicles[vid] = _vehicle(vid, next(t for v, t in named.values() if v == vid), parts,
                                 batches, origin, vehicle_ids, source)
    return LogData(UNIX, vehicles, damage=tuple(damage), home_lla=home)


def _default_vehicle(system_id: int) -> tuple[str, str] | None:
    return None if system_id >= 250 else (f"mav{system_id}", "mav")


# --- the scan --------------------------------------------------------------------------------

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

def _rows(b: Batch, sids: np.ndarray) -> np.ndarray:
    return np.flatnonzero(np.isin(b.system_id, sids))


def _first_lla(b: Batch, *names: str) -> tuple[float, float, float] | None:
    """(lat deg, lon deg, alt m) of a batch's first frame (1e-7 deg, mm fields ``names``)."""
    if not b.offset.size:
        return None
    lat, lon, alt = (int(b.fields[0][k]) for k in names)
    return lat / 1e7, lon / 1e7, alt / 1000.0


_A_M, _F = 6378137.0, 1.0 / 298.257223563
_E2 = _F * (2.0 - _F)


def _ecef(lat_deg: np.ndarray, lon_deg: np.ndarray, alt_m: np.ndarray) -> np.ndarray:
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    n = _A_M / np.sqrt(1.0 - _E2 * np.sin(lat) ** 2)
    return np.stack([(n + alt_m) * np.cos(lat) * np.cos(lon), (n + alt_m) * np.cos(lat)
                     * np.sin(lon), (n * (1.0 - _E2) + alt_m) * np.sin(lat)], axis=-1)


def enu_of_geodetic(lat_deg: np.ndarray, lon_deg: np.ndarray, alt_m: np.ndarray,
                    origin_lla: tuple[float, float, float]) -> np.ndarray:
    """(k, 3) ENU metres of WGS-84 points about ``origin_lla`` (vectorised, pure)."""
    lat0, lon0, alt0 = (float(x) for x in origin_lla)
    d = _ecef(lat_deg, lon_deg, alt_m) - _ecef(np.array(lat0), np.array(lon0), np.array(alt0))
    sl, cl = np.sin(np.radians(lat0)), np.cos(np.radians(lat0))
    so, co = np.sin(np.radians(lon0)), np.cos(np.radians(lon0))
    rot = np.array([[-so, co, 0.0], [-sl * co, -sl * so, cl], [cl * co, cl * so, sl]])
    return d @ rot.T


def _positions(parts: dict[int, np.ndarray], batches: dict[int, Batch],
               origin: tuple[float, float, float] | None) -> tuple[np.ndarray, np.ndarray]:
    g = parts[GLOBAL_INT]
    if g.size and origin is not None:
        b = batches[GLOBAL_INT]
        f = b.fields[g]
        t, p = b.t_s[g], enu_of_geodetic(f["lat"] / 1e7, f["lon"] / 1e7, f["alt"] / 1000.0,
                                         origin)
    else:
        b = batches[LOCAL_NED]
        f = b.fields[parts[LOCAL_NED]]
        t = b.t_s[parts[LOCAL_NED]]
        p = np.stack([f["y"], f["x"], -f["z"]], axis=-1).astype(np.float64).reshape(-1, 3)
    order = np.argsort(t, kind="stable")
    return t[order], p[order]


def _vehicle(vid: str, team: str, parts: dict[int, np.ndarray], batches: dict[int, Batch],
             origin: tuple[float, float, float] | None, vehicle_ids: Sequence[str],
             source: str) -> VehicleLog:
    t, p = _positions(parts, batches, origin)
    table_t, tables, incomplete = _tables(batches[NAMED_FLOAT], parts[NAMED_FLOAT], vehicle_ids)
    modes, notes = _heartbeats(batches[HEARTBEAT], parts[HEARTBEAT])
    st = batches[STATUSTEXT]
    for t_s, raw in zip(st.t_s[parts[STATUSTEXT]].tolist(),
                        st.fields["text"][parts[STATUSTEXT]].tolist(), strict=True):
        text = nb.c_string(raw)
        notes.append((t_s, "statustext", text))
        if "failsafe" in text.lower():
            notes.append((t_s, "failsafe", text))
        if text.startswith("signing:") and "rejected" in text:
            notes.append((t_s, "signing_rejected", text))
    if incomplete:
        notes.append((incomplete[0], "tables_incomplete",
                      f"{len(incomplete)} incomplete neighbour tables"))
    notes.sort(key=lambda n: n[0])
    return VehicleLog(vid, team, t, p, table_t, tables, tuple(modes), tuple(notes), source)


def _heartbeats(b: Batch, rows: np.ndarray) -> tuple[list, list]:
    """Mode changes and armed/disarmed notes from an autopilot's HEARTBEATs."""
    f = b.fields[rows]
    own = f["autopilot"] != C.MAV_AUTOPILOT_INVALID
    f, t = f[own], b.t_s[rows][own]
    order = np.argsort(t, kind="stable")
    f, t = f[order], t[order]
    px4 = f["autopilot"] == C.MAV_AUTOPILOT_PX4
    code = np.where(px4, f["custom_mode"].astype(np.int64), -1 - f["custom_mode"].astype(np.int64))
    modes, notes = [], []
    for k in _changes(code).tolist():
        c = int(code[k])
        name = px4_mode_of_heartbeat(c) if c >= 0 else None
        modes.append((float(t[k]), name.lower() if name else f"mode{c if c >= 0 else -1 - c}"))
    armed = (f["base_mode"] & C.MAV_MODE_FLAG_SAFETY_ARMED) != 0
    for k in _changes(armed).tolist():
        notes.append((float(t[k]), "armed" if armed[k] else "disarmed", ""))
    return modes, notes


def _changes(x: np.ndarray) -> np.ndarray:
    if not x.size:
        return np.zeros(0, np.int64)
    return np.flatnonzero(np.r_[True, x[1:] != x[:-1]])


def _tables(b: Batch, rows: np.ndarray, vehicle_ids: Sequence[str]
            ) -> tuple[np.ndarray, tuple[dict[str, float], ...], list[float]]:
    """Complete neighbour tables (by the rules of ``NeighbourAssembler``) per system, merged
    in time order; and the times of the incomplete snapshots."""
    times, tables, incomplete = [], [], []
    for sid in np.unique(b.system_id[rows]).tolist():
        r = rows[b.system_id[rows] == sid]
        t, got, bad = _system_tables(b.fields[r], b.t_s[r], vehicle_ids)
        times.extend(t)
        tables.extend(got)
        incomplete.extend(bad)
    order = np.argsort(np.asarray(times, np.float64), kind="stable")
    return (np.asarray(times, np.float64)[order], tuple(tables[k] for k in order),
            sorted(incomplete))


def _system_tables(f: np.ndarray, t_s: np.ndarray, vehicle_ids: Sequence[str]
                   ) -> tuple[list[float], list[dict[str, float]], list[float]]:
    count, unresolved, ignored = -1, -2, -3
    names, inverse = np.unique(f["name"], return_inverse=True)
    kinds = [_neighbour(nb.c_string(x), vehicle_ids) for x in names.tolist()]
    ids = sorted({v for k, v in kinds if k == "entry"})
    other = {"count": count, "unresolved": unresolved, "other": ignored}
    codes = np.array([ids.index(v) if k == "entry" else other[k] for k, v in kinds], np.int64)
    cat = codes[inverse.ravel()]
    keep = cat != ignored
    cat, tbm, val, t_s = cat[keep], f["time_boot_ms"][keep], f["value"][keep], t_s[keep]
    if not cat.size:
        return [], [], []
    start = np.r_[True, (tbm[1:] != tbm[:-1]) | (cat[:-1] == count)]
    seg = np.cumsum(start) - 1
    last = np.r_[np.flatnonzero(start)[1:] - 1, cat.size - 1]
    entry = (cat >= 0) & np.isfinite(val)
    width = max(len(ids), 1)
    pairs = np.unique(seg[entry] * width + cat[entry])
    distinct = np.bincount(pairs // width, minlength=last.size)
    n_claimed = val[last].astype(np.float64)
    has_count = cat[last] == count
    finite = np.isfinite(n_claimed)
    valid = has_count & finite & (np.trunc(np.where(finite, n_claimed, -1.0)) == distinct)
    superseded = np.r_[np.ones(last.size - 1, bool), False]
    incomplete = (has_count & ~valid) | (~has_count & (distinct > 0) & superseded)
    take = entry & valid[seg]
    order = np.lexsort((cat[take], seg[take]))
    e_seg, e_cat, e_val = seg[take][order], cat[take][order], val[take][order].astype(np.float64)
    bounds = np.searchsorted(e_seg, np.flatnonzero(valid), side="left").tolist() + [e_seg.size]
    e_cat_l, e_val_l = e_cat.tolist(), e_val.tolist()
    tables = [{ids[c]: v for c, v in zip(e_cat_l[a:z], e_val_l[a:z], strict=True)}
              for a, z in zip(bounds[:-1], bounds[1:], strict=True)]
    return t_s[last[valid]].tolist(), tables, t_s[last[incomplete]].tolist()


def _neighbour(name: str, vehicle_ids: Sequence[str]) -> tuple[str, str]:
    """What a NAMED_VALUE_FLOAT name is: ``("count", "")``, ``("entry", neighbour id)``,
    ``("unresolved", "")`` (a table entry naming no vehicle) or ``("other", "")``."""
    if name == nb.NEIGHBOUR_COUNT:
        return "count", ""
    if name.startswith(nb.NEIGHBOUR_INDEX_PREFIX):
        k = name[len(nb.NEIGHBOUR_INDEX_PREFIX):]
        if k.isdigit() and 1 <= int(k) <= len(vehicle_ids):
            return "entry", vehicle_ids[int(k) - 1]
        return "unresolved", ""
    if name.startswith(nb.NEIGHBOUR_PREFIX):
        vid = name[len(nb.NEIGHBOUR_PREFIX):]
        return ("entry", vid) if vid else ("unresolved", "")
    return "other", ""
