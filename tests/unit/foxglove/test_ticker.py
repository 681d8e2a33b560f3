"""The scene ticker: frames at the rate asked, slowed when a frame is dear, sinks isolated.

The ticker's schedule is read on a stand-in clock: its waits advance that clock by what it
asked for and return at once, so each test reads the schedule itself (when each frame
starts), whatever the load of the host.
"""

import threading
import time
from types import SimpleNamespace

import pytest

from groundstation.foxglove import ticker as ticker_module
from groundstation.foxglove.ticker import MAX_CPU_SHARE, SceneTicker


class DearModel:
    """A scene whose every frame burns ``cpu_s`` of its thread's CPU time; it notes the
    ticker's clock at the start of each frame."""

    def __init__(self, cpu_s: float, clock=time.monotonic, frames: int = 4) -> None:
        self.cpu_s, self.frames, self.clock, self.wanted = cpu_s, 0, clock, frames
        self.starts: list[float] = []
        self.done = threading.Event()

    def messages(self, unix_ns: int):
        self.starts.append(self.clock())
        start = time.thread_time()
        while time.thread_time() - start < self.cpu_s:
            pass
        self.frames += 1
        if self.frames >= self.wanted:
            self.done.set()
        return [("/lambda2", {"t_s": 0.0, "believed": None, "true": None})]


@pytest.fixture
def stand_in_clock(monkeypatch):
    """The ticker module's monotonic clock and its stop event's wait, replaced: waiting
    ``d`` seconds moves the clock by ``d`` and returns at once."""
    clock = SimpleNamespace(now=1000.0)

    class Waits(threading.Event):
        def wait(self, timeout=None):
            if not self.is_set():
                clock.now += max(timeout or 0.0, 0.0)
            return self.is_set()

    monkeypatch.setattr(ticker_module, "time", SimpleNamespace(
        monotonic=lambda: clock.now, perf_counter=time.perf_counter,
        thread_time=time.thread_time, time_ns=time.time_ns))
    monkeypatch.setattr(ticker_module, "threading", SimpleNamespace(
        Event=Waits, Thread=threading.Thread, current_thread=threading.current_thread))
    return lambda: clock.now


def intervals(starts: list[float]) -> list[float]:
    return [b - a for a, b in zip(starts, starts[1:], strict=False)]


def test_a_dear_frame_slows_the_rate_to_its_share_of_a_core(stand_in_clock):
    """50 Hz asked, 20 ms of CPU a frame: at most MAX_CPU_SHARE of a core, i.e. a frame
    every 0.2 s at the fastest (uncapped: one every 0.02 s)."""
    model = DearModel(0.02, stand_in_clock)
    got = []
    ticker = SceneTicker(model, [lambda topic, msg, w, ns: got.append(topic)], rate_hz=50.0)
    try:
        assert model.done.wait(60.0)
    finally:
        ticker.close(final=False)
    gaps = intervals(model.starts[:4])
    assert len(gaps) == 3 and min(gaps) >= 0.02 / MAX_CPU_SHARE - 1e-9, gaps
    assert got and set(got) == {"/lambda2"} and ticker.frame_cpu_s >= 0.02


def test_a_cheap_frame_keeps_the_rate_and_a_failing_sink_does_not_stop_the_others(
        stand_in_clock):
    model = DearModel(0.0, stand_in_clock)
    got = []

    def broken(topic, msg, w, ns):
        raise RuntimeError("disk full")

    ticker = SceneTicker(model, [broken, lambda topic, msg, w, ns: got.append(topic)],
                         rate_hz=50.0)
    try:
        assert model.done.wait(60.0)
    finally:
        ticker.close(final=False)
    assert intervals(model.starts[:4]) == pytest.approx([0.02] * 3)  # 50 Hz, as asked
    assert len(got) >= 4  # the second sink got every frame the first one failed
