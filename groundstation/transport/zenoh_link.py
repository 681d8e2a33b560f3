"""Zenoh sessions for the project: peer mode, loopback, no multicast scouting; thin helpers."""

from __future__ import annotations

import json
import logging
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import zenoh

#: Listen endpoint when none is given: loopback, a free port chosen by the OS.
DEFAULT_LISTEN = "tcp/127.0.0.1:0"
#: The same for a secured session (``security`` given): TLS.
DEFAULT_TLS_LISTEN = "tls/127.0.0.1:0"

log = logging.getLogger(__name__)


class ZenohLinkError(RuntimeError):
    """A Zenoh session could not be configured or opened; the message says why."""


MODES = ("peer", "client")


def zenoh_config(listen: Sequence[str] | None = None,
                 connect: Sequence[str] | None = None, mode: str = "peer",
                 security: Mapping[str, Any] | None = None) -> zenoh.Config:
    """Configuration of a project session.

    Parameters
    ----------
    listen : sequence of str or None
        Endpoints to listen on (e.g. ``tcp/127.0.0.1:7447``); None or empty:
        :data:`DEFAULT_LISTEN` (loopback, random free port; read the real one
        with :func:`listen_locators`).
    connect : sequence of str or None
        Endpoints to connect to (other peers or a zenohd router).
    mode : str
        "peer" (default: no router needed) or "client" (through a zenohd router
        given in ``connect``; a client does not listen).
    security : mapping or None
        Configuration sections ``{path: value}`` that secure the session (TLS, mutual
        TLS, access control: ``groundstation.security.zenoh_config_for``); the default
        listen endpoint is then :data:`DEFAULT_TLS_LISTEN`. None: plain TCP.

    Returns
    -------
    zenoh.Config
        Peer mode, multicast scouting off, the admin space readable (for
        :func:`listen_locators`) but not writable.
    """
    if mode not in MODES:
        raise ZenohLinkError(f"Zenoh mode must be one of {MODES}, got {mode!r}")
    if mode == "client" and not connect:
        raise ZenohLinkError("Zenoh client mode needs a router to connect to (--zenoh-connect)")
    cfg = zenoh.Config()
    try:
        cfg.insert_json5("mode", json.dumps(mode))
        cfg.insert_json5("scouting/multicast/enabled", "false")
        if mode == "peer":
            default = DEFAULT_TLS_LISTEN if security is not None else DEFAULT_LISTEN
            cfg.insert_json5("listen/endpoints", json.dumps(list(listen or [default])))
        cfg.insert_json5("connect/endpoints", json.dumps(list(connect or [])))
        cfg.insert_json5("adminspace/enabled", "true")
        cfg.insert_json5("adminspace/permissions", json.dumps({"read": True, "write": False}))
    except zenoh.ZError as exc:
        raise ZenohLinkError(f"invalid Zenoh endpoint in listen={listen} connect={connect}: "
                             f"{exc}") from None
    for path, value in (security or {}).items():
        try:
            cfg.insert_json5(path, json.dumps(value))
        except zenoh.ZError as exc:
            raise ZenohLinkError(f"invalid Zenoh security setting {path}: {exc}") from None
    return cfg


def open_session(listen: Sequence[str] | None = None,
                 connect: Sequence[str] | None = None, mode: str = "peer",
                 security: Mapping[str, Any] | None = None) -> zenoh.Session:
    """Open a session configured by :func:`zenoh_config`; raises :class:`ZenohLinkError`."""
    cfg = zenoh_config(listen, connect, mode, security)
    try:
        return zenoh.open(cfg)
    except zenoh.ZError as exc:
        raise ZenohLinkError(f"cannot open Zenoh session (listen={list(listen or [])}, "
                             f"connect={list(connect or [])}): {exc}") from None


def listen_locators(session: zenoh.Session, timeout_s: float = 2.0) -> list[str]:
    """The locators the session actually listens on (real ports, also for port 0).

    Read from the session's own admin space (``@/<zid>/peer``).
    """
    zid = str(session.zid())
    for kind in ("peer", "router", "client"):
        for reply in session.get(f"@/{zid}/{kind}", timeout=timeout_s):
            if reply.ok is None:
                continue
            try:
                doc = json.loads(reply.ok.payload.to_bytes())
            except ValueError:
                continue
            locators = doc.get("locators") if isinstance(doc, dict) else None
            if isinstance(locators, list):
                return [str(x) for x in locators]
    return []


def put(session: zenoh.Session, key: str, payload: bytes) -> None:
    """Publish ``payload`` once on ``key``."""
    session.put(key, payload)


def undeclare_all(entities: Iterable[Any]) -> None:
    """Undeclare every subscriber, publisher or token of ``entities``; one whose session is
    already closed is skipped (closing is idempotent)."""
    for entity in entities:
        try:
            entity.undeclare()
        except Exception:  # the session may already be closed
            pass


def _report(key: str, exc: BaseException) -> None:
    log.error("zenoh subscriber on %s: %s: %s", key, type(exc).__name__, exc)


def subscribe(session: zenoh.Session, key: str, callback: Callable[[str, bytes], None], *,
              remote_only: bool = False,
              on_error: Callable[[str, BaseException], None] = _report) -> zenoh.Subscriber:
    """Subscribe ``callback(key, payload_bytes)`` to ``key`` (a key expression).

    The callback runs on a Zenoh thread: keep it short (decode, enqueue). An
    exception it raises goes to ``on_error(key, exc)`` (default: one line on
    stderr) so that a bad sample can never break the subscription.
    ``remote_only``: ignore this session's own publications. Keep the returned
    subscriber alive for as long as you want samples.
    """

    def on_sample(sample: zenoh.Sample) -> None:
        key_expr = str(sample.key_expr)
        try:
            callback(key_expr, sample.payload.to_bytes())
        except Exception as exc:  # a callback error must not kill the Zenoh thread
            on_error(key_expr, exc)

    origin = zenoh.Locality.REMOTE if remote_only else zenoh.Locality.ANY
    return session.declare_subscriber(key, on_sample, allowed_origin=origin)
