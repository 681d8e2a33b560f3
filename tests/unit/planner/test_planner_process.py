"""PlannerProcess on a fake TeamLink, fake clocks and real loopback Zenoh sessions: the rest
filter, stale -> lost -> removed, a UAV lost mid-game, the other team's picture going stale.
Radios report the link law at the positions told (an honest field: no attack detected)."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from groundstation.believed import assemble
from groundstation.mission import parse_mission
from groundstation.model.links import weight
from groundstation.planner.config import PlanConfig
from groundstation.planner.process import PlannerProcess
from groundstation.protocol import keys
from groundstation.protocol.clock import MissionClock
from groundstation.protocol.payload import encode
from groundstation.protocol.picture import PictureTrack
from groundstation.transport.team_link import Track
from groundstation.transport.zenoh_link import listen_locators, open_session

MISSION = parse_mission("""
name = "two-by-two"
origin = { lat_deg = 47.397742, lon_deg = 8.545594, alt_m = 488.0 }
[links.same_team]
rho1_m = 1.0
rho2_m = 3.0
alpha = 5.0
[links.cross_team]
rho1_m = 1.5
rho2_m = 5.0
alpha = 4.0
[game]
updates = 4
max_step_m = 1.0
slot_s = 2.0
tolerance = 1e-3
[[teams]]
name = "uav"
transport = "mavlink"
period = 2
offset = 0
min_separation_m = 0.6325
altitude_m = [2.0, 4.0]
positions = [[0.0, 0.0, 3.0], [2.0, 0.6, 3.0]]
[[teams]]
name = "ugv"
transport = "zenoh"
period = 2
offset = 1
min_separation_m = 0.6325
altitude_m = [0.0, 0.0]
positions = [[1.0, 2.5, 0.0], [3.0, 3.0, 0.0]]
""", "two-by-two.toml")
STALE_S = 3.0
START = dict(zip(MISSION.vehicle_ids, (p for t in MISSION.teams for p in t.positions_enu_m),
                 strict=True))


def law(v: str, world: dict) -> dict[str, float]:
    """v's neighbour table in ``world`` ({id: position}): the link law at the distances."""
    links = MISSION.game_spec().links
    out = {}
    for u, p in world.items():
        if u != v:
            q = float(weight(np.linalg.norm(np.subtract(p, world[v])),
                             links.same_team if u[:3] == v[:3] else links.cross_team))
            if q > 0.0:
                out[u] = q
    return out


class Wall:
    """A settable clock (seconds), for the planner's monotonic wall and the mission clock."""

    def __init__(self, now: float) -> None:
        self.now = now

    def __call__(self) -> float:
        return self.now


class FakeLink:
    """The TeamLink protocol on plain data: tracks are what the test says it heard."""

    def __init__(self, team: str, vehicles: tuple[str, ...]) -> None:
        self.team, self.vehicles = team, vehicles
        self.heard: dict[str, Track] = {}
        self.setpoints: list[tuple[str, tuple[float, float, float]]] = []
        self.engaged: list[str] = []
        self.world = dict(START)

    def hear(self, v: str, position, received_s: float, velocity=(0.0, 0.0, 0.0)) -> None:
        self.world[v] = tuple(position)
        self.heard[v] = Track(v, tuple(position), tuple(velocity), law(v, self.world), "offboard",
                              True, received_s)

    def start(self) -> None:
        pass

    def tracks(self) -> dict[str, Track]:
        return dict(self.heard)

    def engage(self, vehicle_id: str) -> None:
        self.engaged.append(vehicle_id)

    def send_setpoint(self, vehicle_id: str, position_enu_m) -> None:
        self.setpoints.append((vehicle_id, tuple(position_enu_m)))

    def problems(self) -> list[str]:
        return []

    def close(self) -> None:
        pass


@pytest.fixture
def sessions():
    """The planner's Zenoh session and a second peer connected to it (the other team)."""
    mine = open_session()
    other = None
    try:
        other = open_session(connect=listen_locators(mine))
        yield mine, other
    finally:
        if other is not None:
            other.close()
        mine.close()


@pytest.fixture
def planner(sessions, tmp_path):
    """``planner()`` -> (PlannerProcess of team uav, its FakeLink, its wall, lines said)."""
    made = []

    def make():
        wall, unix = Wall(100.0), Wall(1_800_000_000.0)
        link = FakeLink("uav", MISSION.team("uav").vehicle_ids)
        said: list[str] = []
        cfg = PlanConfig(mission_path=tmp_path / "m.toml", team="uav", out_dir=tmp_path,
                         stale_s=STALE_S)
        clock = MissionClock(1.0, unix.now, wall=unix)
        proc = PlannerProcess(MISSION, cfg, link, sessions[0], clock, wall=wall, say=said.append)
        made.append(proc)
        return proc, link, wall, said

    yield make
    for p in made:
        p.close()


def wait_until(predicate, timeout_s: float, what: str):
    deadline = time.monotonic() + timeout_s
    while not (got := predicate()):
        assert time.monotonic() < deadline, f"no {what} within {timeout_s} s"
        time.sleep(0.05)
    return got


def test_a_resting_vehicle_is_averaged_and_a_moving_one_is_its_latest_fix(planner):
    proc, link, wall, _ = planner()
    # uav1 at rest: 2-3 cm of GNSS noise about (0, 0, 3.01); FILTER_S = 1.5 s at speedup 1
    fixes = [(100.0, (0.02, 0.0, 3.0)), (100.5, (-0.02, 0.01, 3.0)), (101.0, (0.0, -0.01, 3.03))]
    for t, p in fixes:
        wall.now = t
        link.hear("uav1", p, t)
        link.hear("uav2", (1.0 + (t - 100.0), 0.6, 3.0), t, velocity=(1.0, 0.0, 0.0))
        obs, lost, _, _ = proc.observe()
    assert obs["uav1"].position_enu_m == pytest.approx((0.0, 0.0, 3.01), abs=1e-9)
    assert obs["uav2"].position_enu_m == pytest.approx((2.0, 0.6, 3.0))  # moving: latest
    assert lost == []
    # 1.4 s later the first two fixes are older than the filter window: mean of the last two
    wall.now = 102.4
    link.hear("uav1", (0.1, 0.0, 3.0), 102.4)
    obs, _, _, _ = proc.observe()
    assert obs["uav1"].position_enu_m == pytest.approx((0.05, -0.005, 3.015), abs=1e-9)
    # moving again: the filter forgets, the latest fix is used at once
    link.hear("uav1", (0.6, 0.0, 3.0), 102.5, velocity=(0.5, 0.0, 0.0))
    obs, _, _, _ = proc.observe()
    assert obs["uav1"].position_enu_m == pytest.approx((0.6, 0.0, 3.0))


def test_a_silent_vehicle_is_lost_after_stale_s_and_removed_from_the_view(planner):
    proc, link, wall, _ = planner()
    link.hear("uav1", START["uav1"], 100.0)
    link.hear("uav2", START["uav2"], 100.0)
    wall.now = 100.0 + STALE_S - 0.1
    link.hear("uav2", START["uav2"], wall.now)
    obs, lost, _, _ = proc.observe()
    assert lost == [] and obs["uav1"].alive and obs["uav2"].alive
    wall.now = 100.0 + STALE_S + 0.1  # uav1 silent for more than stale_s
    link.hear("uav2", START["uav2"], wall.now)
    obs, lost, _, _ = proc.observe()
    assert lost == ["uav1"] and not obs["uav1"].alive and obs["uav2"].alive
    view = assemble(proc.spec, obs)
    uav1, uav2 = MISSION.vehicle_ids.index("uav1"), MISSION.vehicle_ids.index("uav2")
    assert uav1 in view.faults.removed and uav2 not in view.faults.removed
    # heard again: alive, back in the view
    link.hear("uav1", START["uav1"], wall.now)
    obs, lost, _, _ = proc.observe()
    assert lost == [] and MISSION.vehicle_ids.index("uav1") not in assemble(proc.spec, obs).faults.removed


def test_a_uav_lost_mid_game_gets_no_more_setpoints_and_the_record_says_so(planner, tmp_path):
    proc, link, wall, said = planner()
    for v in ("uav1", "uav2"):
        link.hear(v, START[v], wall.now)
    first = proc.play_update(1)
    assert sorted(first["setpoints"]) == ["uav1", "uav2"] and first["lost"] == []
    assert sorted(v for v, _ in link.setpoints) == ["uav1", "uav2"]

    wall.now += STALE_S + 1.0  # uav1 falls silent; uav2 keeps reporting
    link.hear("uav2", first["setpoints"]["uav2"], wall.now)
    link.setpoints.clear()
    third = proc.play_update(3)
    assert third["lost"] == ["uav1"] and sorted(third["setpoints"]) == ["uav2"]
    assert [v for v, _ in link.setpoints] == ["uav2"]
    assert "lost: uav1" in said[-1]
    # the streamer's next round: setpoints for uav2 only
    link.setpoints.clear()
    obs, lost, _, tracks = proc.observe()
    proc._stream_once(proc.clock.now_s(), tracks, lost)
    assert [v for v, _ in link.setpoints] == ["uav2"]
    # what a killed planner leaves: one line per update played
    lines = [json.loads(x) for x in (tmp_path / "plan_uav.jsonl").read_text().splitlines()]
    assert [(r["k"], r["lost"]) for r in lines] == [(1, []), (3, ["uav1"])]
    # heard again: it gets setpoints again (its last target)
    link.hear("uav1", START["uav1"], wall.now)
    link.setpoints.clear()
    obs, lost, _, tracks = proc.observe()
    proc._stream_once(proc.clock.now_s(), tracks, lost)
    assert dict(link.setpoints)["uav1"] == pytest.approx(tuple(first["setpoints"]["uav1"]))


def test_a_stale_picture_of_the_other_team_is_reported_and_play_goes_on(planner, sessions):
    proc, link, wall, said = planner()
    _, other = sessions
    for v in ("uav1", "uav2"):
        link.hear(v, START[v], wall.now)
    seen = {"ugv1": (1.2, 2.4, 0.0), "ugv2": (3.1, 2.9, 0.0)}
    pubs = {v: other.declare_publisher(keys.track_key("ugv", v)) for v in seen}

    sent = [0]  # each round's tracks carry t_s = the round's number

    def publish_until_heard():
        sent[0] += 1
        for v, p in seen.items():
            pubs[v].put(encode(PictureTrack("ugv", v, float(sent[0]), p,
                                            law(v, {**START, **seen}), "offboard", True, True,
                                            0.1)))
        obs, _, stale, _ = proc.observe()
        return set(seen) <= set(obs) and stale == [] and obs

    obs = wait_until(publish_until_heard, 20, "the ugv picture")
    for v, p in seen.items():
        assert obs[v].position_enu_m == pytest.approx(p) and obs[v].alive

    def last_round_arrived():  # nothing still in flight that would refresh the picture later
        tracks, _ = proc.picture.snapshot()
        return all(tracks[v][0].t_s == sent[0] for v in seen)

    wait_until(last_round_arrived, 20, "the last round of tracks")

    wall.now += STALE_S + 0.5  # the other planner falls silent
    for v in ("uav1", "uav2"):
        link.hear(v, START[v], wall.now)
    obs, lost, stale, _ = proc.observe()
    assert stale == ["ugv"] and lost == []
    for v, p in seen.items():  # the last picture is kept
        assert obs[v].position_enu_m == pytest.approx(p)
    rec = proc.play_update(1)
    assert rec["stale"] == ["ugv"] and sorted(rec["setpoints"]) == ["uav1", "uav2"]
    assert "picture of ugv stale, playing on with the last one" in said[-1]
    for p in pubs.values():
        p.undeclare()


def test_a_forged_picture_is_refused_counted_and_said_among_the_problems(planner, sessions,
                                                                        caplog):
    """Tracks 20 km beyond this mission's field (believable near some other origin, not here)
    or on another vehicle's key never reach the planner's view; its problems say why; the
    honest track beside them is heard."""
    proc, link, wall, said = planner()
    _, other = sessions
    for v in ("uav1", "uav2"):
        link.hear(v, START[v], wall.now)
    far = (20_000.0, 0.0, 0.0)

    def track(v: str, p) -> bytes:
        return encode(PictureTrack("ugv", v, 1.0, p, {}, "offboard", True, True, 0.1))

    def forge_and_tell_until_heard():
        other.put(keys.track_key("ugv", "ugv1"), track("ugv1", far))
        other.put(keys.track_key("ugv", "ugv1"), track("ugv2", START["ugv2"]))  # ugv2 on ugv1's key
        other.put(keys.track_key("ugv", "ugv2"), track("ugv2", START["ugv2"]))  # honest
        obs = proc.observe()[0]
        return "ugv2" in obs and proc.picture.refused >= 2 and obs

    obs = wait_until(forge_and_tell_until_heard, 20, "the honest ugv2 track")
    assert "ugv1" not in obs and obs["ugv2"].position_enu_m == pytest.approx(START["ugv2"])
    assert set(proc.picture.refusals) == {"track.position_enu_m outside the mission box",
                                          "track.team or vehicle_id disagrees with the key"}
    with caplog.at_level("WARNING"):
        proc._report_problems()
    problems = [r.getMessage() for r in caplog.records if "PROBLEM" in r.getMessage()]
    assert any("picture feed: refused" in p and "outside the mission box" in p for p in problems)
    assert any("disagrees with the key" in p for p in problems)
