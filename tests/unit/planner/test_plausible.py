"""Own telemetry a planner believes: a fix in the mission's box, a reachable speed, qualities in
[0, 1] of known vehicles; anything else is refused where it arrives and named, never raised."""

import math

import pytest

from groundstation.planner.alerts import CLEAR_S
from groundstation.planner.plausible import MARGIN_M, SPEED_FACTOR, Bounds, screen
from groundstation.planner.untrusted import Untrusted
from groundstation.protocol.payload import encode
from groundstation.protocol.picture import PictureTrack
from groundstation.transport.team_link import Track
from tests.unit.planner.test_planner_process import (  # noqa: F401 (fixtures)
    MISSION,
    START,
    planner,
    sessions,
)

BOUNDS = Bounds.of(MISSION, "uav")
# the two-by-two mission: starts within x 0..3, y 0..3, z 0..3; 4 updates of at most 1 m
REACH_M = 4 * 1.0 + MARGIN_M


def track(position=(0.0, 0.0, 3.0), velocity=(0.0, 0.0, 0.0), neighbours=None) -> Track:
    return Track("uav1", position, velocity, {"uav2": 0.8} if neighbours is None else neighbours,
                 "offboard", True, 100.0)


def test_the_box_is_the_field_grown_by_every_step_and_the_margin():
    assert BOUNDS.low_m == pytest.approx((0.0 - REACH_M, 0.0 - REACH_M, 0.0 - REACH_M))
    assert BOUNDS.high_m == pytest.approx((3.0 + REACH_M, 3.0 + REACH_M, 3.0 + REACH_M))
    assert BOUNDS.max_speed_m_s == pytest.approx(SPEED_FACTOR * 2.0)  # the default max speed


def test_an_honest_track_passes_unchanged():
    t = track()
    assert screen(t, BOUNDS) == (t, None)


@pytest.mark.parametrize("position, needle", [
    ((math.nan, 0.0, 3.0), "not finite"),
    ((0.0, math.inf, 3.0), "not finite"),
    ((0.0, 0.0, -math.inf), "not finite"),
    ((1e200, 0.0, 3.0), "outside the mission's box"),
    ((0.0, 3.0 + REACH_M + 1.0, 3.0), "outside the mission's box"),
    (("0", 0.0, 3.0), "not finite"),  # a string is no coordinate
    ((0.0, 3.0), "not finite"),
])
def test_an_unbelievable_fix_is_refused_and_named(position, needle):
    kept, why = screen(track(position=position), BOUNDS)
    assert kept is None and needle in why


@pytest.mark.parametrize("velocity, needle", [
    ((math.nan, 0.0, 0.0), "not finite"),
    ((11.0, 0.0, 0.0), "exceeds 10 m/s"),
])
def test_an_unbelievable_speed_is_refused(velocity, needle):
    kept, why = screen(track(velocity=velocity), BOUNDS)
    assert kept is None and needle in why


def test_bad_neighbour_entries_are_dropped_and_the_rest_kept():
    table = {"uav2": 0.8, "ugv1": 1.5, "ugv2": math.nan, "zzz9": 0.5, "uav1": 0.9, "ugv3": -0.1}
    kept, why = screen(track(neighbours=table), BOUNDS)
    assert kept is not None and kept.neighbours == {"uav2": 0.8}
    for bad in ("ugv1", "ugv2", "zzz9", "uav1", "ugv3"):  # ugv3 is no vehicle of this mission
        assert bad in why


def test_what_is_kept_can_always_be_published():
    """A cleaned track goes on the wire: the picture's payload engine accepts it (a raw
    quality of 1.5 or a NaN fix would make encode raise in the planner's streamer)."""
    tracks = {"uav1": track(neighbours={"uav2": 0.8, "ugv1": 1.5}),
              "uav2": track(position=(math.nan, 0.0, 3.0))}
    kept, refused = Untrusted(BOUNDS).screen(tracks, 0.0)  # never believable: dropped
    assert set(kept) == {"uav1"} and len(refused) == 2
    assert refused[0].startswith("uav1: implausible telemetry cleaned: ")
    assert refused[1].startswith("uav2: implausible telemetry ignored: ")
    tr = kept["uav1"]
    encode(PictureTrack("uav", "uav1", 1.0, tr.position_enu_m, dict(tr.neighbours), tr.mode,
                        tr.armed, True, 0.0))
    with pytest.raises(Exception):  # noqa: B017 - what the screen keeps from the streamer
        encode(PictureTrack("uav", "uav1", 1.0, tr.position_enu_m, {"ugv1": 1.5}, tr.mode,
                            tr.armed, True, 0.0))


def test_a_planner_counts_a_vehicle_with_a_nan_fix_as_not_heard_and_says_so(planner, caplog):  # noqa: F811
    proc, link, wall, _ = planner()
    link.hear("uav1", START["uav1"], 100.0)
    link.hear("uav2", (math.nan, 0.6, 3.0), 100.0)
    obs, lost, _, tracks = proc.observe()
    assert lost == ["uav2"] and "uav2" not in tracks and "uav2" not in obs
    assert obs["uav1"].alive and proc.implausible == 1
    assert any("uav2: implausible telemetry ignored: position" in m for m in caplog.messages)
    proc._stream_once(0.0, tracks, lost)  # its picture goes out; nothing raises
    link.hear("uav2", START["uav2"], 100.5)  # a believable fix again: heard again
    _, lost, _, _ = proc.observe()
    assert lost == [] and proc.implausible == 1


def test_a_vehicle_whose_fix_becomes_no_position_stands_in_frozen_and_is_named(planner):  # noqa: F811
    """A fix 1 km away (a counterfeit far off): the vehicle is not dropped (it still holds
    where it was, its radio still hears): it stays at its last believable fix with the
    table it reports now, gets no setpoints, and a spoofing alert names it once; believed
    again, the alert is cleared CLEAR_S later."""
    proc, link, wall, said = planner()
    link.hear("uav1", START["uav1"], 100.0)
    link.hear("uav2", START["uav2"], 100.0)
    proc.observe()
    link.hear("uav2", (1000.0, 1000.0, 3.0), 100.5)  # outside the two-by-two's box
    obs, lost, _, tracks = proc.observe()
    assert lost == [] and obs["uav2"].position_enu_m == pytest.approx(START["uav2"])
    assert obs["uav2"].neighbours == link.heard["uav2"].neighbours  # what it hears now
    proc.detect(2, obs)
    proc.detect(2, obs)  # raised once
    alerts = [ln for ln in said if "ALERT raised spoofing uav2" in ln]
    assert len(alerts) == 1, said
    assert "uav2" in proc.spoofed and proc.spoofed["uav2"] == pytest.approx(START["uav2"])
    link.setpoints.clear()
    proc._stream_once(1.0, tracks, lost)
    assert "uav2" not in {v for v, _ in link.setpoints}  # frozen: no setpoints
    # believed again: cleared once it has been for CLEAR_S
    link.hear("uav2", START["uav2"], 101.0)
    proc.observe()
    proc.detect(3, proc.observe()[0])
    assert not [ln for ln in said if "ALERT cleared spoofing uav2" in ln]
    proc.clock._wall.now += CLEAR_S + 0.1  # the mission clock runs on the fixture's unix Wall
    proc.observe()
    proc.detect(4, proc.observe()[0])
    assert len([ln for ln in said if "ALERT cleared spoofing uav2" in ln]) == 1, said

