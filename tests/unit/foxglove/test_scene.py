"""SceneModel on hand-written samples: robots, links by the link law, marks, lambda_2, location
fixes, and an MCAP of its messages whose every channel validates against its schema."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from mcap_schemas import decode_proto, validate_mcap

from groundstation.foxglove.render import wire
from groundstation.foxglove.scene import SceneModel
from groundstation.foxglove.ticker import recording_sink
from groundstation.mission import load_mission
from groundstation.protocol.payload import encode
from groundstation.protocol.picture import Alert, PictureTrack, PlanRecord
from groundstation.protocol.sim import AdversaryReport, Truth
from groundstation.protocol.vocab import AdversaryAction, AlertKind, Mode
from groundstation.recording import McapRecorder

ROOT = Path(__file__).resolve().parents[3]
#: Link laws of this mission (read off the TOML by hand): same team rho1 1, rho2 3, alpha 5;
#: cross team rho1 1.5, rho2 5, alpha 4. Origin 47.397742 N, 8.545594 E, 488 m.
MISSION = load_mission(ROOT / "missions" / "paper_case_study.toml")
LAW = {True: (1.0, 3.0, 5.0), False: (1.5, 5.0, 4.0)}
LAT0, LON0 = 47.397742, 8.545594
T_NS = 1_700_000_000_123_456_789


def hand_weight(p: np.ndarray, q: np.ndarray, same: bool) -> float:
    rho1, rho2, alpha = LAW[same]
    d = float(np.linalg.norm(p - q))
    if d < rho1:
        return 1.0
    return math.exp(-alpha * (d - rho1) / (rho2 - rho1)) if d <= rho2 else 0.0


def hand_lambda2(x: np.ndarray, teams: list[str], cut: set[tuple[int, int]] = frozenset()) -> float:
    n = len(x)
    w = np.zeros((n, n))
    for i in range(n):
        for j in range(n):
            if i != j and (min(i, j), max(i, j)) not in cut:
                w[i, j] = hand_weight(x[i], x[j], teams[i] == teams[j])
    return float(np.linalg.eigvalsh(np.diag(w.sum(1)) - w)[1])


IDS = list(MISSION.vehicle_ids)
TEAMS = list(MISSION.team_of)
#: Believed positions: the mission start with a few moves (links of all strengths).
BELIEVED = np.array(MISSION.positions_enu_m, dtype=float)
BELIEVED[1] += (0.5, -0.3, 0.0)
BELIEVED[7] += (-0.4, -1.0, 0.0)
TRUE = BELIEVED + np.array([[0.0, 0.0, 0.0]] * 6 + [[0.2, 0.1, 0.0]] * 6)


def track(i: int, healthy: bool = True) -> bytes:
    heard = {v: 0.9 for j, v in enumerate(IDS) if j != i}  # hears everyone: no link is cut
    return encode(PictureTrack(TEAMS[i], IDS[i], 4.0, tuple(BELIEVED[i]), heard, Mode.OFFBOARD,
                               True, healthy, 0.1))


def fed(with_truth: bool = True) -> SceneModel:
    s = SceneModel(MISSION)
    for i, v in enumerate(IDS):
        s.feed(f"picture/{TEAMS[i]}/track/{v}", track(i))
        if with_truth:
            s.feed(f"sim/truth/{v}", encode(Truth(v, TEAMS[i], 4.5, tuple(TRUE[i]), (0, 0, 0))))
    return s


def jam(a: str, b: str, active: bool = True) -> bytes:
    return encode(AdversaryReport("jammer1", AdversaryAction.JAM_LINK, (a, b), active, 5.0, 4.0,
                                  None, "link", {}))


def scene_of(messages) -> dict:
    (scene,) = [m for t, m in messages if t == "/scene"]
    w = wire(scene)
    return decode_proto(w.schema_name, w.schema_data, w.data)


def test_entity_per_robot_at_its_believed_position_with_ghost_at_truth():
    msg = scene_of(fed().messages(T_NS))
    robots = {e.id: e for e in msg.entities if e.id.startswith("robot/")}
    assert sorted(robots) == sorted(f"robot/{v}" for v in IDS)
    for i, v in enumerate(IDS):
        e = robots[f"robot/{v}"]
        assert e.frame_id == "world" and e.timestamp.seconds == 1_700_000_000
        assert e.timestamp.nanos == 123_456_789
        solid = [s for s in e.spheres if s.color.a == 1.0]
        ghost = [s for s in e.spheres if s.color.a < 1.0]
        p = solid[0].pose.position
        assert (p.x, p.y, p.z) == pytest.approx(tuple(BELIEVED[i]))
        g = ghost[0].pose.position
        assert (g.x, g.y, g.z) == pytest.approx(tuple(TRUE[i]))
        assert e.texts[0].text == v
        # a line from belief to truth only where they differ (the ugvs, moved 0.22 m)
        assert len(e.lines) == (1 if TEAMS[i] == "ugv" else 0)


def test_team_colours_differ():
    msg = scene_of(fed().messages(T_NS))
    colour = {e.id: (e.spheres[0].color.r, e.spheres[0].color.g, e.spheres[0].color.b)
              for e in msg.entities if e.id.startswith("robot/")}
    assert colour["robot/uav1"] == colour["robot/uav6"] != colour["robot/ugv1"]


def test_a_line_per_link_above_threshold_and_jammed_link_red():
    s = fed()
    s.feed("sim/adversary/jammer1", jam("uav2", "uav3"))  # a link of weight 0.16
    msg = scene_of(s.messages(T_NS))
    (links,) = [e for e in msg.entities if e.id == "links"]
    expected = {}
    for i in range(len(IDS)):
        for j in range(i + 1, len(IDS)):
            w = hand_weight(BELIEVED[i], BELIEVED[j], TEAMS[i] == TEAMS[j])
            if w > 0.05:
                expected[frozenset((tuple(BELIEVED[i]), tuple(BELIEVED[j])))] = (IDS[i], IDS[j])
    drawn = {}
    for line in links.lines:
        ends = frozenset((p.x, p.y, p.z) for p in line.points)
        drawn[ends] = line
    assert set(drawn) == set(expected)
    red = [expected[k] for k, line in drawn.items() if (line.color.r, line.color.g) == (1.0,
                                                                                       0.1)]
    assert red == [("uav2", "uav3")]
    # weaker links are fainter: alpha increases with the hand-computed weight
    alphas = sorted((hand_weight(*map(np.array, k), TEAMS[IDS.index(expected[k][0])] ==
                                 TEAMS[IDS.index(expected[k][1])]), line.color.a)
                    for k, line in drawn.items() if expected[k] != ("uav2", "uav3"))
    assert [a for _, a in alphas] == sorted(a for _, a in alphas)


def test_lambda2_believed_and_true_equal_a_direct_computation():
    s = fed()
    frame = s.frame()
    assert frame.lambda2_believed == pytest.approx(hand_lambda2(BELIEVED, TEAMS), rel=1e-9)
    assert frame.lambda2_true == pytest.approx(hand_lambda2(TRUE, TEAMS), rel=1e-9)
    s.feed("sim/adversary/jammer1", jam("uav1", "uav2"))  # the adversary cuts one TRUE link
    assert s.frame().lambda2_true == pytest.approx(hand_lambda2(TRUE, TEAMS, {(0, 1)}), rel=1e-9)
    lam = [m for t, m in s.messages(T_NS) if t == "/lambda2"][0]
    assert set(lam) == {"t_s", "believed", "true"} and lam["t_s"] == 5.0


def test_no_truth_no_true_lambda2():
    lam = [m for t, m in fed(with_truth=False).messages(T_NS) if t == "/lambda2"][0]
    assert set(lam) == {"t_s", "believed"}


def test_location_fix_from_a_small_offset_formula():
    s = fed()
    fixes = {t: m for t, m in s.messages(T_NS) if t.startswith("/location/")}
    assert sorted(fixes) == sorted(f"/location/{v}" for v in IDS)
    a, e2 = 6_378_137.0, 0.00669437999014  # WGS-84; metres of a degree at the origin:
    s2 = math.sin(math.radians(LAT0)) ** 2
    r_north = a * (1 - e2) / (1 - e2 * s2) ** 1.5  # meridian radius of curvature
    r_east = a / math.sqrt(1 - e2 * s2) * math.cos(math.radians(LAT0))  # parallel's radius
    for i, v in enumerate(IDS):
        w = wire(fixes[f"/location/{v}"])
        fix = decode_proto(w.schema_name, w.schema_data, w.data)
        e, n, u = BELIEVED[i]
        lat = LAT0 + math.degrees(n / r_north)
        lon = LON0 + math.degrees(e / r_east)
        assert fix.latitude == pytest.approx(lat, abs=1e-7)  # 1e-7 deg ~ 1 cm
        assert fix.longitude == pytest.approx(lon, abs=1e-7)
        assert fix.altitude == pytest.approx(488.0 + u, abs=0.01)
        assert fix.frame_id == v


def test_spoofed_and_flooded_marked_while_in_force():
    s = fed()
    spoof = Alert("uav", 5.0, 2, AlertKind.SPOOFING, ("uav3",), True, {"residual_m": 4.0}, "x")
    s.feed("picture/uav/alert", encode(spoof))
    s.feed("sim/adversary/flooder", encode(AdversaryReport(
        "flooder", AdversaryAction.FLOOD_NODE, ("ugv2",), True, 5.0, 4.0, None, "node", {})))
    texts = {e.id: e.texts[0].text for e in scene_of(s.messages(T_NS)).entities if e.texts}
    assert texts["robot/uav3"] == "uav3 SPOOFED" and texts["robot/ugv2"] == "ugv2 FLOODED"
    assert texts["robot/uav1"] == "uav1"
    cleared = Alert("uav", 6.0, 3, AlertKind.SPOOFING, ("uav3",), False, {}, "cleared")
    s.feed("picture/uav/alert", encode(cleared))
    texts = {e.id: e.texts[0].text for e in scene_of(s.messages(T_NS)).entities if e.texts}
    assert texts["robot/uav3"] == "uav3"


def test_a_silent_adversary_stops_marking_after_stale_s():
    now = [100.0]
    s = SceneModel(MISSION, stale_s=3.0, wall=lambda: now[0])
    flood = encode(AdversaryReport("flooder", AdversaryAction.FLOOD_NODE, ("ugv2",), True, 5.0,
                                   4.0, None, "node", {}))
    s.feed("sim/adversary/flooder", flood)
    s.feed("picture/ugv/track/ugv2", track(IDS.index("ugv2")))

    def text():
        return {e.id: e.texts[0].text for e in scene_of(s.messages(T_NS)).entities
                if e.texts}["robot/ugv2"]

    now[0] += 2.9  # reports every 0.5 mission s: still in force
    assert text() == "ugv2 FLOODED"
    now[0] += 0.2  # killed: no report for over 3 s, its noise lapsed with it
    assert text() == "ugv2"
    s.feed("sim/adversary/flooder", flood)  # heard again
    assert text() == "ugv2 FLOODED"


def test_logs_alerts_and_process_events_once_and_malformed_counted():
    s = fed()
    s.feed("picture/uav/track/uav1", b"{not json")
    s.feed("sim/truth/uav1", b'{"v":1,"kind":"truth"}')
    s.feed("picture/uav/track/nobody", encode(PictureTrack(  # a vehicle outside the mission
        "uav", "nobody", 4.0, (0, 0, 3), {}, Mode.HOLD, True, True, 0.0)))
    s.feed("swarm/uav/uav1/state", b"ignored")  # a key the scene does not show
    assert s.malformed == {"picture": 2, "sim": 1}
    s.feed("picture/uav/alert", encode(Alert("uav", 5.0, 2, AlertKind.JAMMING, ("uav1", "uav2"),
                                             True, {}, "both ends silent")))
    s.log("uav-planner exited with code 1", "error")
    with pytest.raises(ValueError, match="log level"):
        s.log("x", "loud")
    first = [m for t, m in s.messages(T_NS) if t == "/log"]
    assert len(first) == 2
    assert [m for t, m in s.messages(T_NS) if t == "/log"] == []
    texts = [decode_proto(wire(m).schema_name, wire(m).schema_data, wire(m).data).message
             for m in first]
    assert "raised jamming on uav1-uav2" in texts[0] and "exited" in texts[1]


def test_mcap_of_scene_and_payloads_validates(tmp_path):
    path = tmp_path / "scene.mcap"
    s = fed()
    plan = PlanRecord("uav", 1, 2.0, 0.1, 0.2, None, "moved", "", 5.0, 4.0, 9.0,
                      {"uav1": (0.0, 0.0, 3.0)}, (), ())
    with McapRecorder(path) as rec:
        rec.record("picture/uav/plan", encode(plan))
        rec.record("sim/truth/uav1", encode(Truth("uav1", "uav", 1.0, (0, 0, 3), (0, 0, 0))))
        s.log("started")
        sink = recording_sink(rec)
        for k in range(3):
            for topic, msg in s.messages(T_NS + k * 200_000_000):
                sink(topic, msg, wire(msg), T_NS + k * 200_000_000)
    counts = validate_mcap(path)
    assert counts["/scene"] == 3 and counts["/lambda2"] == 3 and counts["/log"] == 1
    assert counts["/tf"] == 3 * len(IDS) and counts["/location/ugv6"] == 3
    assert counts["picture/uav/plan"] == 1
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    by_topic = {c.topic: (c.message_encoding, summary.schemas[c.schema_id])
                for c in summary.channels.values()}
    assert by_topic["/scene"][0] == "protobuf"
    assert (by_topic["/scene"][1].name, by_topic["/scene"][1].encoding) == (
        "foxglove.SceneUpdate", "protobuf")
    assert by_topic["/lambda2"][1].encoding == "jsonschema"
    assert json.loads(by_topic["/lambda2"][1].data)["properties"]["true"]["type"] == "number"


def test_schema_check_catches_a_bad_message(tmp_path):
    """The validator used above can fail: a /lambda2 message off its schema is refused."""
    path = tmp_path / "bad.mcap"
    lam = next(m for t, m in fed().messages(T_NS) if t == "/lambda2")
    w = wire(lam)
    with McapRecorder(path) as rec:
        rec.record_encoded("/lambda2", (w.schema_name, w.schema_encoding, w.schema_data),
                           "json", b'{"t_s": "late"}', T_NS)
    with pytest.raises(AssertionError, match="lambda2"):
        validate_mcap(path)


def test_a_truth_or_track_that_lies_is_refused_and_the_honest_one_shown():
    """The scene draws what the key names, where a vehicle of the mission can be: a truth
    1e200 m away, a truth on another vehicle's key and a track 50 km off are refused (counted
    by reason); an honest truth afterwards is drawn."""
    s = SceneModel(MISSION)
    s.feed("sim/truth/uav1", encode(Truth("uav1", "uav", 1.0, (1e200, 0.0, 3.0), (0, 0, 0))))
    s.feed("sim/truth/uav1", encode(Truth("uav2", "uav", 1.0, (0.0, 0.0, 3.0), (0, 0, 0))))
    s.feed("picture/uav/track/uav1", encode(PictureTrack(
        "uav", "uav1", 1.0, (50_000.0, 0, 3), {}, Mode.HOLD, True, True, 0.0)))
    assert s.truth == {} and s.tracks == {}
    assert s.malformed == {"sim": 2, "picture": 1}
    assert s.refusals == {"truth.position_enu_m outside the mission box": 1,
                          "truth.vehicle_id disagrees with the key": 1,
                          "track.position_enu_m outside the mission box": 1}
    s.feed("sim/truth/uav1", encode(Truth("uav1", "uav", 2.0, (0.5, 0.0, 3.0), (0, 0, 0))))
    assert s.truth["uav1"].position_enu_m == (0.5, 0.0, 3.0)
