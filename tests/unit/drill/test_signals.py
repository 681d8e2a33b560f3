"""The drill's signal log: what any adversary put on the bus, reported or not, as the
simulators apply it (a counterfeit stronger than the sky captures; a lease ends it)."""

from __future__ import annotations

from groundstation.drill.signals import SKY_POWER_DBM, SignalLog
from groundstation.mission import load_mission
from groundstation.model.attacks import AttackKind
from groundstation.protocol.payload import encode
from groundstation.protocol.sim import GnssSpoof, Jam

MISSION = load_mission("missions/paper_case_study.toml")
IDS = MISSION.vehicle_ids


def log() -> SignalLog:
    return SignalLog(IDS, MISSION.box())


def test_a_counterfeit_stronger_than_the_sky_is_a_spoof_while_it_lasts():
    s = log()
    s.on_gnss("sim/gnss/ugv3", encode(GnssSpoof("ugv3", "red", -100.0, (1.0, 2.0, 0.0), 20.0, 5.0)))
    s.on_gnss("sim/gnss/uav2", encode(GnssSpoof("uav2", "red", SKY_POWER_DBM - 1, (0, 0, 3.0), None, 5.0)))
    gps = (AttackKind.GPS, IDS.index("ugv3"))
    assert s.in_force(4.9) == [] and s.in_force(5.0) == [gps] and s.in_force(19.9) == [gps]
    assert s.in_force(20.0) == []  # its lease ended; a weaker one never captured uav2
    # a later order of the same source with a past lease removes it
    s.on_gnss("sim/gnss/ugv3", encode(GnssSpoof("ugv3", "red", -100.0, (1.0, 2.0, 0.0), 6.0, 7.0)))
    assert s.in_force(8.0) == []


def test_jam_orders_are_cut_links_and_flooded_robots():
    s = log()
    s.on_jam("sim/jam/x", encode(Jam((("ugv4", "uav1"),), ("ugv2",), None, 3.0)))
    link = tuple(sorted((IDS.index("uav1"), IDS.index("ugv4"))))
    assert set(s.in_force(3.5)) == {(AttackKind.JAM, link), (AttackKind.DOS, IDS.index("ugv2"))}


def test_what_a_receiver_would_refuse_attacks_nobody_and_is_counted():
    s = log()
    s.on_gnss("sim/gnss/ugv5", encode(GnssSpoof("ugv5", "red", -100.0, (1e200, 0.0, 0.0), None, 1.0)))
    s.on_gnss("sim/gnss/uav4", encode(GnssSpoof("ugv1", "red", -100.0, (1.0, 0.0, 0.0), None, 1.0)))
    s.on_gnss("sim/gnss/uav3", b'{"v": 1, "kind": "gnss", "power_dbm": NaN}')
    assert s.in_force(2.0) == []
    assert sum(s.refused.values()) == 3


def test_a_renewed_counterfeit_is_in_force_from_its_first_signal():
    """A spoofer that renews its signal every 0.2 s captured the receiver from its first."""
    s = log()
    for k in range(10):
        t = 4.0 + 0.2 * k
        s.on_gnss("sim/gnss/ugv3", encode(GnssSpoof("ugv3", "red", -100.0, (1.0, 2.0, 0.0), None, t)))
    assert s.in_force(4.5) == [(AttackKind.GPS, IDS.index("ugv3"))]
    assert s.in_force(3.9) == []
