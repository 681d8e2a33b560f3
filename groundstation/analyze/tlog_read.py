"""MAVLink telemetry logs (.tlog) -> :class:`LogData`: the batches of
:mod:`groundstation.analyze.tlog_frames` turned into per-vehicle positions, neighbour
tables, modes and notes. Only :func:`read_tlog` touches the file system.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from groundstation.analyze.logdata import UNIX, Damage, LogData, VehicleLog
from groundstation.analyze.tlog_frames import (
    GLOBAL_INT,
    HEARTBEAT,
    HOME,
    LOCAL_NED,
    MESSAGE_IDS,
    NAMED_FLOAT,
    STATUSTEXT,
    Batch,
    decode,
    scan_records,
)
from groundstation.protocol import mavlink_neighbours as nb
from groundstation.protocol.mavlink_codec import C, px4_mode_of_heartbeat

__all__ = ["TlogError", "Batch", "read_tlog", "parse_tlog", "scan_records", "decode",
           "MESSAGE_IDS"]


class TlogError(ValueError):
    """A .tlog that cannot be read at all (one line: the file and the reason)."""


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
