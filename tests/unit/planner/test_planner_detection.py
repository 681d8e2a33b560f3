"""Detection and response in PlannerProcess (fake TeamLink, fake clocks, real loopback Zenoh):
a spoofed UAV is frozen, re-estimated from its radios and alerted until its fix agrees
again; a flooded one is removed; a jammed link is cut; an honest picture raises nothing;
an alert is raised once and cleared once however many updates see it."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from groundstation.believed import PictureFeed
from groundstation.mission import parse_mission
from groundstation.model.faults import Faults
from groundstation.model.links import weight
from groundstation.planner.alerts import Finding
from groundstation.planner.config import PlanConfig
from groundstation.planner.process import PlannerProcess
from groundstation.protocol import keys
from groundstation.protocol.clock import MissionClock
from groundstation.protocol.payload import encode
from groundstation.protocol.picture import PictureTrack
from groundstation.protocol.vocab import AlertKind
from groundstation.transport.team_link import Track
from groundstation.transport.zenoh_link import listen_locators, open_session, subscribe

# Three UAVs 1.4 m apart at 2 m, three UGVs under them: every link heard, on the law's slope.
MISSION = parse_mission("""
name = "three-by-three"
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
updates = 8
max_step_m = 0.5
slot_s = 2.0
tolerance = 1e-3
[[teams]]
name = "uav"
transport = "mavlink"
period = 2
offset = 0
min_separation_m = 0.6325
altitude_m = [1.5, 3.0]
positions = [[0.0, 0.0, 2.0], [1.4, 0.0, 2.0], [0.7, 1.2, 2.0]]
[[teams]]
name = "ugv"
transport = "zenoh"
period = 2
offset = 1
min_separation_m = 0.6325
altitude_m = [0.0, 0.0]
positions = [[0.0, 0.4, 0.0], [1.4, 0.4, 0.0], [0.7, 1.6, 0.0]]
""", "three-by-three.toml")
IDS = MISSION.vehicle_ids
TEAM = dict(zip(IDS, (t.name for t in MISSION.teams for _ in t.vehicle_ids), strict=True))
TRUTH = dict(zip(IDS, (p for t in MISSION.teams for p in t.positions_enu_m), strict=True))
LINKS = MISSION.game_spec().links


def heard(v: str, truth: dict, silent=frozenset(), rng=None) -> dict[str, float]:
    """What v's radio reports: the link law at the TRUE distances (plus noise), minus ``silent``
    links (pairs as frozensets, or a vehicle id: all its links)."""
    out = {}
    for u in IDS:
        if u == v or v in silent or u in silent or frozenset((u, v)) in silent:
            continue
        law = LINKS.same_team if TEAM[u] == TEAM[v] else LINKS.cross_team
        q = float(weight(np.linalg.norm(np.subtract(truth[u], truth[v])), law))
        if rng is not None:
            q = float(np.clip(q + rng.normal(0.0, 0.02), 0.0, 1.0))
        if q > 0.0:
            out[u] = q
    return out


class Wall:
    def __init__(self, now: float) -> None:
        self.now = now

    def __call__(self) -> float:
        return self.now


class FakeLink:
    """The TeamLink protocol on plain data: tracks are what the test says it heard."""

    def __init__(self) -> None:
        self.heard: dict[str, Track] = {}
        self.setpoints: list[tuple[str, tuple[float, float, float]]] = []

    def hear(self, v: str, fix, neighbours: dict[str, float], received_s: float) -> None:
        self.heard[v] = Track(v, tuple(fix), (0.0, 0.0, 0.0), neighbours, "offboard", True,
                              received_s)

    def start(self) -> None:
        pass

    def tracks(self) -> dict[str, Track]:
        return dict(self.heard)

    def engage(self, vehicle_id: str) -> None:
        pass

    def send_setpoint(self, vehicle_id: str, position_enu_m) -> None:
        self.setpoints.append((vehicle_id, tuple(position_enu_m)))

    def problems(self) -> list[str]:
        return []

    def close(self) -> None:
        pass


def wait_until(predicate, timeout_s: float, what: str):
    deadline = time.monotonic() + timeout_s
    while not (got := predicate()):
        assert time.monotonic() < deadline, f"no {what} within {timeout_s} s"
        time.sleep(0.05)
    return got


class Field:
    """The uav planner under test, its fake link and wall, and the other side of the picture
    (a peer session playing the ugv team's planner and listening to everything)."""

    def __init__(self, mine, other, tmp_path, detector=None) -> None:
        self.wall, unix = Wall(100.0), Wall(1_800_000_000.0)
        self.link, self.said, self.other = FakeLink(), [], other
        cfg = PlanConfig(mission_path=tmp_path / "m.toml", team="uav", out_dir=tmp_path)
        self.proc = PlannerProcess(MISSION, cfg, self.link, mine,
                                   MissionClock(1.0, unix.now, wall=unix), wall=self.wall,
                                   say=self.said.append, detector=detector)
        self.feed = PictureFeed()
        self.sub = subscribe(other, keys.ALL_PICTURE, self.feed.on_sample)
        self.pubs = {v: other.declare_publisher(keys.track_key("ugv", v))
                     for v in MISSION.team("ugv").vehicle_ids}
        self.round = 0
        self.rng = np.random.default_rng(11)  # the radios' quality noise, as the simulators'

    def tell(self, fixes: dict, silent=frozenset(), rng=None) -> None:
        """One round of telemetry (uav fixes as given) and ugv picture, radios from TRUTH."""
        self.round += 1
        rng = rng or self.rng
        for v in MISSION.team("uav").vehicle_ids:
            self.link.hear(v, fixes.get(v, TRUTH[v]), heard(v, TRUTH, silent, rng), self.wall.now)
        for v, pub in self.pubs.items():
            pub.put(encode(PictureTrack("ugv", v, float(self.round), TRUTH[v],
                                        heard(v, TRUTH, silent, rng), "offboard", True, True,
                                        0.1)))

    def settle(self, fixes: dict, silent=frozenset(), rng=None) -> None:
        """Tell until this round's ugv picture is what the planner holds, and the planner's
        own picture reaches the listener (so its alerts will)."""
        def landed():
            self.tell(fixes, silent, rng)
            obs, _, _, tracks = self.proc.observe()
            self.proc._stream_once(self.proc.clock.now_s(), tracks, [])
            mine, _ = self.proc.picture.snapshot()
            theirs, _ = self.feed.snapshot()
            return (all(v in mine and mine[v][0].t_s == self.round for v in self.pubs)
                    and all(v in theirs for v in self.proc.own))
        wait_until(landed, 20, "the picture both ways")

    def scans(self, fixes: dict, k: int, silent=frozenset(), rng=None, n: int = 8,
              step_s: float = 0.5) -> None:
        """``n`` scans ``step_s`` wall seconds apart (speedup 1), each on fresh telemetry (the
        planner's streamer scans between the slots: a finding must last to be raised)."""
        for _ in range(n):
            self.wall.now += step_s
            self.settle(fixes, silent, rng)
            self.proc.detect(k, self.proc.observe()[0])

    def alerts(self):
        return [a for a in self.feed.alert_log() if a.team == "uav"]

    def close(self) -> None:
        self.sub.undeclare()
        for p in self.pubs.values():
            p.undeclare()
        self.proc.close()


@pytest.fixture
def field(tmp_path):
    mine = open_session()
    other = made = None
    try:
        other = open_session(connect=listen_locators(mine))

        def make(detector=None) -> Field:
            nonlocal made
            made = Field(mine, other, tmp_path, detector)
            return made

        yield make
    finally:
        if made is not None:
            made.close()
        if other is not None:
            other.close()
        mine.close()


def test_an_honest_noisy_picture_raises_no_alert(field):
    f = field()
    rng = np.random.default_rng(7)
    for k in (1, 3, 5):
        f.scans({}, k, rng=rng, n=6)
        rec = f.proc.play_update(k)
        wait_until(lambda k=k: ("uav", k) in f.feed.plans, 20, f"plan record {k}")
        assert sorted(rec["setpoints"]) == ["uav1", "uav2", "uav3"]
    assert f.alerts() == [] and not any("ALERT" in s for s in f.said)


def test_a_spoofed_uav_is_frozen_re_estimated_and_alerted_until_its_fix_agrees(field, tmp_path):
    f = field()
    lie = (1.4, -1.0, 2.0)  # uav2's receiver says 1 m south of where its radios put it
    f.scans({"uav2": lie}, 1)
    rec = f.proc.play_update(1)
    assert sorted(rec["setpoints"]) == ["uav1", "uav3"]  # frozen: no setpoint for uav2
    assert "uav2" not in {v for v, _ in f.link.setpoints}
    raised = wait_until(f.alerts, 20, "the spoofing alert")
    assert [(a.alert_kind, a.targets, a.active) for a in raised] == [
        (AlertKind.SPOOFING, ("uav2",), True)]  # its honest neighbours are not flagged
    assert raised[0].evidence["residual_m"] > 0 and raised[0].evidence["ranges"] >= 3
    assert raised[0].k == 1 and "uav2" in raised[0].text
    assert any("ALERT raised spoofing uav2" in s and "residual_m=" in s for s in f.said)
    # the streamer sends it nothing, and the picture shows where the radios put it
    f.link.setpoints.clear()
    f.settle({"uav2": lie})

    def shows_the_radio_estimate():  # tracks published before the freeze may still arrive
        _, _, _, tracks = f.proc.observe()
        f.proc._stream_once(f.proc.clock.now_s(), tracks, [])
        tr = f.feed.snapshot()[0].get("uav2")
        return tr is not None and np.linalg.norm(np.subtract(tr[0].position_enu_m,
                                                             TRUTH["uav2"])) < 0.1

    wait_until(shows_the_radio_estimate, 20, "uav2's radio estimate on the picture")
    assert "uav2" not in {v for v, _ in f.link.setpoints}
    # seen again next update: not re-published
    f.proc.play_update(3)
    assert len(f.alerts()) == 1
    # the spoofer stops: the fix agrees with the radios (the rest filter forgets the lie)
    # (12 s: the drift CUSUM forgets a lie within a few agreeing tables, and the finding
    # clears CLEAR_S after the last scan that saw it)
    f.scans({}, 5, n=24)
    rec = f.proc.play_update(5)
    assert sorted(rec["setpoints"]) == ["uav1", "uav2", "uav3"]
    both = wait_until(lambda: len(f.alerts()) == 2 and f.alerts(), 20, "the clearance")
    assert [(a.alert_kind, a.targets, a.active, a.k) for a in both][1] == (
        AlertKind.SPOOFING, ("uav2",), False, 5)
    assert both[1].evidence == {"raised_update": 1.0}
    assert len((tmp_path / "alerts_uav.jsonl").read_text().splitlines()) == 2


def test_a_flooded_uav_is_planned_as_removed_and_alerted(field):
    f = field()
    f.scans({}, 1, silent={"uav3"})
    rec = f.proc.play_update(1)
    x = np.array([TRUTH[v] for v in IDS])
    remaining = MISSION.game_spec().lambda2(x, Faults(removed=[IDS.index("uav3")]))
    assert rec["lambda2_before"] == pytest.approx(remaining, rel=1e-6)
    assert rec["setpoints"]["uav3"] == pytest.approx(TRUTH["uav3"])  # removed: does not move
    got = wait_until(f.alerts, 20, "the flooding alert")
    assert [(a.alert_kind, a.targets, a.active) for a in got] == [
        (AlertKind.FLOODING, ("uav3",), True)]
    assert got[0].evidence["silent_links"] == 5


def test_a_jammed_link_is_cut_and_alerted(field):
    f = field()
    jammed = frozenset(("uav1", "ugv1"))
    f.scans({}, 1, silent={jammed})
    rec = f.proc.play_update(1)
    x = np.array([TRUTH[v] for v in IDS])
    cut = MISSION.game_spec().lambda2(x, Faults(cut_links=[(IDS.index("uav1"), IDS.index("ugv1"))]))
    assert rec["lambda2_before"] == pytest.approx(cut, rel=1e-6)
    got = wait_until(f.alerts, 20, "the jamming alert")
    assert [(a.alert_kind, a.targets, a.active) for a in got] == [
        (AlertKind.JAMMING, ("uav1", "ugv1"), True)]
    assert 0.1 <= got[0].evidence["model_weight"] <= 1.0


def test_an_injected_detector_is_raised_once_and_cleared_once(field):
    """The plumbing alone: what the detector says is what the picture and the log get."""
    verdicts: list[Finding] = []
    f = field(detector=lambda *_: list(verdicts))
    f.settle({})
    verdicts.append(Finding(AlertKind.JAMMING, ("uav1", "ugv2"), {"model_weight": 0.5}, "cut"))
    verdicts.append(Finding(AlertKind.FLOODING, ("ugv3",), {}, "not ours"))  # the ugv's to say
    f.scans({}, 1, n=4)
    f.proc.play_update(1)
    f.scans({}, 2, n=2)
    f.proc.play_update(3)
    verdicts.clear()
    f.scans({}, 5, n=8)
    f.proc.play_update(5)
    got = wait_until(lambda: len(f.alerts()) >= 2 and f.alerts(), 20, "raise and clear")
    assert [(a.targets, a.active, a.k) for a in got] == [(("uav1", "ugv2"), True, 1),
                                                        (("uav1", "ugv2"), False, 5)]
    assert sum("ALERT" in s for s in f.said) == 2



@pytest.mark.parametrize("fixes_go_on", [False, True])
def test_old_neighbour_tables_are_no_attack(field, fixes_go_on):
    """The UAVs' telemetry stops (their simulator died), or only their neighbour tables do
    (C2 loss: a table needs all of its datagrams, a fix one), while the UGVs drive on and stop
    hearing the UAVs. Old tables against new fixes look like lies: a vehicle heard last more
    than FRESH_S ago, or whose noisy table stopped changing, is not judged (nor judged by)."""
    f = field()
    f.scans({}, 1, n=4)
    f.proc.play_update(1)
    old = {v: dict(tr.neighbours) for v, tr in f.link.tracks().items()}
    f.wall.now += 1.5  # the UAVs' telemetry is 1.5 s old: older than FRESH_S, not stale_s
    moved = {v: (TRUTH[v][0] + 1.5, TRUTH[v][1], 0.0) for v in f.pubs}
    uavs = set(MISSION.team("uav").vehicle_ids)

    def landed():
        f.round += 1
        for v, pub in f.pubs.items():
            pub.put(encode(PictureTrack("ugv", v, float(f.round), moved[v],
                                        heard(v, {**TRUTH, **moved}, silent=uavs, rng=f.rng),
                                        "offboard", True, True, 0.1)))
        mine, _ = f.proc.picture.snapshot()
        return all(mine[v][0].t_s == f.round for v in f.pubs)

    for _ in range(6):  # the UGVs' picture moves on, fresh radios each time
        f.wall.now += 0.2
        wait_until(landed, 20, "the moved ugv picture")
        if fixes_go_on:  # same fixes, same (old) tables, heard just now
            for v, tr in f.link.tracks().items():
                f.link.hear(v, tr.position_enu_m, old[v], f.wall.now)
        assert f.proc.observe()[1] == []  # not lost yet
        f.proc.detect(3, f.proc.observe()[0])
    f.proc.play_update(3)
    wait_until(lambda: ("uav", 3) in f.feed.plans, 20, "plan record 3")
    assert f.alerts() == [] and not any("ALERT" in s for s in f.said)


def test_a_failing_detector_is_reported_once_and_the_setpoints_go_on(field, caplog):
    def boom(*_):
        raise RuntimeError("detector bug")

    f = field(detector=boom)
    f.settle({})
    streamer = threading.Thread(target=f.proc._streamer, daemon=True)
    streamer.start()
    try:
        wait_until(lambda: any("attack detection failed: RuntimeError: detector bug" in s
                               for s in caplog.messages), 20, "the problem")
        sent = len(f.link.setpoints)
        wait_until(lambda: len(f.link.setpoints) > sent + 6, 20, "setpoints after the failure")
    finally:
        f.proc.stop.set()
        streamer.join(timeout=10)
    assert not streamer.is_alive()
    assert sum("attack detection failed" in s for s in caplog.messages) == 1
