"""GNSS receiver model: noise statistics, capture by a stronger counterfeit."""

from pathlib import Path

import numpy as np
import pytest

from groundstation.mission import load_mission
from sim_vehicles.gnss import FIX_3D, FIX_RTK_FIXED, SKY, GnssReceiver, GnssSignal

ROOT = Path(__file__).resolve().parents[3]

TRUE = np.array([3.0, -2.0, 1.5])


def test_noise_statistics_match_noise_m():
    rx = GnssReceiver(noise_m=0.5)
    rng = np.random.default_rng(1)
    fixes = np.array([rx.measure(TRUE, i * 0.1, rng).position_enu_m for i in range(4000)])
    err = fixes - TRUE
    assert np.abs(err.mean(axis=0)).max() < 0.05
    assert err.std(axis=0) == pytest.approx([0.5, 0.5, 0.5], rel=0.06)


def test_default_noise_is_the_missions_rtk_grade():
    team = load_mission(ROOT / "missions" / "paper_case_study.toml").teams[0]
    rx = GnssReceiver(team.gnss_noise_m)
    assert rx.noise_m == pytest.approx(0.02) and rx.fix_type == FIX_RTK_FIXED
    assert GnssReceiver(1.5).fix_type == FIX_3D
    fix = rx.measure(TRUE, 0.0, np.random.default_rng(0))
    assert fix.source == SKY and np.linalg.norm(np.array(fix.position_enu_m) - TRUE) < 0.2


def test_stronger_counterfeit_captures_weaker_does_not():
    rx = GnssReceiver(noise_m=0.0, sky_power_dbm=-130.0)
    rng = np.random.default_rng(2)
    weak = GnssSignal("spoofer", -135.0, (50.0, 50.0, 0.0))
    strong = GnssSignal("spoofer", -120.0, (7.0, 8.0, 0.0))
    fix = rx.measure(TRUE, 1.0, rng, [weak])
    assert fix.source == SKY and fix.position_enu_m == pytest.approx(tuple(TRUE))
    fix = rx.measure(TRUE, 1.0, rng, [weak, strong])
    assert fix.source == "spoofer" and fix.position_enu_m == pytest.approx((7.0, 8.0, 0.0))
    tie = GnssSignal("tie", -130.0, (1.0, 1.0, 1.0))
    assert rx.measure(TRUE, 1.0, rng, [tie]).source == SKY


def test_strongest_of_several_counterfeits_wins_and_noise_applies():
    rx = GnssReceiver(noise_m=0.1)
    a = GnssSignal("a", -110.0, (1.0, 0.0, 0.0))
    b = GnssSignal("b", -100.0, (0.0, 9.0, 0.0))
    rng = np.random.default_rng(3)
    fixes = [rx.measure(TRUE, 0.0, rng, [a, b]) for _ in range(500)]
    assert {f.source for f in fixes} == {"b"}
    pos = np.array([f.position_enu_m for f in fixes])
    assert pos.mean(axis=0) == pytest.approx([0.0, 9.0, 0.0], abs=0.02)
    assert pos.std(axis=0) == pytest.approx([0.1] * 3, rel=0.15)


def test_negative_noise_rejected():
    with pytest.raises(ValueError):
        GnssReceiver(noise_m=-1.0)
