"""The scene of a drill or a planner wired to its Zenoh session: fed from it, recorded in the
drill's MCAP (at the live rate) and served live with ``--foxglove``."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from groundstation.foxglove.scene import SceneModel
from groundstation.foxglove.ticker import RATE_HZ, SceneTicker, recording_sink
from groundstation.mission import Mission
from groundstation.transport.zenoh_link import undeclare_all


class SceneFeed:
    """A :class:`SceneModel` of ``mission`` subscribed on ``session`` (``key_exprs``), rendered
    ``rate_hz`` times a wall second into ``recorder`` (an McapRecorder, or None) and, when
    ``foxglove`` is ``(host, port)``, served by a :class:`~groundstation.foxglove.live.LiveView`.

    :meth:`log` puts a line on ``/log``; :meth:`close` stops everything (idempotent; call it
    before closing the recorder). Raises LiveViewError when the port cannot be opened.
    """

    def __init__(self, mission: Mission, session: Any, recorder: Any,
                 foxglove: tuple[str, int] | None, name: str, key_exprs: Sequence[str], *,
                 rate_hz: float = RATE_HZ, say: Callable[[str], Any] = print) -> None:
        self.model = SceneModel(mission)
        sinks = [recording_sink(recorder)] if recorder is not None else []
        self.live = None
        self.ticker: SceneTicker | None = None
        self._subs: list[Any] = []
        if foxglove is not None:
            from groundstation.foxglove.live import LiveView

            self.live = LiveView(self.model, foxglove[0], foxglove[1], name, rate_hz=rate_hz,
                                 session=session, key_exprs=key_exprs, sinks=sinks, say=say)
        elif sinks:
            for ke in key_exprs:
                self._subs.append(session.declare_subscriber(
                    ke, lambda s: self.model.feed(str(s.key_expr), s.payload.to_bytes())))
            self.ticker = SceneTicker(self.model, sinks, rate_hz)

    def log(self, text: str, level: str = "info") -> None:
        """A line for ``/log`` (a process event)."""
        self.model.log(text, level)

    def close(self) -> None:
        """Stop subscribing, rendering and serving (idempotent)."""
        undeclare_all(self._subs)
        self._subs.clear()
        if self.live is not None:
            self.live.close()
        if self.ticker is not None:
            self.ticker.close()

    @property
    def frames(self) -> int:
        """Frames rendered so far."""
        t = self.live.ticker if self.live is not None else self.ticker
        return t.frames if t is not None else 0
