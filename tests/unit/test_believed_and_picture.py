"""The planner's view (heard links, lost vehicles) and the picture codec."""

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from groundstation.believed import Observed, PictureFeed, assemble
from groundstation.mission import load_mission
from groundstation.model.links import weight_matrix
from groundstation.protocol import picture
from groundstation.protocol.payload import PayloadError, encode

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def mission():
    return load_mission(ROOT / "missions" / "paper_case_study.toml").game_spec()


def everyone_hears_everyone(mission):
    ids = mission.vehicle_ids
    x = mission.start_m
    w = weight_matrix(x, mission.team_array, mission.links)
    return {v: Observed(tuple(x[i]), {ids[j]: float(w[i, j]) for j in range(len(ids)) if w[i, j] > 0},
                        True) for i, v in enumerate(ids)}


def test_full_view_is_the_start_configuration(mission):
    view = assemble(mission, everyone_hears_everyone(mission))
    assert view.faults.cut_links == () and view.faults.removed == () and view.unknown == ()
    np.testing.assert_array_equal(view.positions_m, mission.start_m)
    # README: the case study starts at lambda_2 = 0.016
    assert mission.lambda2(view.positions_m, view.faults) == pytest.approx(0.016,
                                                                                          abs=5e-4)


def test_reported_position_replaces_the_start(mission):
    obs = everyone_hears_everyone(mission)
    obs["ugv2"] = Observed((9.0, 9.0, 0.0), obs["ugv2"].neighbours, True)
    view = assemble(mission, obs)
    np.testing.assert_array_equal(view.positions_m[mission.vehicle_ids.index("ugv2")], [9.0, 9.0, 0.0])
    np.testing.assert_array_equal(mission.start_m, load_mission(
        ROOT / "missions" / "paper_case_study.toml").positions_enu_m)  # the spec is untouched


def test_unheard_link_is_cut_and_one_sided_report_is_enough(mission):
    obs = everyone_hears_everyone(mission)
    ids = mission.vehicle_ids
    a, b = "uav1", "uav2"
    assert b in obs[a].neighbours
    obs[a] = Observed(obs[a].position_enu_m, {k: q for k, q in obs[a].neighbours.items() if k != b}, True)
    assert assemble(mission, obs).faults.cut_links == ()          # uav2 still reports uav1
    obs[b] = Observed(obs[b].position_enu_m, {k: q for k, q in obs[b].neighbours.items() if k != a}, True)
    assert assemble(mission, obs).faults.cut_links == ((ids.index(a), ids.index(b)),)


def test_dead_and_unknown_vehicles_are_removed(mission):
    obs = everyone_hears_everyone(mission)
    obs["ugv3"] = Observed(obs["ugv3"].position_enu_m, obs["ugv3"].neighbours, False)
    del obs["uav6"]
    view = assemble(mission, obs)
    ids = mission.vehicle_ids
    assert set(view.faults.removed) == {ids.index("ugv3"), ids.index("uav6")}
    assert view.unknown == ("uav6",)


def test_picture_round_trip():
    t = picture.PictureTrack("uav", "uav1", 3.5, (1.0, 2.0, 3.0), {"uav2": 0.5}, "offboard", True,
                             True, 0.1)
    assert picture.decode_picture(encode(t)) == t
    p = picture.PlanRecord("ugv", 4, 7.9, 0.1, 0.2, None, "moved", "", 20.0, 15.0, 25.0,
                           {"ugv1": (1.0, 1.0, 0.0)}, ("ugv2",), ())
    assert picture.decode_picture(encode(p)) == p


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=300))
def test_picture_decode_raises_only_picture_errors(data):
    try:
        picture.decode_picture(data)
    except PayloadError:
        pass


@pytest.mark.parametrize("payload", [
    b'{"v": 2, "kind": "track"}', b'{"v": 1, "kind": "nope"}', b'[1, 2]',
    b'{"v": 1, "kind": "plan", "team": "a"}', b'\xff\xfe', b'{"v": 1, "kind": "track", "team": 1}',
])
def test_malformed_picture_payloads_are_refused(payload):
    with pytest.raises(PayloadError):
        picture.decode_picture(payload)


def test_alert_round_trip_and_the_feed_keeps_the_latest_alerts_in_order():
    feed = PictureFeed(ignore_team="ugv", max_alerts=3)
    alerts = [picture.Alert("uav", float(k), k, "jamming", ("uav1", "ugv4"), k % 2 == 1,
                            {"model_weight": 0.4}, f"alert {k}") for k in range(5)]
    assert picture.decode_picture(encode(alerts[0])) == alerts[0]
    for a in alerts:
        feed.on_sample("picture/uav/alert", encode(a))
    feed.on_sample("picture/ugv/alert", encode(picture.Alert(
        "ugv", 9.0, 9, "flooding", ("ugv2",), True, {}, "own team: ignored")))
    feed.on_sample("picture/uav/alert", b'{"v": 1, "kind": "alert", "team": "uav"}')
    assert feed.alert_log() == alerts[2:] and feed.dropped == 1


def test_an_unheard_link_weaker_than_the_noise_resolves_is_kept_at_its_model_weight(mission):
    obs = everyone_hears_everyone(mission)
    ids = mission.vehicle_ids
    w = weight_matrix(mission.start_m, mission.team_array, mission.links)
    i, j = ids.index("uav1"), ids.index("uav2")
    assert 0.0 < w[i, j] < 0.1  # the case study starts on weak links
    for a, b in (("uav1", "uav2"), ("uav2", "uav1")):
        obs[a] = Observed(obs[a].position_enu_m,
                          {k: q for k, q in obs[a].neighbours.items() if k != b}, True)
    assert (i, j) in assemble(mission, obs).faults.cut_links  # unheard both ways: cut
    assert (i, j) not in assemble(mission, obs, fade_weight=w[i, j] + 1e-6).faults.cut_links
    assert (i, j) in assemble(mission, obs, fade_weight=w[i, j] - 1e-6).faults.cut_links


def test_the_feed_trusts_the_key_not_the_body():
    """A track published by the UAV team's planner for a UGV (its own key, another team's
    vehicle), a body claiming another key, a track of no vehicle of its team: each is
    refused and counted; only the track that is what its key may carry is kept."""
    feed = PictureFeed()

    def track(team: str, vehicle: str) -> bytes:
        return encode(picture.PictureTrack(team, vehicle, 1.0, (0.0, 0.0, 0.0), {}, "offboard",
                                           True, True, 0.0))

    feed.on_sample("picture/uav/track/ugv3", track("uav", "ugv3"))   # speaks for a UGV
    feed.on_sample("picture/ugv/track/ugv3", track("uav", "ugv3"))   # body: another team
    feed.on_sample("picture/uav/track/uav1", track("uav", "uav2"))   # body: another vehicle
    feed.on_sample("picture/uav/track/uav01", track("uav", "uav01"))  # no index of a team
    feed.on_sample("picture/uav/track/uavx", track("uav", "uavx"))
    feed.on_sample("picture/ugv/alert", encode(picture.Alert(
        "uav", 1.0, 1, "jamming", ("uav1", "ugv4"), True, {}, "on the other team's key")))
    feed.on_sample("picture/uav/track/uav1", track("uav", "uav1"))   # honest
    tracks, seen = feed.snapshot()
    assert set(tracks) == {"uav1"} and set(seen) == {"uav"}
    assert feed.refused == 6 and feed.dropped == 0 and feed.alert_log() == []


def test_the_alerts_in_force_are_their_kinds_effects(mission):
    """A raised spoofing alert freezes its vehicle, a flooding one removes its, a jamming one
    cuts its link; a later clear of the same alert by the same team lifts it."""
    from groundstation.believed import alerted, removed_by_alerts
    from groundstation.model.faults import Faults

    ids = mission.vehicle_ids

    def alert(team, kind, targets, active, k):
        return picture.Alert(team, float(k), k, kind, tuple(targets), active, {}, "")

    log = [alert("ugv", "spoofing", ["ugv3"], True, 4), alert("ugv", "flooding", ["ugv2"], True, 5),
           alert("uav", "jamming", ["uav1", "ugv4"], True, 5), alert("ugv", "spoofing", ["uav9"], True, 5)]
    want = Faults(frozen=[ids.index("ugv3")], cut_links=[(ids.index("uav1"), ids.index("ugv4"))],
                  removed=[ids.index("ugv2")])
    assert alerted(log, mission) == want  # uav9 is no vehicle of the mission: ignored
    assert removed_by_alerts(log, mission) == {"ugv2"}
    log.append(alert("ugv", "spoofing", ["ugv3"], False, 7))
    assert alerted(log, mission).frozen == ()
