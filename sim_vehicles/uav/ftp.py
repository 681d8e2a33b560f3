"""MAVLink FTP (FILE_TRANSFER_PROTOCOL, msg 110) for the simulated UAV: no file server, a fast NAK.

The simulator has no file system to offer. A client that tries MAVLink FTP first (MAVProxy's
``param fetch`` asks for ``@PARAM/param.pck``, QGC and MAVSDK list directories) would wait for
its timeout before falling back to PARAM_REQUEST_LIST; answered at once with a NAK
``UnknownCommand`` it falls back at once. Pure: payload bytes in, payload bytes out.

Payload layout (https://mavlink.io/en/services/ftp.html): seq u16, session u8, opcode u8,
size u8, req_opcode u8, burst_complete u8, padding u8, offset u32, data[239], little endian.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

#: FILE_TRANSFER_PROTOCOL.payload length (bytes).
PAYLOAD_LEN = 251
_HEADER = struct.Struct("<HBBBBBBI")
OP_NONE = 0
OP_ACK = 128
OP_NAK = 129
#: MAV_FTP_ERR_UNKNOWNCOMMAND: "Unknown command / opcode".
ERR_UNKNOWN_COMMAND = 7


@dataclass(frozen=True)
class FtpHeader:
    """The fixed header of one FTP payload (the data bytes are not needed here)."""

    seq: int
    session: int
    opcode: int
    size: int
    req_opcode: int
    burst_complete: int
    offset: int


def parse_header(payload: bytes) -> FtpHeader | None:
    """The header of an FTP payload; None if it is shorter than the 12 header bytes."""
    raw = bytes(payload)
    if len(raw) < _HEADER.size:
        return None
    seq, session, opcode, size, req_opcode, burst, _pad, offset = _HEADER.unpack_from(raw)
    return FtpHeader(seq, session, opcode, size, req_opcode, burst, offset)


def is_request(header: FtpHeader) -> bool:
    """True for a client's command (opcodes below ACK); ACK/NAK are a server's replies."""
    return header.opcode < OP_ACK


def reply_payload(request: FtpHeader) -> bytes:
    """The answer to ``request``, :data:`PAYLOAD_LEN` bytes.

    Parameters
    ----------
    request : FtpHeader
        A client's command (see :func:`is_request`).

    Returns
    -------
    bytes
        ``seq`` = request seq + 1 (mod 2**16), the request's session and offset,
        ``req_opcode`` = the request's opcode; ``None`` (opcode 0) is ACKed with no
        data, as the spec asks, every other command NAKed with one data byte,
        :data:`ERR_UNKNOWN_COMMAND`.
    """
    seq = (request.seq + 1) & 0xFFFF
    if request.opcode == OP_NONE:
        head = _HEADER.pack(seq, request.session, OP_ACK, 0, OP_NONE, 0, 0, request.offset)
        data = b""
    else:
        head = _HEADER.pack(seq, request.session, OP_NAK, 1, request.opcode, 0, 0,
                            request.offset)
        data = bytes([ERR_UNKNOWN_COMMAND])
    return (head + data).ljust(PAYLOAD_LEN, b"\0")
