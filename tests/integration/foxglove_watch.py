"""A Foxglove WebSocket client watching a drill's live view (``--foxglove``) from a thread:
the advertised channels and the messages of the wanted topics, as the Foxglove app gets
them."""

from __future__ import annotations

import json
import re
import struct
import threading
import time
from collections import defaultdict

#: Subprotocols of the Foxglove WebSocket protocol the SDK's server accepts.
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
#: Message Data (spec): opcode 0x01, uint32 LE subscription id, uint64 LE log time, payload.
MESSAGE_DATA = 0x01
HEAD = struct.Struct("<BIQ")
#: The topics the calm drill's live view is watched for (conftest.calm_drill), how many of each.
FOXGLOVE_TOPICS = ("/scene", "/lambda2", "/location/uav1", "/location/ugv6")
FOXGLOVE_PER_TOPIC = 5


class FoxgloveWatch:
    """Connect to the ``foxglove: ws://...`` URL the drill prints (``lines``: its stdout so
    far), subscribe to ``wanted`` and keep each message's log time until every wanted
    topic has ``per_topic`` of them. :meth:`join` waits and re-raises what went wrong."""

    def __init__(self, lines: list[str], alive, wanted: tuple[str, ...], per_topic: int,
                 timeout_s: float = 120.0) -> None:
        self.wanted, self.per_topic = wanted, per_topic
        self.channels: dict[int, dict] = {}
        self.log_ns: dict[str, list[int]] = defaultdict(list)
        self.first: dict[str, bytes] = {}
        self.subprotocol: str | None = None
        self.error: BaseException | None = None
        self._lines, self._alive, self._deadline = lines, alive, time.monotonic() + timeout_s
        self._thread = threading.Thread(target=self._run, name="foxglove-watch", daemon=True)
        self._thread.start()

    def _url(self) -> str:
        while time.monotonic() < self._deadline:
            for line in list(self._lines):
                m = re.search(r"foxglove: (ws://127\.0\.0\.1:\d+)", line)
                if m:
                    return m.group(1)
            assert self._alive(), "the drill exited before printing its foxglove URL"
            time.sleep(0.05)
        raise AssertionError("the drill printed no foxglove URL")

    def _run(self) -> None:
        try:
            self._watch(self._url())
        except BaseException as exc:  # handed to the test by join()
            self.error = exc

    def _watch(self, url: str) -> None:
        from websockets.sync.client import connect

        subs: dict[int, str] = {}
        with connect(url, subprotocols=SUBPROTOCOLS, max_size=None, open_timeout=30) as ws:
            self.subprotocol = ws.subprotocol
            while any(len(self.log_ns[t]) < self.per_topic for t in self.wanted):
                assert time.monotonic() < self._deadline, dict(self.log_ns)
                frame = ws.recv(timeout=30)
                if isinstance(frame, str):
                    msg = json.loads(frame)
                    if msg["op"] == "advertise":
                        fresh = []
                        for ch in msg["channels"]:
                            self.channels[ch["id"]] = ch
                            if ch["topic"] in self.wanted:
                                subs[len(subs) + 1] = ch["topic"]
                                fresh.append({"id": len(subs), "channelId": ch["id"]})
                        if fresh:
                            ws.send(json.dumps({"op": "subscribe", "subscriptions": fresh}))
                    continue
                if frame[0] != MESSAGE_DATA:
                    continue
                _, sub_id, log_ns = HEAD.unpack_from(frame)
                topic = subs[sub_id]
                self.first.setdefault(topic, frame[HEAD.size:])
                self.log_ns[topic].append(log_ns)

    def join(self, timeout_s: float = 150.0) -> None:
        self._thread.join(timeout_s)
        assert not self._thread.is_alive(), "the Foxglove client never finished"
        if self.error is not None:
            raise self.error
