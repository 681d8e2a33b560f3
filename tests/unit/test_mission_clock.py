"""Mission clock with speedup, on Unix time by default."""

import time

import pytest

from groundstation.protocol.clock import MissionClock
from groundstation.protocol.clock import MissionClock as ReExported


class FakeWall:
    def __init__(self):
        self.t = 100.0
        self.slept = []

    def __call__(self):
        return self.t

    def sleep(self, s):
        self.slept.append(s)
        self.t += s


def test_speedup_scales_mission_time_and_sleep():
    wall = FakeWall()
    clock = MissionClock(speedup=4.0, wall=wall, sleep=wall.sleep)
    assert clock.now_s() == 0.0
    wall.t += 0.5
    assert clock.now_s() == pytest.approx(2.0)
    assert clock.sleep_until(6.0) == pytest.approx(6.0)
    assert wall.slept == [pytest.approx(1.0)]
    clock.sleep_until(1.0)  # in the past: no sleep
    assert len(wall.slept) == 1


def test_explicit_t0_and_validation():
    wall = FakeWall()
    clock = MissionClock(2.0, t0_wall=90.0, wall=wall)
    assert clock.now_s() == pytest.approx(20.0)
    assert clock.wall_at(30.0) == pytest.approx(105.0)
    assert MissionClock(1.0, t0_wall=110.0, wall=wall).now_s() == pytest.approx(-10.0)
    with pytest.raises(ValueError):
        MissionClock(0.0)
    with pytest.raises(ValueError):
        MissionClock(1.0, t0_wall=float("nan"))


def test_default_wall_is_unix_time_so_clocks_agree_across_processes():
    t0 = time.time() - 50.0  # as another process would pass --t0-wall
    a = MissionClock(3.0, t0_wall=t0)
    b = MissionClock(3.0, t0_wall=t0)
    assert a.now_s() == pytest.approx(150.0, abs=0.5)
    assert abs(a.now_s() - b.now_s()) < 0.05
    assert MissionClock().t0_wall == pytest.approx(time.time(), abs=1.0)
    assert ReExported is MissionClock
