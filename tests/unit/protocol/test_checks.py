"""protocol.checks: a payload is believed only when its body agrees with its key and its values
are what a vehicle of the mission can have; refusals are counted by reason and logged sparingly."""

from __future__ import annotations

import logging
from pathlib import Path

import pytest
from forged import NUMBERS, forged
from payload_examples import EXAMPLES, PLAN, SPOOF, STATE, TRACK

from groundstation.mission import load_mission
from groundstation.protocol import keys
from groundstation.protocol.checks import WORLD, Box, Refusals, check
from groundstation.protocol.drill import DrillClock
from groundstation.protocol.payload import PayloadError, decode
from groundstation.protocol.picture import Alert, PictureTrack, PlanRecord
from groundstation.protocol.sim import AdversaryReport, Beacon, GnssSpoof, Jam, Truth
from groundstation.protocol.swarm import Command, EstimatorReport, Setpoint, VehicleState

MISSION = load_mission(Path(__file__).resolve().parents[3] / "missions" / "paper_case_study.toml")
BOX = MISSION.box()


def key_of(msg) -> str:
    """The key an honest sender puts ``msg`` on."""
    if isinstance(msg, VehicleState):
        return keys.state_key(msg.team, msg.vehicle_id)
    if isinstance(msg, EstimatorReport):
        return keys.estimator_key(msg.team, msg.vehicle_id)
    if isinstance(msg, Setpoint):
        return keys.setpoint_key("ugv", "ugv1")
    if isinstance(msg, Command):
        return keys.cmd_key("ugv", "ugv1")
    if isinstance(msg, Truth):
        return keys.truth_key(msg.vehicle_id)
    if isinstance(msg, Beacon):
        return keys.beacon_key(msg.vehicle_id)
    if isinstance(msg, GnssSpoof):
        return keys.gnss_key(msg.vehicle_id)
    if isinstance(msg, Jam):
        return keys.jam_key("jammer")
    if isinstance(msg, AdversaryReport):
        return keys.adversary_key(msg.source)
    if isinstance(msg, PictureTrack):
        return keys.track_key(msg.team, msg.vehicle_id)
    if isinstance(msg, PlanRecord):
        return keys.plan_key(msg.team)
    assert isinstance(msg, Alert)
    return keys.alert_key(msg.team)


HONEST = [m for m in EXAMPLES if not isinstance(m, DrillClock)]


def verdict(msg, key: str, data: bytes, box: Box = BOX) -> str | None:
    """What a receiver makes of ``data`` on ``key``: 'malformed', a check's reason, or None."""
    try:
        decoded = decode(type(msg), data)
    except PayloadError:
        return "malformed"
    return check(key, decoded, box)


@pytest.mark.parametrize("msg", HONEST, ids=lambda m: type(m).__name__)
def test_every_honest_payload_is_believed(msg):
    assert check(key_of(msg), msg, BOX) is None
    assert check(key_of(msg), msg) is None  # WORLD holds the examples too


POSITIONS = [(STATE, "position_enu_m", "state.position_enu_m"),
             (Setpoint((2.0, 3.0, 0.0), 4.0), "position_enu_m", "setpoint.position_enu_m"),
             (Truth("uav3", "uav", 2.0, (4.0, 0.0, 2.6), (0.0, 0.5, 0.0)), "position_enu_m",
              "truth.position_enu_m"),
             (Beacon("ugv6", "ugv", 2.2, (11.0, 4.2, 0.0)), "position_enu_m",
              "beacon.position_enu_m"),
             (SPOOF, "position_enu_m", "gnss.position_enu_m"),
             (TRACK, "position_enu_m", "track.position_enu_m")]


@pytest.mark.parametrize(("msg", "field", "reason"), POSITIONS, ids=lambda x: getattr(x, "KIND", ""))
@pytest.mark.parametrize("number", NUMBERS)
def test_a_position_that_is_not_finite_or_far_beyond_the_field_is_refused(msg, field, reason,
                                                                           number):
    got = verdict(msg, key_of(msg), forged(msg, field, NUMBERS[number], index=0))
    # NaN and infinities never decode; 1e200 decodes and is refused, naming the field
    assert got == ("malformed" if number != "1e200" else f"{reason} outside the mission box")


def test_the_box_is_the_field_grown_by_the_margin():
    box = Box.around([(0.0, 0.0, 0.0), (10.0, -5.0, 2.0)], reach_m=3.0, max_speed_m_s=4.0,
                     margin_m=100.0)
    assert box == Box((-103.0, -108.0, -103.0), (113.0, 103.0, 105.0), 4.0)
    assert box.holds((113.0, -108.0, 0.0)) and not box.holds((113.1, 0.0, 0.0))
    assert not box.holds((float("nan"), 0.0, 0.0)) and not box.holds((1.0, 2.0))
    x = MISSION.positions_enu_m
    assert all(BOX.holds(p) for p in x)
    far = (float(x[:, 0].max()) + 9_000.0, 0.0, 0.0)  # generous: 9 km beyond the field is held
    assert BOX.holds(far) and not BOX.holds((far[0] + 2_000.0, 0.0, 0.0))
    assert BOX.max_speed_m_s == 10 * max(t.max_speed_m_s for t in MISSION.teams)


@pytest.mark.parametrize(("msg", "field", "value", "index", "reason"), [
    (STATE, "velocity_enu_m_s", 1e6, 0, "state.velocity_enu_m_s too fast"),
    (Truth("uav3", "uav", 2.0, (4.0, 0.0, 2.6), (0.0, 0.5, 0.0)), "velocity_enu_m_s", -500.0, 1,
     "truth.velocity_enu_m_s too fast"),
    (STATE, "lat_deg", 91.0, None, "state.lat_deg outside [-90, 90]"),
    (STATE, "hdop", -1.0, None, "state.hdop out of range"),
    (STATE, "fix_type", 42, None, "state.fix_type not a GPS_FIX_TYPE"),
    (STATE, "t_s", 1e200, None, "state.t_s out of range"),
    (SPOOF, "power_dbm", 90.0, None, "gnss.power_dbm outside [-200, 30]"),
    (SPOOF, "until_t_s", -1e300, None, "gnss.until_t_s out of range"),
    (Jam(until_t_s=1.0), "until_t_s", 1e200, None, "jam.until_t_s out of range"),
    (TRACK, "age_s", -5.0, None, "track.age_s out of range"),
    (PLAN, "k", -1, None, "plan.k negative"),
    (PLAN, "setpoints", {"ugv1": [0.0, 1e200, 0.0]}, None, "plan.setpoints outside the mission box"),
    (Command("arm", 1.0), "t_s", -1e12, None, "cmd.t_s out of range"),
])
def test_an_implausible_finite_value_is_refused_naming_its_field(msg, field, value, index, reason):
    assert verdict(msg, key_of(msg), forged(msg, field, value, index)) == reason


@pytest.mark.parametrize(("msg", "field", "value"), [
    (STATE, "neighbours", {"ugv2": 1.5}), (STATE, "neighbours", {"ugv2": -0.1}),
    (TRACK, "neighbours", {"ugv1": 2.0}), (STATE, "position_enu_m", "north"),
    (STATE, "vehicle_id", 7), (SPOOF, "power_dbm", "loud"), (Setpoint((1.0, 1.0, 0.0), 0.0),
                                                             "position_enu_m", [1.0, 2.0])])
def test_a_quality_out_of_range_or_a_wrong_type_never_decodes(msg, field, value):
    assert verdict(msg, key_of(msg), forged(msg, field, value)) == "malformed"


@pytest.mark.parametrize(("key", "msg", "reason"), [
    (keys.beacon_key("uav1"), Beacon("ugv3", "ugv", 1.0, (0.0, 0.0, 0.0)),
     "beacon.vehicle_id disagrees with the key"),
    (keys.beacon_key("uav1"), Beacon("uav1", "ugv", 1.0, (0.0, 0.0, 0.0)),
     "beacon.team is not the vehicle's"),
    (keys.truth_key("ugv2"), Truth("ugv5", "ugv", 1.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
     "truth.vehicle_id disagrees with the key"),
    (keys.gnss_key("uav1"), SPOOF, "gnss.vehicle_id disagrees with the key"),
    (keys.state_key("ugv", "ugv2"), STATE, "state.vehicle_id or team disagrees with the key"),
    (keys.state_key("ugv", "ugv1"), VehicleState(**{**STATE.__dict__, "team": "uav"}),
     "state.vehicle_id or team disagrees with the key"),
    (keys.state_key("uav", "ugv1"), VehicleState(**{**STATE.__dict__, "team": "uav"}),
     "state.team is not the vehicle's"),
    (keys.track_key("uav", "ugv3"), PictureTrack("uav", "ugv3", 1.0, (0.0, 0.0, 0.0), {}, "hold",
                                                 True, True, 0.0),
     "track.team or vehicle_id disagrees with the key"),
    (keys.plan_key("uav"), PLAN, "plan.team or vehicle_id disagrees with the key"),
    (keys.adversary_key("jammer"), EXAMPLES[8], "adversary.source disagrees with the key"),
    (keys.cmd_key("ugv", "ugv1"), Setpoint((0.0, 0.0, 0.0), 0.0),
     "setpoint on a key that is no setpoint key"),
    (keys.setpoint_key("ugv", "ugv1"), Command("arm", 0.0), "cmd on a key that is no cmd key"),
    (keys.sim_key(keys.BEACON, "x"), Jam(), "jam key names no jammer"),
    (keys.estimator_key("ugv", "ugv1"), EstimatorReport("ugv3", "ugv", 1.0, True, 4.2, 0.3, 0.4),
     "estimator.vehicle_id or team disagrees with the key"),
    (keys.estimator_key("uav", "ugv3"), EstimatorReport("ugv3", "uav", 1.0, True, 4.2, 0.3, 0.4),
     "estimator.team is not the vehicle's"),
])
def test_a_body_that_speaks_for_another_key_is_refused(key, msg, reason):
    assert check(key, msg, BOX) == reason


def test_a_lie_that_moves_is_believed_inside_the_box_and_refused_once_it_leaves():
    """A forged beacon drifting outward 1 km per beacon: physics cannot tell it from a radio
    in the field until it leaves the box; from then on every one is refused."""
    key, x0 = keys.beacon_key("uav1"), BOX.high_m[0] - 3_500.0
    said = [check(key, Beacon("uav1", "uav", float(i), (x0 + 1_000.0 * i, 0.0, 3.0)), BOX)
            for i in range(6)]
    assert said == [None] * 4 + ["beacon.position_enu_m outside the mission box"] * 2


@pytest.mark.parametrize("ratios", [(-1.0, 0.3, 0.4), (4.2, 2e6, 0.4), (4.2, 0.3, 1e200)])
def test_an_estimator_report_no_estimator_sends_is_refused(ratios):
    key = keys.estimator_key("ugv", "ugv3")
    assert check(key, EstimatorReport("ugv3", "ugv", 1.0, False, *ratios), BOX) == (
        "estimator ratio or accuracy outside [0, 1e6]")
    assert verdict(EstimatorReport("ugv3", "ugv", 1.0, False, 0.1, 0.1, 0.1), key,
                   b'{"v": 1, "kind": "estimator", "vehicle_id": "ugv3", "team": "ugv", "t_s": 1.0, '
                   b'"gps_glitch": 1, "pos_horiz_ratio": NaN, "pos_vert_ratio": 0.1, '
                   b'"pos_horiz_accuracy_m": 0.1}') == "malformed"


def test_an_unknown_payload_is_refused():
    assert check("drill/clock", DrillClock(1.0, 1.0)) == "unexpected payload DrillClock"
    assert WORLD.holds((0.0, 0.0, 0.0)) and not WORLD.holds((2e5, 0.0, 0.0))


def test_refusals_count_by_reason_and_log_each_kind_once_then_summaries(caplog):
    r = Refusals("probe")
    with caplog.at_level(logging.WARNING, logger="groundstation.protocol.checks"):
        for _ in range(120):
            r.refuse("sim/beacon/uav1", "beacon.position_enu_m outside the mission box", "x 1e200")
        r.refuse("sim/beacon/uav2", "beacon.position_enu_m outside the mission box")
        r.refuse("sim/beacon/uav1", "beacon malformed", "NaN")
    assert r == {"beacon.position_enu_m outside the mission box": 121, "beacon malformed": 1}
    assert r.total() == 122
    lines = [rec.getMessage() for rec in caplog.records]
    assert all(rec.levelno == logging.WARNING for rec in caplog.records)
    assert lines == [
        "probe: refused a payload on sim/beacon/uav1: beacon.position_enu_m outside the mission "
        "box (x 1e200)",
        "probe: refused 10 payloads so far: beacon.position_enu_m outside the mission box "
        "(latest on sim/beacon/uav1)",
        "probe: refused 100 payloads so far: beacon.position_enu_m outside the mission box "
        "(latest on sim/beacon/uav1)",
        "probe: refused a payload on sim/beacon/uav2: beacon.position_enu_m outside the mission "
        "box",
        "probe: refused a payload on sim/beacon/uav1: beacon malformed (NaN)"]
    assert r.lines() == ["probe: refused 121 payload(s): beacon.position_enu_m outside the "
                         "mission box", "probe: refused 1 payload(s): beacon malformed"]
    assert type(r.copy()) is not Refusals and r.copy() == r


def test_screened_decodes_and_checks_in_one_call():
    from groundstation.protocol.checks import screened
    from groundstation.protocol.payload import encode

    beacon = Beacon("uav1", "uav", 1.0, (0.0, 0.0, 3.0))
    key = keys.beacon_key("uav1")
    assert screened(Beacon, key, encode(beacon), BOX) == (beacon, None, "")
    msg, why, detail = screened(Beacon, key, forged(beacon, "position_enu_m", float("nan"), 0))
    assert (msg, why) == (None, "beacon malformed") and "finite" in detail
    assert screened(Beacon, keys.beacon_key("uav2"), encode(beacon)) == (
        None, "beacon.vehicle_id disagrees with the key", "beacon.vehicle_id disagrees with the key")
    kinds = (PictureTrack, PlanRecord, Alert)
    assert screened(kinds, keys.track_key("uav", "uav1"), encode(TRACK), BOX) == (TRACK, None, "")
    assert screened(kinds, keys.plan_key("ugv"), b"[]")[1] == "track/plan/alert malformed"


def test_motion_refuses_a_claim_that_jumps_and_follows_the_honest_stream():
    from groundstation.protocol.checks import Motion

    m = Motion(2.0)  # 2 m/s, 1 m of slack
    assert not m.moved("k", 0.0, 0.0, (0.0, 0.0, 0.0))
    assert not m.moved("k", 1.0, 1.0, (2.9, 0.0, 0.0))  # 2.9 m in 1 s: within 2 x 1 + 1
    assert m.moved("k", 1.2, 1.2, (30.0, 0.0, 0.0))  # a lie 27 m away, 0.2 s later
    assert not m.moved("k", 1.4, 1.4, (3.0, 0.0, 0.0))  # the honest stream goes on believed
    assert m.moved("k", 100.0, 1.6, (30.0, 0.0, 0.0))  # stamped 98 s ahead: no extra room
    assert not m.moved("j", 5.0, 9.0, (0.0, 0.0, 0.0))
    assert not m.moved("j", 5.8, 9.0, (2.5, 0.0, 0.0))  # 4 beacons late, in one batch: 0.8 s
    assert m.moved("j", 6.0, 9.1, (20.0, 0.0, 0.0))
    assert not m.moved("j", 6.2, 11.2, (20.0, 0.0, 0.0))  # 2.2 s later: a restarted sender
    m.rebase(-1000.0)  # the receiver adopted an earlier mission clock: nothing forgotten
    assert m.moved("j", 6.4, -988.6, (40.0, 0.0, 0.0))
