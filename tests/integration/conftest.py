"""Shared fixtures of the integration tests: simulator processes and Zenoh client sessions.

Every process a test starts runs in its own session (process group) and is
killed with its group on teardown, also when the test fails.
"""

from __future__ import annotations

import os
import select
import signal
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
from proc_helpers import console_script, kill_group

ROOT = Path(__file__).resolve().parents[2]
CASE_STUDY = ROOT / "missions" / "paper_case_study.toml"


def sim_vehicles_command() -> list[str]:
    """The installed ``sim-vehicles`` console script (the test fails if it is absent)."""
    return [console_script("sim-vehicles")]


def groundstation_command() -> list[str]:
    """The installed ``groundstation`` console script (the test fails if it is absent)."""
    return [console_script("groundstation")]


@dataclass
class SimProcess:
    """A running simulator: its process, its Zenoh locators, where its stderr goes."""

    proc: subprocess.Popen
    locators: list[str]
    stderr_path: Path

    def stderr(self) -> str:
        return self.stderr_path.read_text(errors="replace")

    def terminate(self, timeout_s: float = 30.0) -> int:
        """SIGTERM the process and wait for its exit code (generously: a busy 2-core host
        once took over 10 s to let a simulator close its Zenoh session and exit)."""
        self.proc.send_signal(signal.SIGTERM)
        return self.proc.wait(timeout_s)


def _read_line(proc: subprocess.Popen, deadline: float) -> str:
    line = b""
    fd = proc.stdout.fileno()
    while not line.endswith(b"\n"):
        left = deadline - time.monotonic()
        if left <= 0 or proc.poll() is not None and not select.select([fd], [], [], 0)[0]:
            break
        ready, _, _ = select.select([fd], [], [], left)
        if ready:
            chunk = os.read(fd, 1)
            if not chunk:
                break
            line += chunk
    return line.decode(errors="replace")


@pytest.fixture
def sim_command() -> list[str]:
    """argv prefix that runs ``sim-vehicles``."""
    return sim_vehicles_command()


@pytest.fixture
def start_sim(tmp_path):
    """Factory: ``start_sim("ugv", mission, *flags)`` -> :class:`SimProcess`, once its
    ``zenoh listening on ...`` line is out. All started processes die on teardown."""
    procs: list[subprocess.Popen] = []

    def start(kind: str, mission: Path | str = CASE_STUDY, *flags: str,
              timeout_s: float = 15.0) -> SimProcess:
        err = tmp_path / f"{kind}-{len(procs)}.stderr"
        with err.open("wb") as err_file:
            proc = subprocess.Popen([*sim_vehicles_command(), kind, str(mission), *flags],
                                    stdout=subprocess.PIPE, stderr=err_file, cwd=ROOT,
                                    start_new_session=True)
        procs.append(proc)
        deadline = time.monotonic() + timeout_s
        while True:
            line = _read_line(proc, deadline)
            if line.startswith("zenoh listening on "):
                return SimProcess(proc, line.split()[3:], err)
            if not line:
                raise AssertionError(f"{kind} simulator did not start: {err.read_text()}")

    yield start
    for proc in procs:
        kill_group(proc)


@pytest.fixture
def zenoh_client():
    """Factory: ``zenoh_client(locators)`` -> a peer session connected to them (loopback,
    scouting off); all sessions are closed on teardown."""
    from groundstation.transport.zenoh_link import open_session

    sessions = []

    def connect(locators: list[str]):
        session = open_session(connect=locators)
        sessions.append(session)
        return session

    yield connect
    for s in sessions:
        s.close()

# the UAV simulator fixture, shared by test_uav_sim*.py
from uav_helpers import uav_sim  # noqa: E402,F401
