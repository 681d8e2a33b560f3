"""MAVLink telemetry log (.tlog) framing, as MAVProxy writes it (pure): packets and record stamps.

A .tlog record is an 8-byte big-endian unsigned timestamp, microseconds since the Unix
epoch, followed by one raw MAVLink packet (v1 ``0xFE`` or v2 ``0xFD``, signature
included). MAVProxy keeps its link number in the stamp's two low bits.
"""

from __future__ import annotations

import struct


def split_frames(data: bytes) -> tuple[list[bytes], int]:
    """Split a datagram into its MAVLink packets (v1 ``0xFE``, v2 ``0xFD``, signature
    included) by their headers; returns the packets and the number of bytes that were
    no (complete) packet. Checksums are the reader's business, not checked here (pure)."""
    frames: list[bytes] = []
    junk = i = 0
    n = len(data)
    while i < n:
        magic = data[i]
        if magic in (0xFD, 0xFE) and i + 2 < n:
            size = data[i + 1] + (12 + (13 if data[i + 2] & 0x01 else 0) if magic == 0xFD else 8)
            if i + size <= n:
                frames.append(bytes(data[i:i + size]))
                i += size
                continue
        junk += 1
        i += 1
    return frames, junk


def record_stamp(t_unix_s: float, link: int | None = None) -> bytes:
    """The 8-byte stamp of a record at Unix time ``t_unix_s``; ``link`` (0-3) replaces the
    two low bits. ValueError for a time that is no Unix time or a link out of range."""
    t = float(t_unix_s)
    if not 0.0 <= t < 2.0 ** 64 / 1e6:
        raise ValueError(f"tlog: timestamp {t} s is not a Unix time")
    usec = int(round(t * 1e6))
    if link is not None:
        if not 0 <= link <= 3:
            raise ValueError(f"tlog: link {link} is not in 0..3")
        usec = (usec & ~3) | link
    return struct.pack(">Q", usec)
