"""A slot's plan scans its own snapshot while scans are cheap, and not once they are dear:
the detector here costs what the test says on the planner's (fake) wall clock."""

from __future__ import annotations

import pytest

from groundstation.planner.config import PlanConfig
from groundstation.planner.process import INLINE_SCAN_MAX_S, PlannerProcess
from groundstation.protocol.clock import MissionClock
from tests.unit.planner.test_planner_process import MISSION, START, FakeLink, Wall, sessions  # noqa: F401


class CostlyDetector:
    """Finds nothing; each call advances ``wall`` by ``cost_s`` and is counted."""

    def __init__(self, wall: Wall, cost_s: float) -> None:
        self.wall, self.cost_s, self.calls = wall, cost_s, 0

    def __call__(self, *args, **kwargs) -> list:
        self.calls += 1
        self.wall.now += self.cost_s
        return []


@pytest.fixture
def make(sessions, tmp_path):  # noqa: F811
    made = []

    def build(cost_s: float):
        wall, unix = Wall(100.0), Wall(1_800_000_000.0)
        link = FakeLink("uav", MISSION.team("uav").vehicle_ids)
        detector = CostlyDetector(wall, cost_s)
        cfg = PlanConfig(mission_path=tmp_path / "m.toml", team="uav", out_dir=tmp_path)
        proc = PlannerProcess(MISSION, cfg, link, sessions[0], MissionClock(1.0, unix.now, wall=unix),
                              wall=wall, say=lambda _: None, detector=detector, cpu=wall)
        made.append(proc)
        for v in link.vehicles:
            link.hear(v, START[v], wall.now)
        return proc, link, detector

    yield build
    for p in made:
        p.close()


def plays(proc: PlannerProcess, link: FakeLink, k: int) -> dict:
    for v in link.vehicles:  # fresh telemetry for this slot
        link.hear(v, START[v], proc.wall())
    return proc.play_update(k)


def test_cheap_scans_run_in_every_slot(make):
    proc, link, detector = make(INLINE_SCAN_MAX_S / 10)
    for k in (1, 3, 5):
        before = detector.calls
        rec = plays(proc, link, k)
        assert detector.calls == before + 1  # this slot's own snapshot was scanned
        assert set(rec["setpoints"]) == set(link.vehicles)


def test_dear_scans_leave_the_slot_to_the_streamers_findings(make):
    proc, link, detector = make(INLINE_SCAN_MAX_S * 10)
    plays(proc, link, 1)  # no scan timed yet: the first slot scans (and times it)
    assert detector.calls == 1 and not proc.scan_inline()
    for k in (3, 5):
        rec = plays(proc, link, k)
        assert detector.calls == 1  # no scan inside the plan's latency
        assert set(rec["setpoints"]) == set(link.vehicles)
        assert rec["latency_ms"] < INLINE_SCAN_MAX_S * 10 * 1e3  # the dear scan is not in it


def test_no_dear_scan_starts_while_a_plan_is_made(make):
    cheap, _, _ = make(INLINE_SCAN_MAX_S / 10)
    dear, link, _ = make(INLINE_SCAN_MAX_S * 10)
    plays(cheap, cheap.link, 1)
    plays(dear, link, 1)
    for proc in (cheap, dear):
        proc.planning.set()
    assert not cheap._plan_near()  # a cheap scan may always run
    assert dear._plan_near()
