"""Mission clock with speedup, on Unix time by default."""

import time

import pytest

from groundstation.protocol.clock import MissionClock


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
    """No duration is asserted: readings of ``time.time`` taken before and after bracket
    the clock's own (a monotonic or process clock would fall outside the bracket)."""
    t0 = time.time() - 50.0  # as another process would pass --t0-wall
    a = MissionClock(3.0, t0_wall=t0)
    b = MissionClock(3.0, t0_wall=t0)
    before = time.time()
    now_a = a.now_s()
    after = time.time()
    assert 3.0 * (before - t0) <= now_a <= 3.0 * (after - t0)
    # two processes with the same --speedup and --t0-wall map mission time to one Unix time
    for mission_t_s in (-10.0, 0.0, 150.0, 1e4):
        assert a.wall_at(mission_t_s) == b.wall_at(mission_t_s) == t0 + mission_t_s / 3.0
    before = time.time()
    default = MissionClock()
    after = time.time()
    assert before <= default.t0_wall <= after  # t0 defaults to "now" on Unix time
