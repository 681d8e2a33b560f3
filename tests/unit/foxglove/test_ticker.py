"""The scene ticker: frames at the rate asked, slowed when a frame is dear, sinks isolated."""

import threading
import time

from groundstation.foxglove.ticker import MAX_CPU_SHARE, SceneTicker


class DearModel:
    """A scene whose every frame burns ``cpu_s`` of its thread's CPU time."""

    def __init__(self, cpu_s: float) -> None:
        self.cpu_s, self.frames = cpu_s, 0
        self.done = threading.Event()

    def messages(self, unix_ns: int):
        start = time.thread_time()
        while time.thread_time() - start < self.cpu_s:
            pass
        self.frames += 1
        if self.frames >= 4:
            self.done.set()
        return [("/lambda2", {"t_s": 0.0, "believed": None, "true": None})]


def test_a_dear_frame_slows_the_rate_to_its_share_of_a_core():
    """50 Hz asked, 20 ms of CPU a frame: at most MAX_CPU_SHARE of a core, i.e. a frame
    every 0.2 s at the fastest (uncapped: one every ~0.02-0.04 s). An upper bound on the
    frames in the wall time elapsed, which a loaded host only lowers."""
    model = DearModel(0.02)
    got = []
    t0 = time.monotonic()
    ticker = SceneTicker(model, [lambda topic, msg, w, ns: got.append(topic)], rate_hz=50.0)
    try:
        assert model.done.wait(30.0)
    finally:
        ticker.close(final=False)
    wall = time.monotonic() - t0
    period = 0.02 / MAX_CPU_SHARE
    assert model.frames <= wall / period + 1, (model.frames, wall)
    assert got and set(got) == {"/lambda2"} and ticker.frame_cpu_s >= 0.02


def test_a_cheap_frame_keeps_the_rate_and_a_failing_sink_does_not_stop_the_others():
    model = DearModel(0.0)
    got = []

    def broken(topic, msg, w, ns):
        raise RuntimeError("disk full")

    ticker = SceneTicker(model, [broken, lambda topic, msg, w, ns: got.append(topic)],
                         rate_hz=50.0)
    try:
        assert model.done.wait(30.0)
    finally:
        ticker.close(final=False)
    assert len(got) >= 4  # the second sink got every frame the first one failed
