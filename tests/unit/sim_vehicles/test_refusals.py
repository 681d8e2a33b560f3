"""The simulators' Zenoh readers refuse what a peer forges (the physics bus's beacons, GNSS
signals and jamming; the UGV sim's setpoints and commands), count it by reason and keep
working: the next honest sample is applied. Real payload codec, in-memory session."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from forged import NUMBERS, FakeSession, forged

from groundstation.mission import load_mission
from groundstation.model.links import weight, weight_matrix
from groundstation.protocol import keys
from groundstation.protocol.clock import MissionClock
from groundstation.protocol.payload import encode
from groundstation.protocol.sim import Beacon, GnssSpoof, Jam
from groundstation.protocol.swarm import Command, Setpoint
from groundstation.protocol.vocab import Mode
from sim_vehicles import ugv
from sim_vehicles.bus import PhysicsBus
from sim_vehicles.process import build_vehicles

MISSION = load_mission(Path(__file__).resolve().parents[3] / "missions" / "paper_case_study.toml")
IDS = list(MISSION.vehicle_ids)
START = MISSION.positions_enu_m
W = weight_matrix(START, MISSION.team_index, MISSION.links)
TX = "uav1"  # a remote radio; RX, a hosted UGV that hears it at the start
RX = next(v for v in MISSION.team("ugv").vehicle_ids if W[IDS.index(v), IDS.index(TX)] > 0)
HONEST = Beacon(TX, "uav", 1.0, tuple(float(c) for c in START[IDS.index(TX)]))
BOX_REASON = "beacon.position_enu_m outside the mission box"


@pytest.fixture
def bus():
    session = FakeSession()
    b = PhysicsBus(session, build_vehicles(MISSION, "ugv", ground=True), MISSION.links,
                   MissionClock(1.0), box=MISSION.box())
    yield b, session
    b.close()


def refused_then_honest(b, session, key: str, data: bytes, reason: str) -> None:
    """``data`` on ``key`` is refused for ``reason`` (counted, nothing heard); the honest beacon
    after it is heard with the model's quality at the true positions."""
    assert session.deliver(key, data) == 1
    assert b.poll(1.0) == 0
    assert b.refusals == {reason: 1} and b.dropped == 1
    assert all(TX not in b.neighbours(v, 1.0) for v in b.vehicles)
    session.deliver(keys.beacon_key(TX), encode(HONEST))
    assert b.poll(1.1) == 1
    assert b.neighbours(RX, 1.1)[TX] == pytest.approx(W[IDS.index(RX), IDS.index(TX)], rel=1e-9)
    assert b.refusals.total() == 1


@pytest.mark.parametrize("number", NUMBERS)
def test_a_beacon_at_a_non_finite_or_absurd_position_is_refused(bus, number):
    reason = BOX_REASON if number == "1e200" else "beacon malformed"
    refused_then_honest(*bus, keys.beacon_key(TX), forged(HONEST, "position_enu_m",
                                                          NUMBERS[number], 0), reason)


@pytest.mark.parametrize(("key", "field", "value", "reason"), [
    (keys.beacon_key(TX), "team", 5, "beacon malformed"),  # a wrong type
    (keys.beacon_key(TX), "vehicle_id", "ugv3", "beacon.vehicle_id disagrees with the key"),
    (keys.beacon_key(TX), "team", "ugv", "beacon.team is not the vehicle's"),
    # someone else speaking for a vehicle this process hosts, on its own key
    (keys.beacon_key("ugv3"), "vehicle_id", "ugv3", "beacon.team is not the vehicle's"),
])
def test_a_beacon_that_speaks_for_another_vehicle_is_refused(bus, key, field, value, reason):
    refused_then_honest(*bus, key, forged(HONEST, field, value), reason)


def test_a_beacon_of_a_hosted_vehicle_from_elsewhere_is_refused(bus):
    b, session = bus
    ugv3 = Beacon("ugv3", "ugv", 1.0, tuple(float(c) for c in START[IDS.index("ugv3")]))
    refused_then_honest(b, session, keys.beacon_key("ugv3"), encode(ugv3),
                        "beacon.vehicle_id hosted here")


SPOOF = GnssSpoof("ugv1", "spoofer", -100.0, (5.0, 5.0, 0.0), None, 1.0)


@pytest.mark.parametrize(("key", "data", "reason"), [
    (keys.gnss_key("ugv1"), forged(SPOOF, "power_dbm", 90.0), "gnss.power_dbm outside [-200, 30]"),
    (keys.gnss_key("ugv1"), forged(SPOOF, "position_enu_m", 1e200, 1),
     "gnss.position_enu_m outside the mission box"),
    (keys.gnss_key("ugv1"), forged(SPOOF, "power_dbm", float("inf")), "gnss malformed"),
    (keys.gnss_key("ugv1"), forged(SPOOF, "vehicle_id", "ugv2"),
     "gnss.vehicle_id disagrees with the key"),
])
def test_a_forged_gnss_signal_is_refused_and_an_honest_one_still_lands(bus, key, data, reason):
    b, session = bus
    session.deliver(key, data)
    assert b.poll(1.0) == 0 and b.refusals == {reason: 1}
    assert b.counterfeit_for("ugv1", 1.0) == [] and b.counterfeit_for("ugv2", 1.0) == []
    session.deliver(keys.gnss_key("ugv1"), encode(SPOOF))
    assert b.poll(1.1) == 1
    [signal] = b.counterfeit_for("ugv1", 1.1)
    assert (signal.source, signal.power_dbm, signal.position_enu_m) == ("spoofer", -100.0,
                                                                      (5.0, 5.0, 0.0))


def test_a_jamming_order_with_an_absurd_time_is_refused(bus):
    b, session = bus
    order = Jam(links=((RX, TX),), until_t_s=10.0, t_s=1.0)
    session.deliver(keys.jam_key("j"), forged(order, "until_t_s", 1e200))
    session.deliver(keys.jam_key("j"), forged(order, "t_s", float("nan")))
    assert b.poll(1.0) == 0
    assert b.refusals == {"jam.until_t_s out of range": 1, "jam malformed": 1}
    assert not b.jam.link_jammed(RX, TX, 1.0)
    session.deliver(keys.jam_key("j"), encode(order))
    assert b.poll(1.0) == 1 and b.jam.link_jammed(RX, TX, 5.0)


@pytest.fixture
def sim():
    s = ugv.UgvSim(ugv.UgvConfig(mission=MISSION, team="ugv"))
    s.session = FakeSession()
    s.open_c2()
    yield s
    s.close_c2()


SETPOINT = Setpoint((3.0, 4.0, 0.0), 1.0)


@pytest.mark.parametrize(("data", "reason"), [
    *((forged(SETPOINT, "position_enu_m", x, 0), "setpoint malformed")
      for n, x in NUMBERS.items() if n != "1e200"),
    (forged(SETPOINT, "position_enu_m", 1e200, 1), "setpoint.position_enu_m outside the mission box"),
    (forged(SETPOINT, "position_enu_m", 50_000.0, 0),
     "setpoint.position_enu_m outside the mission box"),
    (forged(SETPOINT, "position_enu_m", "there"), "setpoint malformed"),
    (forged(SETPOINT, "t_s", 1e200), "setpoint.t_s out of range"),
])
def test_a_forged_setpoint_is_refused_and_the_robot_keeps_its_own(sim, data, reason):
    robot = sim.vehicles["ugv2"]
    start = robot.setpoint_enu_m.copy()
    sim.session.deliver(keys.setpoint_key("ugv", "ugv2"), data)
    sim.handle_c2(1.0)
    assert sim.refusals == {reason: 1} and sim.dropped == {"setpoint": 1}
    np.testing.assert_array_equal(robot.setpoint_enu_m, start)
    assert robot.last_setpoint_t_s is None and not robot.setpoint_fresh(1.0)
    sim.session.deliver(keys.setpoint_key("ugv", "ugv2"), encode(SETPOINT))
    sim.handle_c2(1.2)
    np.testing.assert_array_equal(robot.setpoint_enu_m, [3.0, 4.0, 0.0])
    assert robot.setpoint_fresh(1.2) and sim.refusals.total() == 1
    assert f"refused 1: {reason}" in sim.summary_facts()


def test_a_forged_command_is_refused_and_an_honest_one_obeyed(sim):
    robot = sim.vehicles["ugv1"]
    key = keys.cmd_key("ugv", "ugv1")
    sim.session.deliver(key, forged(Command("arm", 1.0), "t_s", -1e200))
    sim.session.deliver(key, forged(Command("arm", 1.0), "command", "explode"))
    sim.handle_c2(1.0)
    assert sim.refusals == {"cmd.t_s out of range": 1, "cmd malformed": 1} and not robot.armed
    sim.session.deliver(key, encode(Command("arm", 1.0)))
    sim.handle_c2(1.0)
    assert robot.armed and robot.mode != Mode.OFFBOARD and sim.refusals.total() == 2


def test_a_lie_that_jumps_between_honest_beacons_is_refused_and_the_honest_stream_heard(bus):
    """A forger interleaves beacons on uav1's key that put it 2.5 m behind a UGV that hears it,
    more than a vehicle moves in 0.2 s (max speed x 0.2 s + 1 m) from where it truly is: each
    is refused as moving faster than a vehicle can (believed, it would change what the UGV
    hears), and the honest beacons around them keep uav1 heard at its true quality."""
    b, session = bus
    q = W[IDS.index(RX), IDS.index(TX)]
    u, r = np.array(HONEST.position_enu_m), START[IDS.index(RX)]
    lie = tuple(float(c) for c in r + 2.5 * (r - u) / np.linalg.norm(r - u))
    assert np.linalg.norm(np.subtract(lie, u)) > b.box.max_speed_m_s * 0.2 + 1.0
    assert 0 < float(weight(2.5, MISSION.links.cross_team)) != pytest.approx(q, abs=0.01)
    for i in range(4):
        t = 1.0 + 0.4 * i
        session.deliver(keys.beacon_key(TX), encode(replace(HONEST, t_s=t)))
        assert b.poll(t) == 1 and b.neighbours(RX, t)[TX] == pytest.approx(q, rel=1e-9)
        session.deliver(keys.beacon_key(TX), encode(replace(HONEST, t_s=t + 0.2,
                                                            position_enu_m=lie)))
        assert b.poll(t + 0.2) == 0 and b.neighbours(RX, t + 0.2)[TX] == pytest.approx(q, rel=1e-9)
    assert b.refusals == {"beacon.position_enu_m moved faster than a vehicle can": 4}
