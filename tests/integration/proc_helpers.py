"""Helpers shared by the integration tests: the installed console scripts, and finding the
processes a test started by a marker in their command line (for orphan checks)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest


def console_script(name: str) -> str:
    """Path of the console script ``name`` installed beside this interpreter.

    Tests run what users run: no ``python -m`` fallback that would hide a broken entry
    point in pyproject.toml. The test fails (not skips) when the script is absent.
    """
    script = Path(sys.executable).parent / name
    if not script.is_file():
        pytest.fail(f"console script {name!r} is not installed at {script} "
                    "(run `make install` / `pip install -e .[test]`)", pytrace=False)
    return str(script)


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


def kill_group(proc: subprocess.Popen) -> None:
    """SIGKILL the process group of ``proc`` (if it still runs), reap it, close its pipes."""
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    proc.wait(10)
    if proc.stdout:
        proc.stdout.close()


def wait_until(predicate, what: str, timeout_s: float = 30.0, every_s: float = 0.02):
    """Poll ``predicate()`` until it returns something truthy and return that; fail naming
    ``what`` after ``timeout_s`` (generous: a busy 2-core host is slow, never wrong)."""
    deadline = time.monotonic() + timeout_s
    while True:
        got = predicate()
        if got:
            return got
        assert time.monotonic() < deadline, f"timed out after {timeout_s} s waiting for {what}"
        time.sleep(every_s)
