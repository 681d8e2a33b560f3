"""MAVLink 2 codec: the one adapter around pymavlink's common dialect; pure, bytes in and out."""

from __future__ import annotations

import hashlib
import math
import struct
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as C  # noqa: N812 - the dialect's constants, re-exported

from groundstation.protocol.geodesy import enu_to_geodetic, geodetic_to_enu
from groundstation.protocol.tlog import split_frames

__all__ = ["C", "MavlinkCodec", "Received", "CodecCounters", "SigningKeyError",
           "parse_signing_key", "load_signing_key", "signing_timestamp", "enu_to_ned", "ned_to_enu",
           "local_position_ned", "global_position_int", "enu_from_local_position_ned",
           "enu_from_global_position_int",
           "setpoint_local_ned", "command_long", "gcs_heartbeat", "px4_custom_mode",
           "px4_mode_name", "px4_mode_of_heartbeat", "PX4_MODES"]

#: Messages accepted without a signature even when a key is configured (harmless, read-only).
UNSIGNED_ALLOWED = frozenset({C.MAVLINK_MSG_ID_HEARTBEAT, C.MAVLINK_MSG_ID_RADIO_STATUS})
#: MAVLink signing timestamps count 10 microsecond units since 2015-01-01T00:00:00Z.
SIGNING_EPOCH_UNIX_S = 1420070400
#: A new signed stream: newer than any stamp accepted before a restart, a minute behind ours
#: at most (_verify).
_NEW_STREAM_LAG = 60 * 100_000
_SIG_LEN = C.MAVLINK_SIGNATURE_BLOCK_LEN


class SigningKeyError(ValueError):
    """A signing key file or string is not 64 hexadecimal characters (32 bytes)."""


def parse_signing_key(text: str, source: str = "<key>") -> bytes:
    """64 hex characters (surrounding whitespace ignored) -> the 32-byte MAVLink 2 secret key."""
    s = text.strip()
    if len(s) != 64:
        raise SigningKeyError(f"{source}: signing key must be 64 hex characters, got {len(s)}")
    try:
        return bytes.fromhex(s)
    except ValueError:
        raise SigningKeyError(f"{source}: signing key is not hexadecimal") from None


def load_signing_key(path: str | Path) -> bytes:
    """Read a key file holding 64 hex characters; raises :class:`SigningKeyError`."""
    p = Path(path)
    try:
        text = p.read_text(encoding="ascii")
    except (OSError, UnicodeDecodeError) as exc:
        raise SigningKeyError(f"{p}: cannot read signing key: {exc}") from None
    return parse_signing_key(text, str(p))


def signing_timestamp(unix_s: float) -> int:
    """MAVLink 2 signing timestamp (10 us units since 2015-01-01) of a Unix time."""
    return max(0, int((unix_s - SIGNING_EPOCH_UNIX_S) * 100_000))


@dataclass(frozen=True)
class Received:
    """One accepted frame: the decoded pymavlink message and who sent it, how it was signed."""

    message: Any
    system_id: int
    component_id: int
    signed: bool

    @property
    def name(self) -> str:
        """Message name, e.g. ``"COMMAND_LONG"``."""
        return self.message.get_type()

    @property
    def msg_id(self) -> int:
        return self.message.get_msgId()


@dataclass
class CodecCounters:
    """What the parser did with incoming frames (mutable running totals)."""

    accepted: int = 0
    malformed: int = 0
    unknown: int = 0
    rejected_unsigned: int = 0  # unsigned frames a signing endpoint refused (wanted or not)
    rejected_bad_signature: int = 0  # the signature does not verify with our key
    rejected_replayed: int = 0  # a verified stamp at or below its stream's last accepted one
    rejected_stale_stream: int = 0  # a new stream older than the start's stamps, or a minute
    skipped: int = 0  # signed (or unsigned-allowed) frames of ids nobody here reads (``wanted``)

    @property
    def rejected(self) -> int:
        """Every refused frame: unsigned, badly signed, replayed, stale new stream."""
        return (self.rejected_unsigned + self.rejected_bad_signature + self.rejected_replayed
                + self.rejected_stale_stream)


class MavlinkCodec:
    """Encoder and datagram parser for one MAVLink 2 endpoint, with optional signing.

    Parameters
    ----------
    system_id, component_id : int
        Our MAVLink address, stamped on every encoded frame.
    key : bytes or None
        32-byte secret key. With a key every outgoing frame is signed and incoming
        frames must carry a valid signature, except ``unsigned_allowed`` ids.
    link_id : int
        Signing link id (0-255) of our outgoing stream.
    timestamp : int
        Initial signing timestamp (see :func:`signing_timestamp`); it only grows.
    wanted : iterable of int, optional
        Message ids the caller reads. Frames of other ids are counted by their header
        alone: no decode, no signature check (a ground station's receive path at 10,000
        frames a second): in ``counters.skipped``, or in ``counters.rejected_unsigned``
        when a signing endpoint sees the header's signed flag unset. None: every frame.
    accepted_timestamp : int
        The last signing timestamp accepted before (a restarted vehicle's persisted
        :attr:`accepted_timestamp`): every stream new to this endpoint must be newer.
    """

    def __init__(self, system_id: int, component_id: int, *, key: bytes | None = None,
                 link_id: int = 0, timestamp: int = 0,
                 unsigned_allowed: Iterable[int] = UNSIGNED_ALLOWED,
                 wanted: Iterable[int] | None = None, accepted_timestamp: int = 0) -> None:
        if key is not None and len(key) != 32:
            raise SigningKeyError(f"signing key must be 32 bytes, got {len(key)}")
        self.key = key
        self.unsigned_allowed = frozenset(unsigned_allowed)
        self.counters = CodecCounters()
        self._tx = C.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        if key is not None:
            self._tx.signing.secret_key = key
            self._tx.signing.link_id = link_id & 0xFF
            self._tx.signing.timestamp = max(timestamp, accepted_timestamp)
            self._tx.signing.sign_outgoing = True
        self._rx = C.MAVLink(None)
        self._rx.robust_parsing = True
        self._streams: dict[tuple[int, int, int], int] = {}
        self._accepted_max = max(0, int(accepted_timestamp))
        self._floor = self._accepted_max
        self.wanted = None if wanted is None else frozenset(wanted)

    @property
    def system_id(self) -> int:
        return self._tx.srcSystem

    @property
    def accepted_timestamp(self) -> int:
        """The newest signing timestamp accepted from any stream (or given at start): what a
        vehicle persists so that, restarted, it refuses replays of what it heard before."""
        return self._accepted_max

    @staticmethod
    def build(name: str, **fields: Any) -> Any:
        """A message of the common dialect by name: ``build("HEARTBEAT", type=..., ...)``."""
        cls = getattr(C, f"MAVLink_{name.lower()}_message", None)
        if cls is None:
            raise ValueError(f"no MAVLink message {name!r} in the common dialect")
        return cls(**fields)

    def encode(self, message: Any, now_unix_s: float | None = None) -> bytes:
        """Frame ``message`` (MAVLink 2, signed when a key is set); ``now`` advances the stamp."""
        if self.key is not None and now_unix_s is not None:
            s = self._tx.signing
            s.timestamp = max(s.timestamp, signing_timestamp(now_unix_s))
        buf = message.pack(self._tx)
        self._tx.seq = (self._tx.seq + 1) % 256
        return bytes(buf)

    def parse(self, datagram: bytes) -> list[Received]:
        """Decode every frame in one datagram; bad frames are counted and dropped, never raised."""
        out: list[Received] = []
        data = bytes(datagram)
        if not data:  # an empty datagram is no frame: dropped like any other damage, counted
            self.counters.malformed += 1
            return out
        if self.wanted is not None:
            data = self._keep_wanted(data)
        try:
            msgs = self._rx.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - a parser must survive any input
            msgs = []
            self.counters.malformed += 1
        if self._rx.buf_len() > 0:  # a frame cut short by the datagram's end
            self.counters.malformed += 1
        self._rx.buf = bytearray()
        self._rx.buf_index = 0
        self._rx.expected_length = C.HEADER_LEN_V1 + 2
        self._rx.have_prefix_error = False
        for m in msgs:
            r = self._accept(m)
            if r is not None:
                out.append(r)
        return out

    def _keep_wanted(self, data: bytes) -> bytes:
        """The frames of ``data`` with a wanted id (MAVLink 2 header bytes 7-9, little
        endian); a datagram that does not split into whole frames is kept as it is, so
        that the parser counts its damage."""
        frames, junk = split_frames(data)
        if junk:
            return data
        kept = []
        for f in frames:
            v2 = f[0] == 0xFD
            msg_id = (f[7] | f[8] << 8 | f[9] << 16) if v2 else f[5]
            if msg_id in self.wanted:
                kept.append(f)
            elif (self.key is not None and not (v2 and f[2] & C.MAVLINK_IFLAG_SIGNED)
                  and msg_id not in self.unsigned_allowed):
                self.counters.rejected_unsigned += 1  # the header says it all: no crypto
            else:
                self.counters.skipped += 1
        return b"".join(kept)

    def _accept(self, m: Any) -> Received | None:
        if isinstance(m, C.MAVLink_bad_data):
            self.counters.malformed += 1
            return None
        if isinstance(m, C.MAVLink_unknown):
            self.counters.unknown += 1
            return None
        hdr = m.get_header()
        signed = bool(hdr.incompat_flags & C.MAVLINK_IFLAG_SIGNED)
        if self.key is not None:
            if signed:
                refusal = self._verify(bytes(m.get_msgbuf()), hdr.srcSystem, hdr.srcComponent)
                if refusal is not None:
                    setattr(self.counters, refusal, getattr(self.counters, refusal) + 1)
                    return None
            elif m.get_msgId() not in self.unsigned_allowed:
                self.counters.rejected_unsigned += 1
                return None
        self.counters.accepted += 1
        return Received(m, hdr.srcSystem, hdr.srcComponent, signed and self.key is not None)

    def _verify(self, buf: bytes, system_id: int, component_id: int) -> str | None:
        """Check a signed frame's signature, then its timestamp (replay protection); None
        when it verifies, else the name of the counter of its refusal.

        A known (link id, system, component) stream's stamp must grow. A new one must be
        newer than ``accepted_timestamp`` at the start (what was heard before a restart) and
        at most a minute behind our stamp (the MAVLink C library's rule), so a live client a
        little behind another stream (its first frame relayed by a forward) is taken."""
        if len(buf) < _SIG_LEN + 12:
            return "rejected_bad_signature"
        digest = hashlib.sha256(self.key + buf[:-6]).digest()[:6]
        if digest != buf[-6:]:  # checked first: a forged frame cannot poison the stamps
            return "rejected_bad_signature"
        link_id = buf[-_SIG_LEN]
        lo, hi = struct.unpack("<IH", buf[-12:-6])
        stamp = lo + (hi << 32)
        key = (link_id, system_id, component_id)
        last = self._streams.get(key)
        if last is not None and stamp <= last:
            return "rejected_replayed"
        if last is None and (stamp <= self._floor
                             or stamp + _NEW_STREAM_LAG < self._tx.signing.timestamp):
            return "rejected_stale_stream"
        self._streams[key] = stamp
        self._accepted_max = max(self._accepted_max, stamp)
        self._tx.signing.timestamp = max(self._tx.signing.timestamp, stamp)
        return None


# --- frames: mission ENU (x east, y north, z up) <-> MAVLink local NED ---------------------

def enu_to_ned(v_enu: Sequence[float]) -> tuple[float, float, float]:
    """ENU vector -> NED: north = y, east = x, down = -z."""
    x, y, z = (float(c) for c in v_enu)
    return y, x, -z


def ned_to_enu(v_ned: Sequence[float]) -> tuple[float, float, float]:
    """NED vector -> ENU: x = east, y = north, z = -down."""
    n, e, d = (float(c) for c in v_ned)
    return e, n, -d


def local_position_ned(time_boot_ms: int, position_enu_m: Sequence[float],
                       velocity_enu_m_s: Sequence[float]) -> Any:
    """LOCAL_POSITION_NED of a mission ENU position and velocity (about the mission origin)."""
    n, e, d = enu_to_ned(position_enu_m)
    vn, ve, vd = enu_to_ned(velocity_enu_m_s)
    return C.MAVLink_local_position_ned_message(time_boot_ms & 0xFFFFFFFF, n, e, d, vn, ve, vd)


def enu_from_local_position_ned(msg: Any) -> tuple[float, float, float]:
    """Mission ENU position (m) of a LOCAL_POSITION_NED message."""
    return ned_to_enu((msg.x, msg.y, msg.z))


def _clamp_int(v: float, bits: int) -> int:
    """``round(v)`` clamped to a signed ``bits``-bit field (NaN -> 0): never a packing error."""
    if math.isnan(v):
        return 0
    top = (1 << (bits - 1)) - 1
    return int(max(-top - 1, min(top, round(max(-1e300, min(1e300, v))))))


def _clamp_i16(v: float) -> int:
    return _clamp_int(v, 16)


def global_position_int(time_boot_ms: int, position_enu_m: Sequence[float],
                        velocity_enu_m_s: Sequence[float], origin: Any,
                        heading_deg: float | None = None) -> Any:
    """GLOBAL_POSITION_INT of a mission ENU point: WGS-84 about ``origin`` (lat/lon/alt fields).

    ``alt`` is the origin's altitude plus z and ``relative_alt`` is z, both in mm;
    velocities are NED cm/s; heading in cdeg, or UINT16_MAX when unknown.
    """
    lat, lon, alt = enu_to_geodetic(np.asarray(position_enu_m, dtype=float),
                                    origin.lat_deg, origin.lon_deg, origin.alt_m)
    vn, ve, vd = enu_to_ned(velocity_enu_m_s)
    hdg = (65535 if heading_deg is None or not math.isfinite(heading_deg)
           else int(round(heading_deg % 360.0 * 100)) % 36000)
    return C.MAVLink_global_position_int_message(
        time_boot_ms & 0xFFFFFFFF, _clamp_int(lat * 1e7, 32), _clamp_int(lon * 1e7, 32),
        _clamp_int(alt * 1000, 32), _clamp_int(float(position_enu_m[2]) * 1000, 32),
        _clamp_i16(vn * 100), _clamp_i16(ve * 100), _clamp_i16(vd * 100), hdg)


def enu_from_global_position_int(msg: Any, origin: Any) -> tuple[float, float, float]:
    """Mission ENU position (m) of a GLOBAL_POSITION_INT message about ``origin``."""
    p = geodetic_to_enu(msg.lat / 1e7, msg.lon / 1e7, msg.alt / 1000.0,
                        origin.lat_deg, origin.lon_deg, origin.alt_m)
    return float(p[0]), float(p[1]), float(p[2])


def setpoint_local_ned(target_system: int, position_enu_m: Sequence[float],
                       yaw_rad: float | None = None, time_boot_ms: int = 0) -> Any:
    """SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED, position only) to a mission ENU point,
    as MAVSDK's offboard ``set_position_ned`` sends it; stream it at >= 2 Hz (PX4 offboard)."""
    n, e, d = enu_to_ned(position_enu_m)
    mask = (C.POSITION_TARGET_TYPEMASK_VX_IGNORE | C.POSITION_TARGET_TYPEMASK_VY_IGNORE
            | C.POSITION_TARGET_TYPEMASK_VZ_IGNORE | C.POSITION_TARGET_TYPEMASK_AX_IGNORE
            | C.POSITION_TARGET_TYPEMASK_AY_IGNORE | C.POSITION_TARGET_TYPEMASK_AZ_IGNORE
            | C.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
    if yaw_rad is None:
        mask |= C.POSITION_TARGET_TYPEMASK_YAW_IGNORE
    return C.MAVLink_set_position_target_local_ned_message(
        time_boot_ms & 0xFFFFFFFF, target_system, 1, C.MAV_FRAME_LOCAL_NED, mask, n, e, d,
        0, 0, 0, 0, 0, 0, 0.0 if yaw_rad is None else float(yaw_rad), 0)


def command_long(target_system: int, command: int, *params: float,
                 target_component: int = 1) -> Any:
    """COMMAND_LONG with up to 7 params (the rest NaN, "unused", as MAVSDK sends them)."""
    if len(params) > 7:
        raise ValueError(f"COMMAND_LONG has 7 params, got {len(params)}")
    p = [float(x) for x in params] + [math.nan] * (7 - len(params))
    return C.MAVLink_command_long_message(target_system, target_component, command, 0, *p)


def gcs_heartbeat() -> Any:
    """HEARTBEAT of a ground station (MAV_TYPE_GCS, no autopilot)."""
    return C.MAVLink_heartbeat_message(C.MAV_TYPE_GCS, C.MAV_AUTOPILOT_INVALID, 0, 0,
                                       C.MAV_STATE_ACTIVE, 3)


# --- PX4 flight modes in HEARTBEAT.custom_mode ------------------------------------------

#: PX4 (main_mode, sub_mode) by MAVSDK/QGC flight-mode name.
PX4_MODES: Mapping[str, tuple[int, int]] = {
    "MANUAL": (1, 0), "ALTCTL": (2, 0), "POSCTL": (3, 0), "ACRO": (5, 0), "OFFBOARD": (6, 0),
    "STABILIZED": (7, 0), "READY": (4, 1), "TAKEOFF": (4, 2), "HOLD": (4, 3),
    "MISSION": (4, 4), "RTL": (4, 5), "LAND": (4, 6),
}


def px4_custom_mode(name: str) -> int:
    """HEARTBEAT.custom_mode of a PX4 mode: ``main << 16 | sub << 24``."""
    main, sub = PX4_MODES[name]
    return (main << 16) | (sub << 24)


def px4_mode_of_heartbeat(custom_mode: int) -> str | None:
    """The PX4 mode name of HEARTBEAT.custom_mode (None if unknown)."""
    return px4_mode_name((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)


def px4_mode_name(main_mode: int, sub_mode: int = 0) -> str | None:
    """The PX4 mode name of a (main, sub) pair, as DO_SET_MODE's param2/param3 carry it."""
    for name, (m, s) in PX4_MODES.items():
        if m == main_mode and (s == sub_mode or (m != 4 and sub_mode == 0)):
            return name
    if main_mode == 4 and sub_mode == 0:
        return "HOLD"  # bare AUTO: PX4 picks loiter
    return None


