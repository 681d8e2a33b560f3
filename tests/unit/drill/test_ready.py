"""The drill's start: when mission time 0 is fixed, how long it waits, and the one line
naming a child that exits or never gets ready (pure: a fake board and fake processes)."""

from __future__ import annotations

import threading
from pathlib import Path

import pytest

from groundstation.drill import ready
from groundstation.drill.ready import Readiness, fix_t0, ready_timeout_for, wait_ready
from groundstation.drill.supervise import Child


class FakeWall:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


class FakeBoard:
    """Ready tokens that appear at given wall times (the fake wall advances per poll)."""

    def __init__(self, wall: FakeWall, at: dict[str, float]) -> None:
        self.wall, self.at = wall, at

    def seen_at(self, key: str) -> float | None:
        t = self.at.get(key)
        return t if t is not None and t <= self.wall.t else None


class FakeProc:
    def __init__(self, code: int | None = None) -> None:
        self.code, self.pid = code, 4242

    def poll(self) -> int | None:
        return self.code


class TickingStop(threading.Event):
    """``wait`` advances the fake wall instead of sleeping."""

    def __init__(self, wall: FakeWall, step_s: float = 0.5) -> None:
        super().__init__()
        self.wall_, self.step_s = wall, step_s

    def wait(self, timeout: float | None = None) -> bool:
        self.wall_.t += self.step_s
        return self.is_set()


def child(name: str, code: int | None = None) -> Child:
    c = Child(name, ["x"], Path(f"/run/logs/{name}.log"), ready_key=f"drill/ready/r/{name}")
    c.proc = FakeProc(code)  # type: ignore[assignment]
    return c


def test_mission_time_0_is_a_margin_after_everyone_is_ready_and_never_before_the_warmup():
    assert fix_t0(1000.0, 990.0, None) == 1000.0 + ready.CLOCK_MARGIN_S
    assert fix_t0(1000.0, 990.0, 30.0) == 1020.0  # --warmup 30 from launch is later
    assert fix_t0(1000.0, 990.0, 2.0) == 1000.0 + ready.CLOCK_MARGIN_S


def test_the_ready_timeout_grows_with_the_swarm_unless_given():
    assert ready_timeout_for(12, None) == pytest.approx(60.0 + 12 * 0.1)
    assert ready_timeout_for(200, None) > ready_timeout_for(12, None)
    assert ready_timeout_for(200, 5.0) == 5.0


def test_every_child_ready_gives_the_seconds_each_took():
    wall = FakeWall()
    kids = [child("uav-sim"), child("uav-planner")]
    board = FakeBoard(wall, {"drill/ready/r/uav-sim": 100.7, "drill/ready/r/uav-planner": 103.2})
    got = wait_ready(kids, board, 60.0, TickingStop(wall), launched=100.0)  # type: ignore[arg-type]
    assert got == Readiness({"uav-sim": pytest.approx(0.7), "uav-planner": pytest.approx(3.2)})


def test_a_child_that_exits_before_it_is_ready_fails_the_start_at_once_naming_its_log():
    wall = FakeWall()
    kids = [child("uav-sim"), child("uav-planner", code=1)]
    board = FakeBoard(wall, {"drill/ready/r/uav-sim": 100.0})
    got = wait_ready(kids, board, 60.0, TickingStop(wall), launched=100.0)  # type: ignore[arg-type]
    assert got.failure == ("uav-planner exited with code 1 before it was ready "
                           "(log /run/logs/uav-planner.log)")
    assert wall.t < 101.0  # at once, not after the timeout


def test_a_ready_child_that_exits_while_the_others_get_ready_fails_the_start_too():
    wall = FakeWall()
    kids = [child("ugv-sim", code=-9), child("ugv-planner")]
    board = FakeBoard(wall, {"drill/ready/r/ugv-sim": 100.0})
    got = wait_ready(kids, board, 60.0, TickingStop(wall), launched=100.0)  # type: ignore[arg-type]
    assert got.failure == ("ugv-sim exited with code -9 before every process was ready "
                           "(log /run/logs/ugv-sim.log)")


def test_a_child_never_ready_fails_after_the_timeout_in_one_line():
    wall = FakeWall()
    kids = [child("uav-sim"), child("ugv-planner"), child("gps-spoofer1")]
    board = FakeBoard(wall, {"drill/ready/r/uav-sim": 101.0})
    got = wait_ready(kids, board, 20.0, TickingStop(wall), launched=100.0)  # type: ignore[arg-type]
    assert got.failure == ("not ready after 20 s: ugv-planner (log /run/logs/ugv-planner.log), "
                           "gps-spoofer1 (log /run/logs/gps-spoofer1.log)")
    assert "\n" not in got.failure and 120.0 <= wall.t < 121.0
    assert got.ready_s == {"uav-sim": pytest.approx(1.0)}


def test_ctrl_c_while_waiting_is_an_interruption():
    wall = FakeWall()
    stop = TickingStop(wall)
    stop.set()
    got = wait_ready([child("uav-sim")], FakeBoard(wall, {}), 60.0, stop, launched=100.0)  # type: ignore[arg-type]
    assert got.interrupted and got.failure is None
