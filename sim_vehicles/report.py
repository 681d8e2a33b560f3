"""JSON files a simulator keeps up to date for others to read: written whole, atomically.

A reader (the drill, a restarted simulator) sees the previous document or the new one,
never half of one: each write goes to a temporary file beside the target, then
``os.replace`` puts it in place. Writes are throttled to one per ``min_interval_s`` wall
seconds unless forced (at exit). A failed write is logged once and counted, never raised:
a full disk must not stop the vehicles.
"""

from __future__ import annotations

import json
import logging
import os
import tempfile
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)
#: Wall seconds between two unforced writes of one file.
MIN_INTERVAL_S = 1.0


class JsonFile:
    """One JSON document at ``path``, rewritten atomically and at most once a second.

    Parameters
    ----------
    path : Path
        Where the document lives (its folder must exist).
    min_interval_s : float
        Wall seconds between two unforced writes.
    wall : callable
        Monotonic wall clock (seconds).
    """

    def __init__(self, path: Path, min_interval_s: float = MIN_INTERVAL_S,
                 wall: Callable[[], float] = time.monotonic) -> None:
        self.path = Path(path)
        self.min_interval_s = min_interval_s
        self.wall = wall
        self.writes = 0
        self.failures = 0
        self._last_s: float | None = None

    def due(self) -> bool:
        """Whether an unforced write would go out now."""
        return self._last_s is None or self.wall() - self._last_s >= self.min_interval_s

    def write(self, doc: Mapping[str, Any], force: bool = False) -> bool:
        """Write ``doc`` if due (or ``force``); True when the file now holds it."""
        if not force and not self.due():
            return False
        self._last_s = self.wall()
        tmp = None
        try:
            fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", dir=self.path.parent)
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                json.dump(doc, fh, sort_keys=True)
                fh.write("\n")
            os.replace(tmp, self.path)
        except (OSError, TypeError, ValueError) as exc:
            if tmp is not None and os.path.exists(tmp):
                os.unlink(tmp)
            self.failures += 1
            if self.failures == 1:
                log.warning("cannot write %s: %s", self.path, exc)
            return False
        self.writes += 1
        return True


def read_json(path: Path) -> Any:
    """The document at ``path``; None when there is no file. ValueError (one line naming the
    file) when it cannot be read or is no JSON."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{p}: cannot read: {exc}") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{p}: not JSON: {exc}") from None
