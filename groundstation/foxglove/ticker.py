"""A thread that renders a :class:`~groundstation.foxglove.scene.SceneModel` at a fixed wall
rate and hands each message to sinks (the live server, the drill's MCAP recorder)."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

from groundstation.foxglove.render import Wire, wire
from groundstation.foxglove.scene import SceneModel

#: Frames per wall second, live and recorded, at most.
RATE_HZ = 5.0
#: Share of a core the frames may take (by their thread's CPU time): a frame dearer than
#: that at RATE_HZ (a 100 + 100 swarm: ~21 ms) slows the rate instead of the drill.
MAX_CPU_SHARE = 0.1
#: A sink takes ``(topic, message, wire, unix_ns)``: the rendered message and its wire form.
Sink = Callable[[str, Any, Wire, int], None]

log = logging.getLogger(__name__)


def recording_sink(recorder: Any) -> Sink:
    """A sink writing each message to a :class:`~groundstation.recording.McapRecorder` under
    its own schema (protobuf for the Foxglove types, JSON Schema for ``/lambda2``)."""

    def sink(topic: str, message: Any, w: Wire, unix_ns: int) -> None:
        recorder.record_encoded(topic, (w.schema_name, w.schema_encoding, w.schema_data),
                                w.message_encoding, w.data, unix_ns)

    return sink


class SceneTicker:
    """Render ``model`` every ``1 / rate_hz`` wall seconds (or, when a frame costs more than
    :data:`MAX_CPU_SHARE` of that, every ``frame CPU s / MAX_CPU_SHARE``) and feed every sink.

    A sink that raises is logged once and the others go on. :meth:`close` stops
    the thread (idempotent); ``frames`` counts the frames rendered, ``busy_s`` the wall time
    spent rendering and in the sinks.

    Parameters
    ----------
    model : SceneModel
        The scene.
    sinks : sequence of Sink
        Where each message goes.
    rate_hz : float
        Frames per wall second (> 0).
    clock_ns : callable
        Unix ns for the stamps (default ``time.time_ns``).
    """

    def __init__(self, model: SceneModel, sinks: Sequence[Sink], rate_hz: float = RATE_HZ, *,
                 clock_ns: Callable[[], int] = time.time_ns) -> None:
        if not rate_hz > 0:
            raise ValueError(f"scene rate must be > 0 Hz, got {rate_hz}")
        self.model, self.sinks, self.period_s = model, list(sinks), 1.0 / rate_hz
        self._clock_ns = clock_ns
        self.frames = 0
        self.busy_s = 0.0
        self.frame_cpu_s = 0.0  # CPU s of the latest frame
        self._failed: set[int] = set()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="foxglove-scene", daemon=True)
        self._thread.start()

    def tick(self) -> None:
        """Render one frame now and feed the sinks."""
        t, cpu = time.perf_counter(), time.thread_time()
        unix_ns = self._clock_ns()
        for topic, msg in self.model.messages(unix_ns):
            w = wire(msg)
            for i, sink in enumerate(self.sinks):
                try:
                    sink(topic, msg, w, unix_ns)
                except Exception as exc:  # one broken sink must not stop the others
                    if i not in self._failed:
                        self._failed.add(i)
                        log.error("foxglove: scene sink %d failed: %s: %s", i,
                                  type(exc).__name__, exc)
        self.frames += 1
        self.busy_s += time.perf_counter() - t
        self.frame_cpu_s = time.thread_time() - cpu

    def _run(self) -> None:
        next_t = time.monotonic()
        while not self._stop.is_set():
            try:
                self.tick()
            except Exception as exc:  # a bug in rendering: say it, keep the drill going
                log.error("foxglove: scene frame failed: %s: %s", type(exc).__name__, exc)
            next_t += max(self.period_s, self.frame_cpu_s / MAX_CPU_SHARE)
            delay = next_t - time.monotonic()
            if delay < 0:  # late (a busy host): skip the missed frames, do not burst
                next_t, delay = time.monotonic(), 0.0
            self._stop.wait(delay)

    def close(self, final: bool = True) -> None:
        """Stop the thread (idempotent); ``final``: render one last frame first, so the last
        log lines and positions reach the sinks."""
        if self._stop.is_set():
            return
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join()
        if final:
            try:
                self.tick()
            except Exception as exc:
                log.error("foxglove: last scene frame failed: %s: %s", type(exc).__name__, exc)
