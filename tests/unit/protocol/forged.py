"""What a peer may send on a key its credential allows: payloads built from an honest one with
one field forged (through JSON, as a peer writes it), and an in-memory Zenoh session that
delivers them to a reader's real subscriptions (shared by the readers' tests)."""

from __future__ import annotations

import json
import math
from typing import Any

import zenoh

from groundstation.protocol.payload import encode

#: The non-finite numbers JSON peers write (Python's json writes NaN and Infinity tokens) and a
#: finite one no robot reaches.
NUMBERS = {"nan": math.nan, "+inf": math.inf, "-inf": -math.inf, "1e200": 1e200}


def forged(msg: Any, field: str, value: Any, index: int | None = None) -> bytes:
    """``msg`` encoded, with ``field`` (its component ``index`` for a vector) set to ``value``."""
    doc = json.loads(encode(msg))
    if index is None:
        doc[field] = value
    else:
        doc[field][index] = value
    return json.dumps(doc, allow_nan=True).encode()


class _Payload:
    def __init__(self, data: bytes) -> None:
        self._data = data

    def to_bytes(self) -> bytes:
        return self._data


class _Sample:
    def __init__(self, key: str, data: bytes) -> None:
        self.key_expr, self.payload, self.kind = key, _Payload(data), zenoh.SampleKind.PUT


class _Entity:
    def __init__(self, session: FakeSession, key: str, callback=None) -> None:
        self.session, self.key, self.callback = session, key, callback

    def put(self, data: bytes) -> None:
        self.session.sent.append((self.key, bytes(data)))

    def undeclare(self) -> None:
        if self in self.session.subs:
            self.session.subs.remove(self)


class _Liveliness:
    def __init__(self, session: FakeSession) -> None:
        self.session = session

    def declare_subscriber(self, key: str, callback, **_: Any) -> _Entity:
        return _Entity(self.session, key, callback)

    def declare_token(self, key: str) -> _Entity:
        return _Entity(self.session, key)


class FakeSession:
    """The part of ``zenoh.Session`` the readers use; :meth:`deliver` hands a sample to every
    subscriber whose key expression intersects its key, on the caller's thread."""

    def __init__(self) -> None:
        self.subs: list[_Entity] = []
        self.sent: list[tuple[str, bytes]] = []

    def declare_publisher(self, key: str, **_: Any) -> _Entity:
        return _Entity(self, key)

    def declare_subscriber(self, key: str, callback, **_: Any) -> _Entity:
        sub = _Entity(self, key, callback)
        self.subs.append(sub)
        return sub

    def liveliness(self) -> _Liveliness:
        return _Liveliness(self)

    def deliver(self, key: str, data: bytes) -> int:
        """Deliver one sample; returns how many subscribers it reached."""
        hit = [s for s in self.subs if zenoh.KeyExpr(s.key).intersects(zenoh.KeyExpr(key))]
        for s in hit:
            s.callback(_Sample(key, data))
        return len(hit)
