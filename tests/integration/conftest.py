"""Shared fixtures of the integration tests: simulator processes, Zenoh client sessions and
the drills that several tests read; the ``drill`` mark of the tests that start processes.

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
from typing import Any

import pytest
from proc_helpers import console_script, kill_group

ROOT = Path(__file__).resolve().parents[2]

#: Fixtures that start drills or simulators as OS processes (here and in the modules that
#: define their own): a test that uses one, itself or through another fixture, is marked
#: ``drill`` (``make test-fast`` leaves it out). Tests that start such processes inline
#: carry the mark themselves.
PROCESS_FIXTURES = frozenset({
    "start_sim", "uav_sim", "calm_drill", "attack_sequence",
    "drill", "attacked", "started", "procs", "start_planner",
})


#: Fixtures that play a drill (shared by the tests that read it, or one per test): every
#: test using one runs in the "drills" group, one drill at a time on one worker (two drills
#: at once on 2 cores slow each other's planners and simulators). A test that forgot the
#: mark would run its own copy of a module's shared drill on the other worker, at once.
DRILL_FIXTURES = frozenset({"calm_drill", "attack_sequence", "attacked", "drill", "red_team"})


@pytest.hookimpl(tryfirst=True)  # before xdist's loadgroup reads the groups
def pytest_collection_modifyitems(config, items):
    for item in items:
        used = set(getattr(item, "fixturenames", ()))
        if PROCESS_FIXTURES & used:
            item.add_marker(pytest.mark.drill)
        if DRILL_FIXTURES & used and item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group("drills"))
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

# --- drills shared by the tests that only read them ------------------------------------
# A drill is five or more processes and tens of seconds: tests that read the same kind of
# run read one. Each is started once per xdist worker that asks for it (the tests that ask
# share the "drills" group, so that is once) and stopped with its group by the fixture,
# also when it or a test fails.

@dataclass
class PlayedDrill:
    """A drill that ran to its end: its process, exit code and printed text."""

    drill: Any
    code: int
    text: str
    watch: Any = None  # the Foxglove client that watched it live, if any

    @property
    def out(self) -> Path:
        return self.drill.out

    def results(self) -> dict:
        return self.drill.results()


def _played(drill, watch=None) -> PlayedDrill:
    try:
        code, text = drill.wait()
    except BaseException:
        drill.kill()
        raise
    return PlayedDrill(drill, code, text, watch)


@pytest.fixture(scope="session")
def calm_drill(tmp_path_factory) -> PlayedDrill:
    """The README's ``make demo``: the case study without attack as ``groundstation drill``
    runs it by default (secured over TLS), 20 updates at speedup 3 (a 0.67 wall s slot leaves
    room on a busy host), plus ``--foxglove`` on a free port watched live by a WebSocket
    client while it plays (the live view changes nothing of the game)."""
    from drill_helpers import Drill, demo_command
    from foxglove_watch import FOXGLOVE_PER_TOPIC, FOXGLOVE_TOPICS, FoxgloveWatch

    out = tmp_path_factory.mktemp("calm") / "drill"
    d = Drill(out, 0, argv=[*demo_command(out), "--foxglove", "127.0.0.1:0"])
    try:
        watch = FoxgloveWatch(d.lines, lambda: d.proc.poll() is None, FOXGLOVE_TOPICS,
                              FOXGLOVE_PER_TOPIC)
        played = _played(d, watch)
        yield played
    finally:
        d.kill()


@pytest.fixture(scope="session")
def attack_sequence(tmp_path_factory) -> PlayedDrill:
    """The drill of :data:`drill_helpers.SEQUENCE`: jamming, flooding, then a drag spoof to
    the end (``--spoof-strategy drag``), each worst-case, played once for every test that
    reads it and stopped at the end of the session."""
    from drill_helpers import CASE, SEQUENCE_SPEEDUP, SEQUENCE_UPDATES, Drill, sequence_mission

    base = tmp_path_factory.mktemp("sequence")
    mission = base / "attacked.toml"
    mission.write_text(sequence_mission(CASE.read_text()))
    d = Drill(base / "run", SEQUENCE_UPDATES, argv=[
        console_script("groundstation"), "drill", str(mission), "--out", str(base / "run"),
        "--updates", str(SEQUENCE_UPDATES), "--speedup", SEQUENCE_SPEEDUP, "--no-team-optimal",
        "--spoof-strategy", "drag"])
    try:
        yield _played(d)
    finally:
        d.kill()
