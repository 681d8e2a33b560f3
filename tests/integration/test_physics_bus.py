"""Two PhysicsBus instances (two sessions, as two simulator processes would) over loopback."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from groundstation.mission import load_mission
from groundstation.model.links import weight_matrix
from groundstation.protocol.clock import MissionClock
from groundstation.protocol.payload import encode
from groundstation.protocol.sim import Beacon, GnssSpoof, Jam
from groundstation.transport.zenoh_link import listen_locators, open_session
from sim_vehicles.bus import PhysicsBus
from sim_vehicles.gnss import GnssReceiver
from sim_vehicles.kinematics import KinematicLimits
from sim_vehicles.vehicle import SimVehicle

pytestmark = pytest.mark.integration
MISSION = load_mission(Path(__file__).resolve().parents[2] / "missions" / "paper_case_study.toml")


def team_vehicles(name: str) -> dict[str, SimVehicle]:
    t = MISSION.team(name)
    return {v: SimVehicle(v, name, p, KinematicLimits(2.0, 2.0), GnssReceiver(0.02),
                          ground=name == "ugv")
            for v, p in zip(t.vehicle_ids, t.positions_enu_m, strict=True)}


@pytest.fixture
def buses():
    s1 = open_session()
    s2 = open_session(connect=listen_locators(s1))
    clock = MissionClock(1.0)
    a = PhysicsBus(s1, team_vehicles("ugv"), MISSION.links, clock)
    b = PhysicsBus(s2, team_vehicles("uav"), MISSION.links, clock)
    yield a, b, s1
    a.close()
    b.close()
    s2.close()
    s1.close()


def exchange(a, b, t0: float, rounds: int) -> float:
    t = t0
    for _ in range(rounds):
        t += 0.2  # one beacon period
        a.publish(t)
        b.publish(t)
        time.sleep(0.03)
    return t


def exchange_until(a, b, t0: float, done, what: str, timeout_s: float = 30.0) -> float:
    """Beacon rounds as :func:`exchange` until ``done(t)``; returns that mission time."""
    t, deadline = t0, time.monotonic() + timeout_s
    while True:
        t = exchange(a, b, t, 1)
        if done(t):
            return t
        assert time.monotonic() < deadline, f"timed out waiting for {what}"


def wait_heard(bus, put, what: str, applied=lambda: True, timeout_s: float = 30.0) -> None:
    """``put()`` (a valid sample without lasting effect) again until ``bus`` has applied one
    (and ``applied()``): the sessions are linked and the bus's subscription is known on the
    sender's side."""
    deadline = time.monotonic() + timeout_s
    while True:
        put()
        time.sleep(0.02)
        if bus.poll(0.0) > 0 and applied():
            return
        assert time.monotonic() < deadline, f"timed out waiting for {what}"


def wait_for(predicate, timeout_s: float = 5.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.02)


def test_neighbours_across_processes_equal_the_weight_matrix(buses):
    a, b, _ = buses
    ids, x = MISSION.vehicle_ids, MISSION.positions_enu_m
    w = weight_matrix(x, MISSION.team_index, MISSION.links)
    heard = {v: {ids[j] for j in range(len(ids)) if w[i, j] > 0} for i, v in enumerate(ids)}

    def bus_of(v):
        return a if v in a.vehicles else b

    # once every beacon has crossed between the sessions (their links and declarations take
    # a moment), each radio hears exactly the vehicles the weight matrix links it to
    t = exchange_until(a, b, 0.0, lambda t: all(bus_of(v).neighbours(v, t).keys() == heard[v]
                                                for v in ids), "every radio to hear its links")
    for i, v in enumerate(ids):
        bus = bus_of(v)
        expected = {ids[j]: w[i, j] for j in range(len(ids)) if w[i, j] > 0}
        got = bus.neighbours(v, t)
        assert got.keys() == expected.keys(), v
        assert [got[k] for k in expected] == pytest.approx(list(expected.values()), rel=1e-9)
    assert a.dropped == 0 and b.dropped == 0
    # beacons stop: neighbours expire after the window
    assert a.neighbours("ugv1", t + 1.5) == {}


def test_jam_gnss_and_malformed_samples(buses):
    a, b, s1 = buses
    wait_heard(b, lambda: s1.put("sim/jam/probe", encode(Jam())), "the jam route")
    wait_heard(b, lambda: s1.put("sim/gnss/uav3", encode(GnssSpoof(  # expired at once
        "uav3", "probe", -100.0, (0.0, 0.0, 3.0), 0.0))), "the gnss route",
        lambda: b.counterfeit_for("uav3", -1.0))
    a.poll(0.0)  # its own session's probes
    s1.put("sim/jam/j", encode(Jam(links=(("ugv1", "uav1"),), nodes=("uav2",), until_t_s=5.0)))
    s1.put("sim/gnss/uav3", encode(GnssSpoof("uav3", "sp", -100.0, (9.0, 9.0, 3.0), 3.0)))
    s1.put("sim/gnss/uav3", b"{not json")
    s1.put("sim/jam/j", b"\x00\x01")
    s1.put("sim/gnss/uav1", encode(GnssSpoof("uav3", "sp", -100.0, (9.0, 9.0, 3.0))))
    s1.put("sim/beacon/uav4", encode(Beacon("uav4", "uav", 0.0, (0.0, 0.0, 3.0))))  # not uav4
    wait_for(lambda: b.poll(0.0) >= 0 and a.poll(0.0) >= 0 and b.dropped == 4 and a.dropped)
    assert b.dropped_by_kind == {"gnss": 2, "jam": 1, "beacon": 1}
    assert a.dropped == 1 and a.dropped_by_kind == {"jam": 1}  # gnss for others: not read
    t = exchange(a, b, 0.0, 6)
    ids, x = MISSION.vehicle_ids, MISSION.positions_enu_m
    w = weight_matrix(x, MISSION.team_index, MISSION.links)
    silenced = 0
    for i, v in enumerate(ids):
        bus = a if v in a.vehicles else b
        heard = {ids[j] for j in range(len(ids)) if w[i, j] > 0}
        expected = set() if v == "uav2" else heard - {"uav2"}
        expected -= {"uav1"} if v == "ugv1" else {"ugv1"} if v == "uav1" else set()
        assert set(bus.neighbours(v, t)) == expected, v
        silenced += len(heard) - len(expected)
    assert silenced > 2 and w[ids.index("ugv1"), ids.index("uav1")] > 0
    [signal] = b.counterfeit_for("uav3", 2.0)
    assert signal.position_enu_m == (9.0, 9.0, 3.0) and signal.source == "sp"
    assert b.counterfeit_for("uav3", 3.0) == []
    t = exchange(a, b, 5.0, 6)  # the jamming expired at t = 5
    assert "uav1" in a.neighbours("ugv1", t)
    assert "uav1" in b.neighbours("uav2", t) and "uav2" in a.neighbours("ugv1", t)
