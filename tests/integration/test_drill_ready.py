"""A drill starts when its children are ready: their tokens and the drill's clock over secured
Zenoh sessions, and drills whose children cannot get ready (one line, every child stopped)."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest
from test_drill import Drill, descendants_alive

from groundstation.drill.ready import ClockBeacon, ReadyBoard
from groundstation.drill.supervise import free_tcp_port
from groundstation.protocol import keys
from groundstation.protocol.drill import DrillClock
from groundstation.protocol.payload import encode
from groundstation.protocol.sim import Jam
from groundstation.security import init_security_dir, zenoh_config_for
from groundstation.transport.drill_link import DrillLink
from groundstation.transport.zenoh_link import open_session, subscribe

pytestmark = pytest.mark.integration

SPEEDUP = 5.0
TIMEOUT_S = 30.0  # generous: a busy 2-core host links TLS sessions within a second or two


def wait_for(what: str, done, timeout_s: float = TIMEOUT_S) -> None:
    deadline = time.monotonic() + timeout_s
    while not done():
        assert time.monotonic() < deadline, f"no {what} within {timeout_s} s"
        time.sleep(0.02)


@pytest.fixture
def secured(tmp_path):
    """Factory of secured sessions by role, all on the drill role's listener; closed after."""
    sec = tmp_path / "keys"
    init_security_dir(sec)
    hub = f"tls/127.0.0.1:{free_tcp_port()}"
    opened = []

    def open_(role: str):
        s = (open_session([hub], None, security=zenoh_config_for(role, sec / role))
             if role == "drill" else
             open_session(None, [hub], security=zenoh_config_for(role, sec / role)))
        opened.append(s)
        return s

    yield open_
    for s in reversed(opened):
        s.close()


def test_children_announce_themselves_and_adopt_the_drills_clock_never_an_adversarys(secured):
    drill = secured("drill")
    board = ReadyBoard(drill)
    sim, adversary = secured("ugv-sim"), secured("adversary")
    link = DrillLink(sim, "ugv-sim", "ugv", SPEEDUP)
    jams: list[bytes] = []
    sub = subscribe(sim, keys.jam_key("x"), lambda _k, p: jams.append(p))
    try:
        link.announce_ready()
        wait_for("ready token of ugv-sim at the drill", lambda: board.seen_at(link.key) is not None)
        # the adversary's own token is seen; one in the simulator's name never is
        own = adversary.liveliness().declare_token(keys.ready_key("adversary", "jammer1"))
        forged = adversary.liveliness().declare_token(keys.ready_key("ugv-sim", "forged"))
        wait_for("the adversary's own ready token",
                 lambda: board.seen_at(keys.ready_key("adversary", "jammer1")) is not None)
        # the adversary puts a clock, then physics, on one link: the physics arrives, the
        # clock (put before it) never does
        fake = encode(DrillClock(time.time() + 3.0, SPEEDUP))
        jam = encode(Jam(nodes=("ugv1",), until_t_s=0.0))
        stop = threading.Event()

        def flood() -> None:
            while not stop.is_set():
                adversary.put(keys.clock_key(), fake)
                adversary.put(keys.jam_key("x"), jam)
                stop.wait(0.02)

        t = threading.Thread(target=flood, daemon=True)
        t.start()
        try:
            wait_for("20 physics samples of the adversary", lambda: len(jams) >= 20)
        finally:
            stop.set()
            t.join(5)
        assert link.t0_wall is None and link.dropped == 0
        assert board.seen_at(keys.ready_key("ugv-sim", "forged")) is None
        # the drill's clock is adopted
        t0 = time.time() + 1.5
        beacon = ClockBeacon(drill, t0, SPEEDUP)
        beacon.tick()
        assert link.wait(TIMEOUT_S) == t0
        assert link.take() == t0 and link.take() is None  # once, for the tick thread
        own.undeclare()
        forged.undeclare()
        beacon.close()
    finally:
        sub.undeclare()
        link.close()
        board.close()


@pytest.mark.drill  # out of the serial "drills" group: no game is played, no slot to keep
def test_a_planner_that_exits_before_it_is_ready_fails_the_drill_at_once(tmp_path):
    # a relay to a ground station whose name does not resolve: the UAV planner stops at once
    d = Drill(tmp_path / "bad-relay", 4, "--mavlink-out", "udpout://no-such-host.invalid:14550")
    try:
        code, out = d.wait(timeout=120)
    finally:
        d.kill()
    log = d.out / "logs" / "uav-planner.log"
    last = out.rstrip().splitlines()[-1]
    assert last.startswith("drill paper-case-study: verdict failed (uav-planner exited with "
                           f"code 2 before it was ready (log {log}))"), out
    assert code == 1, out
    assert "no-such-host.invalid" in log.read_text()
    assert "update   1:" not in out and "mission time 0" not in out  # no game was started
    assert descendants_alive(d.out) == []
    assert not (d.out / "results.json").exists()


@pytest.mark.drill
def test_children_not_ready_in_time_fail_the_drill_in_one_line(tmp_path):
    # no planner imports its solver, opens its link and hears its six vehicles in 0.5 s
    d = Drill(tmp_path / "impatient", 4, "--ready-timeout", "0.5")
    try:
        code, out = d.wait(timeout=120)
    finally:
        d.kill()
    last = out.rstrip().splitlines()[-1]
    assert last.startswith("drill paper-case-study: verdict failed (not ready after 0.5 s: "), out
    for name in ("uav-planner", "ugv-planner"):
        assert f"{name} (log {Path(d.out) / 'logs' / f'{name}.log'})" in last, out
    assert code == 1, out
    assert descendants_alive(d.out) == []
    assert not (d.out / "results.json").exists()
