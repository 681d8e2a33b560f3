"""The adversaries' target choice (worst case from the TRUE geometry) and their flags."""

from __future__ import annotations

import numpy as np
import pytest

from groundstation.mission import MissionError, parse_mission
from sim_vehicles.adversary.jammer import JammerConfig
from sim_vehicles.adversary.spoofer import SpooferConfig
from sim_vehicles.adversary.target import TargetError, parse_target, worst_target
from sim_vehicles.config import SimConfigError
from sim_vehicles.radio import measured_quality


def mission(positions: list[list[float]], radio: str = ""):
    """One ground team; same-team links full below 1 m, none beyond 1.5 m."""
    return parse_mission(f"""
name = "t"
origin = {{ lat_deg = 47.0, lon_deg = 8.0, alt_m = 400.0 }}
[links.same_team]
rho1_m = 1.0
rho2_m = 1.5
alpha = 5.0
[links.cross_team]
rho1_m = 1.0
rho2_m = 1.5
alpha = 5.0
[game]
updates = 4
max_step_m = 0.5
slot_s = 2.0
tolerance = 1e-3
[[teams]]
name = "ugv"
transport = "zenoh"
period = 1
offset = 0
min_separation_m = 0.5
altitude_m = [0.0, 0.0]
positions = {positions}
{radio}
""", "t.toml")


# Two clusters joined by one link ugv3-ugv4 (1.1 m); every other cross pair is beyond rho2.
DUMBBELL = [[0.0, 0.0, 0.0], [0.0, 0.8, 0.0], [0.7, 0.4, 0.0], [1.8, 0.4, 0.0], [2.5, 0.4, 0.0]]
# ugv1 in the middle of two pairs that cannot hear each other (1.6 m apart).
BOWTIE = [[0.0, 0.0, 0.0], [-0.8, 0.4, 0.0], [-0.8, -0.4, 0.0], [0.8, 0.4, 0.0], [0.8, -0.4, 0.0]]


def test_jamming_the_only_bridge_and_spoofing_the_best_connected_robot():
    m = mission(DUMBBELL)
    pos = m.positions_enu_m
    # the bridge is the link whose loss disconnects the network
    assert worst_target("jam", m, pos) == ("ugv3", "ugv4")
    # ugv3 hears ugv1, ugv2 at full strength and the bridge: the largest weighted degree
    assert worst_target("gps", m, pos) == ("ugv3",)


def test_flooding_and_spoofing_the_hub_of_a_bowtie():
    m = mission(BOWTIE)
    assert worst_target("dos", m, m.positions_enu_m) == ("ugv1",)
    assert worst_target("gps", m, m.positions_enu_m) == ("ugv1",)


def test_the_choice_follows_the_true_geometry_not_the_mission_start():
    m = mission(DUMBBELL)
    moved = m.positions_enu_m.copy()
    moved[[2, 3]] = moved[[3, 2]]  # ugv3 and ugv4 swapped places: ugv4 is now the hub
    assert worst_target("gps", m, moved) == ("ugv4",)


def test_no_link_to_jam_is_a_target_error():
    m = mission([[0.0, 0.0, 0.0], [5.0, 0.0, 0.0]])
    with pytest.raises(TargetError, match="no links"):
        worst_target("jam", m, m.positions_enu_m)


def test_named_targets():
    m = mission(DUMBBELL)
    assert parse_target("--target", "worst", m, link=True) is None
    assert parse_target("--target", "ugv1-ugv5", m, link=True) == ("ugv1", "ugv5")
    assert parse_target("--victim", "ugv2", m, link=False) == ("ugv2",)
    for bad in ("ugv1", "ugv1-ugv1", "ugv1-zz", "a-b-c"):
        with pytest.raises(TargetError, match="--target"):
            parse_target("--target", bad, m, link=True)
    with pytest.raises(TargetError, match="no vehicle 'uav9'"):
        parse_target("--victim", "uav9", m, link=False)


def test_flags_are_validated_with_one_line_naming_the_flag():
    m = mission(DUMBBELL)
    for kwargs, flag in [(dict(start_update=0), "--start-update"),
                         (dict(duration_updates=0), "--duration-updates"),
                         (dict(power_dbm=-130.0), "--power-dbm"),
                         (dict(drag_m_s=0.0), "--drag-m-s"),
                         (dict(strategy="x"), "--strategy"),
                         (dict(victim="ugv9"), "--victim")]:
        with pytest.raises(SimConfigError, match=flag) as exc:
            SpooferConfig(mission=m, **kwargs)
        assert "\n" not in str(exc.value)
    with pytest.raises(SimConfigError, match="--c2-too"):
        JammerConfig(mission=m, mode="node", target="ugv1", c2_too=True)
    with pytest.raises(SimConfigError, match="--target"):
        JammerConfig(mission=m, mode="node", target="ugv1-ugv2")


def test_attack_window_on_the_mission_clock():
    c = SpooferConfig(mission=mission(DUMBBELL), start_update=3, duration_updates=2)
    assert (c.start_t_s, c.end_t_s) == (4.0, 8.0)  # updates 3, 4 = [4 s, 8 s) at slot_s 2
    assert SpooferConfig(mission=mission(DUMBBELL)).end_t_s is None


def test_radio_quality_noise_key():
    assert mission(DUMBBELL).radio.quality_noise == 0.02
    assert mission(DUMBBELL, "[radio]\nquality_noise = 0.0").radio.quality_noise == 0.0
    for bad, why in [("-0.1", "must be >= 0"), ('"x"', "expected a finite number"),
                     ("2.0", "must be <= 0.25")]:
        with pytest.raises(MissionError, match=f"t.toml: radio.quality_noise: {why}"):
            mission(DUMBBELL, f"[radio]\nquality_noise = {bad}")
    with pytest.raises(MissionError, match="radio.gain: unknown key"):
        mission(DUMBBELL, "[radio]\ngain = 1")


def test_measured_quality_is_noisy_clipped_seeded_and_leaves_unheard_links_unheard():
    q = np.array([0.0, 0.01, 0.5, 0.999, 1.0] * 2000)
    a = measured_quality(q, 0.02, np.random.default_rng(5))
    b = measured_quality(q, 0.02, np.random.default_rng(5))
    assert np.array_equal(a, b)
    assert np.all(a[q == 0.0] == 0.0)
    assert a.min() >= 0.0 and a.max() <= 1.0
    mid = a[q == 0.5] - 0.5
    assert abs(mid.mean()) < 0.002 and 0.018 < mid.std() < 0.022
    assert np.array_equal(measured_quality(q, 0.0, np.random.default_rng(1)), q)


def test_a_team_victim_is_every_vehicle_of_the_team_with_one_common_drag():
    from sim_vehicles.adversary.spoofer import Spoofer, drag_heading
    from sim_vehicles.adversary.target import parse_victims

    m = mission(DUMBBELL)
    assert parse_victims("--victim", "team:ugv", m) == m.vehicle_ids
    assert parse_victims("--victim", "team:worst", m) is None  # chosen at the start
    assert parse_victims("--victim", "ugv2", m) == ("ugv2",)
    with pytest.raises(TargetError, match="no team 'uav'"):
        parse_victims("--victim", "team:uav", m)
    with pytest.raises(SimConfigError, match="--victim"):
        SpooferConfig(mission=m, victim="team:uav")
    s = Spoofer(SpooferConfig(mission=m, victim="team:ugv", strategy="drag", drag_m_s=0.5,
                              seed=4))
    s.targets = m.vehicle_ids
    s.truth = {v: tuple(p) for v, p in zip(m.vehicle_ids, DUMBBELL, strict=True)}
    s.capture_enu_m = {v: np.array(p) for v, p in zip(m.vehicle_ids, DUMBBELL, strict=True)}
    s.since_t_s = 10.0
    offsets = [s.claim(14.0, v) - np.array(p) for v, p in zip(m.vehicle_ids, DUMBBELL, strict=True)]
    expected = drag_heading(4) * 0.5 * 4.0  # 4 s at 0.5 m/s along the seeded heading
    assert all(np.allclose(o, expected) for o in offsets), offsets
    assert s.choose(np.array(DUMBBELL)) == ("ugv3",)  # a plain victim: the worst one
    s.config = SpooferConfig(mission=m, victim="team:worst")
    assert s.choose(np.array(DUMBBELL)) == m.vehicle_ids  # its whole team
