"""The Foxglove live view: a :class:`~groundstation.foxglove.scene.SceneModel` served over the
Foxglove WebSocket protocol (``foxglove-sdk``) at a fixed wall rate, fed from Zenoh."""

from __future__ import annotations

import json
import threading
from collections.abc import Sequence
from typing import Any

import foxglove

from groundstation.foxglove.render import Wire
from groundstation.foxglove.scene import SceneModel
from groundstation.foxglove.ticker import RATE_HZ, SceneTicker, Sink
from groundstation.protocol import keys
from groundstation.protocol.payload import PayloadError, decode, json_schema
from groundstation.protocol.picture import PlanRecord
from groundstation.transport.zenoh_link import undeclare_all


class LiveViewError(OSError):
    """The live view cannot start (the port is taken, the host is not an address)."""


class LiveView:
    """Serve a scene on ``ws://host:port`` for the Foxglove app (Open connection -> Foxglove
    WebSocket), ``rate_hz`` frames per wall second.

    With a ``session``, subscribes on ``key_exprs`` and feeds the model; plan records
    (``picture/<team>/plan``) are also forwarded as JSON on that topic, under the
    ``groundstation.PlanRecord`` JSON Schema, for Plot and Raw Messages panels.

    Parameters
    ----------
    model_source : SceneModel
        The scene to serve.
    host, port : str, int
        Where to listen; port 0 takes a free port (see :attr:`port`).
    name : str
        Server name shown in Foxglove.
    rate_hz : float
        Frames per wall second.
    session : zenoh.Session or None
        Session to subscribe on; None: the caller feeds the model.
    key_exprs : sequence of str
        Key expressions to subscribe to (``picture/**``, and ``sim/**`` in a drill).
    sinks : sequence of Sink
        Further consumers of every frame (the drill's MCAP recording).
    say : callable
        Where the start line goes (default ``print``).
    """

    def __init__(self, model_source: SceneModel, host: str, port: int, name: str, *,
                 rate_hz: float = RATE_HZ, session: Any = None,
                 key_exprs: Sequence[str] = (keys.ALL_PICTURE,), sinks: Sequence[Sink] = (),
                 say: Any = print) -> None:
        self.model = model_source
        self.host = host
        self._lock = threading.Lock()
        self._closed = False
        self._context = foxglove.Context()
        self._channels: dict[str, foxglove.Channel] = {}
        self._subs: list[Any] = []
        try:
            self._server = foxglove.start_server(name=name, host=host, port=port,
                                                 context=self._context)
        except Exception as exc:  # the SDK raises RuntimeError for a taken port or bad host
            raise LiveViewError(f"foxglove: cannot listen on {host}:{port}: {exc}") from None
        self.port = int(self._server.port)
        self.ticker = SceneTicker(model_source, [self._publish, *sinks], rate_hz)
        if session is not None:
            for ke in key_exprs:
                self._subs.append(session.declare_subscriber(ke, self._on_sample))
        say(f"foxglove: ws://{host}:{self.port} (open it in Foxglove: Open connection -> "
            f"Foxglove WebSocket)")

    @property
    def url(self) -> str:
        """``ws://host:port`` of the server."""
        return f"ws://{self.host}:{self.port}"

    def _channel(self, topic: str, schema: tuple[str, str, bytes], encoding: str
                 ) -> foxglove.Channel:
        ch = self._channels.get(topic)
        if ch is None:
            ch = foxglove.Channel(topic, schema=foxglove.Schema(
                name=schema[0], encoding=schema[1], data=schema[2]),
                message_encoding=encoding, context=self._context)
            self._channels[topic] = ch
        return ch

    def _publish(self, topic: str, message: Any, w: Wire, unix_ns: int) -> None:
        with self._lock:
            if self._closed:
                return
            ch = self._channel(topic, (w.schema_name, w.schema_encoding, w.schema_data),
                               w.message_encoding)
            ch.log(w.data, log_time=unix_ns)

    def _on_sample(self, sample: Any) -> None:
        key, payload = str(sample.key_expr), sample.payload.to_bytes()
        self.model.feed(key, payload)
        parts = key.split("/")
        if parts[0] == keys.PICTURE and len(parts) == 3 and parts[2] == keys.PLAN:
            self.forward_plan(key, payload)

    def forward_plan(self, key: str, payload: bytes) -> None:
        """Publish a plan record on its own topic as JSON (malformed ones are skipped)."""
        try:
            decode(PlanRecord, payload)
        except PayloadError:
            return
        schema = ("groundstation.PlanRecord", "jsonschema",
                  json.dumps(json_schema(PlanRecord)).encode())
        with self._lock:
            if not self._closed:
                self._channel(key, schema, "json").log(bytes(payload))

    def close(self) -> None:
        """Stop subscribing, stop the frames and the server (idempotent)."""
        with self._lock:
            if self._closed:
                return
        undeclare_all(self._subs)
        self.ticker.close()
        with self._lock:
            self._closed = True
        self._server.stop()

    def __enter__(self) -> LiveView:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
