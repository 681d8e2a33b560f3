"""Finding the processes a test started, by a marker in their command line (for orphan checks)."""

from __future__ import annotations

import os
from pathlib import Path


def processes_with(marker: str, exclude: tuple[str, ...] = ("pytest",)) -> list[str]:
    """Command lines of running processes that contain ``marker`` and none of ``exclude``."""
    found = []
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            cmd = (Path("/proc") / pid / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        if marker in cmd and not any(e in cmd for e in exclude):
            found.append(cmd)
    return found
