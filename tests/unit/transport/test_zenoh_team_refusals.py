"""The planner's readers of Zenoh payloads refuse what a peer forges and keep working: the UGV
team link's states (``swarm/<team>/<id>/state``) and the picture feed (``picture/**``).
Each refusal is counted by reason and said among the problems; the next honest sample is
kept. Real payload codec, in-memory session."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest
from forged import NUMBERS, FakeSession, forged
from payload_examples import PLAN, STATE, TRACK

from groundstation.believed import PictureFeed
from groundstation.mission import load_mission
from groundstation.protocol import keys
from groundstation.protocol.payload import encode
from groundstation.transport.zenoh_team import ZenohTeamLink

MISSION = load_mission(Path(__file__).resolve().parents[3] / "missions" / "paper_case_study.toml")
BOX = MISSION.box()
KEY = keys.state_key("ugv", "ugv1")


@pytest.fixture
def link():
    session = FakeSession()
    lk = ZenohTeamLink(session, "ugv", ("ugv1", "ugv2"), clock=lambda: 7.0, box=BOX)
    lk.start()
    yield lk, session
    lk.close()


CASES = [
    *((n, KEY, forged(STATE, "position_enu_m", x, 0),
       "state malformed" if n != "1e200" else "state.position_enu_m outside the mission box")
      for n, x in NUMBERS.items()),
    ("speed", KEY, forged(STATE, "velocity_enu_m_s", 1e5, 1), "state.velocity_enu_m_s too fast"),
    ("quality", KEY, forged(STATE, "neighbours", {"ugv2": 1.01}), "state malformed"),
    ("type", KEY, forged(STATE, "armed", "yes"), "state malformed"),
    ("vehicle", keys.state_key("ugv", "ugv2"), forged(STATE, "vehicle_id", "ugv5"),
     "state.vehicle_id or team disagrees with the key"),
    ("team", KEY, forged(STATE, "team", "uav"), "state.vehicle_id or team disagrees with the key"),
]


@pytest.mark.parametrize(("what", "key", "data", "reason"), CASES, ids=[c[0] for c in CASES])
def test_a_forged_state_is_refused_and_an_honest_one_kept(link, what, key, data, reason):
    lk, session = link
    assert session.deliver(key, data) == 1
    assert lk.tracks() == {} and lk.refusals == {reason: 1}
    vid = keys.parse_vehicle_key(key)[1]
    [problem] = lk.problems()  # the planner says it (the link's problems are its PROBLEM lines)
    assert problem.startswith(f"{vid}: dropped 1 malformed state payload(s); last: ")
    if reason != "state malformed":
        assert problem.endswith(f"last: {reason}")
    session.deliver(KEY, encode(STATE))
    track = lk.tracks()["ugv1"]
    assert track.position_enu_m == STATE.position_enu_m and track.received_s == 7.0
    assert lk.refusals.total() == 1


def honest_track(**changes) -> bytes:
    return encode(replace(TRACK, **changes))


TRACK_KEY = keys.track_key("uav", "uav1")
PICTURE_CASES = [
    *((n, TRACK_KEY, forged(TRACK, "position_enu_m", x, 2),
       "picture malformed" if n != "1e200" else "track.position_enu_m outside the mission box")
      for n, x in NUMBERS.items()),
    ("age", TRACK_KEY, forged(TRACK, "age_s", -1.0), "track.age_s out of range"),
    ("quality", TRACK_KEY, forged(TRACK, "neighbours", {"ugv1": 7.0}), "picture malformed"),
    ("type", TRACK_KEY, forged(TRACK, "healthy", 1), "picture malformed"),
    ("vehicle", keys.track_key("uav", "uav2"), encode(TRACK),
     "track.team or vehicle_id disagrees with the key"),
    ("plan", keys.plan_key("ugv"), forged(PLAN, "setpoints", {"ugv1": [1e200, 0.0, 0.0]}),
     "plan.setpoints outside the mission box"),
]


@pytest.mark.parametrize(("what", "key", "data", "reason"), PICTURE_CASES,
                         ids=[c[0] for c in PICTURE_CASES])
def test_a_forged_picture_is_refused_and_an_honest_one_kept(what, key, data, reason):
    feed = PictureFeed(lambda: 3.0, ignore_team="ugv", box=BOX)
    feed.on_sample(key, data)
    assert feed.snapshot() == ({}, {}) and feed.plans == {}
    assert feed.refusals == {reason: 1}
    assert (feed.dropped, feed.refused) == ((1, 0) if reason == "picture malformed" else (0, 1))
    assert feed.problems() == [f"picture feed: refused 1 payload(s): {reason}"]
    feed.on_sample(TRACK_KEY, honest_track())
    tracks, seen = feed.snapshot()
    assert tracks == {"uav1": (TRACK, 3.0)} and seen == {"uav": 3.0}
    assert feed.refusals.total() == 1
