"""SimProcess's shared parts: validated configs, team picking, C2 loss counting (no sockets)."""

from __future__ import annotations

import math
from dataclasses import FrozenInstanceError, replace
from pathlib import Path

import numpy as np
import pytest

from groundstation.mission import MissionError, load_mission
from sim_vehicles import ugv
from sim_vehicles.config import SimConfigError, pick_team
from sim_vehicles.process import C2Loss
from sim_vehicles.uav import sim as uav

CASE_STUDY = Path(__file__).resolve().parents[3] / "missions" / "paper_case_study.toml"
MISSION = load_mission(CASE_STUDY)


def test_configs_from_the_same_flags_agree_on_the_shared_settings():
    shared = [str(CASE_STUDY), "--speedup", "5", "--t0-wall", "1700000000.5", "--seed", "7",
              "--c2-loss", "0.25", "--setpoint-timeout", "2", "--zenoh-connect",
              "tcp/127.0.0.1:7447", "--duration", "30"]
    u = uav.UavSimConfig.from_args(uav.parser().parse_args([*shared, "--no-signing"]))
    g = ugv.UgvConfig.from_args(ugv.parser().parse_args([*shared, "--rate-hz", "20"]))
    assert (u.team, g.team) == ("uav", "ugv")  # each picks the mission's team of its transport
    for c in (u, g):
        assert (c.speedup, c.t0_wall, c.seed, c.c2_loss) == (5.0, 1700000000.5, 7, 0.25)
        assert (c.setpoint_timeout_s, c.duration_s) == (2.0, 30.0)
        assert c.zenoh_connect == ("tcp/127.0.0.1:7447",) and c.zenoh_mode == "peer"
    assert g.rate_hz == 20.0 and u.signing_key is None
    assert [a.port for a in u.gcs] == [14540 + k for k in range(6)]
    with pytest.raises(FrozenInstanceError):
        g.speedup = 2.0  # type: ignore[misc]


@pytest.mark.parametrize(("field", "value", "flag"), [
    ("speedup", 0.0, "--speedup"), ("speedup", 1001.0, "--speedup"),
    ("t0_wall", math.nan, "--t0-wall"), ("c2_loss", -0.1, "--c2-loss"),
    ("c2_loss", 1.5, "--c2-loss"), ("setpoint_timeout_s", 0.0, "--setpoint-timeout"),
    ("setpoint_timeout_s", math.inf, "--setpoint-timeout"), ("duration_s", -1.0, "--duration"),
    ("seed", -1, "--seed"), ("zenoh_mode", "router", "--zenoh-mode"),
    ("rate_hz", 0.0, "--rate-hz"), ("beacon_rate_hz", math.nan, "--beacon-rate-hz"),
])
def test_a_bad_setting_is_one_line_naming_its_flag(field, value, flag):
    good = ugv.UgvConfig(mission=MISSION, team="ugv")
    with pytest.raises(SimConfigError) as exc:
        replace(good, **{field: value})
    assert str(exc.value).startswith(flag) and "\n" not in str(exc.value)


def test_a_config_is_checked_against_its_mission():
    with pytest.raises(SimConfigError, match="--team uav: the team uses mavlink, not zenoh"):
        ugv.UgvConfig(mission=MISSION, team="uav")
    gcs = uav.vehicle_addresses("udpout://127.0.0.1:14540", 6)
    with pytest.raises(SimConfigError, match="--gcs: 5 addresses for 6 vehicles"):
        uav.UavSimConfig(mission=MISSION, team="uav", gcs=gcs[:5], signing_key=None)
    with pytest.raises(SimConfigError, match="--signing-key"):
        uav.UavSimConfig(mission=MISSION, team="uav", gcs=gcs, signing_key=b"short")


def test_team_picking():
    assert pick_team(MISSION, None, "mavlink") == "uav"
    assert pick_team(MISSION, None, "zenoh") == "ugv"
    assert pick_team(MISSION, "ugv", "zenoh") == "ugv"
    with pytest.raises(SimConfigError, match="not mavlink"):
        pick_team(MISSION, "ugv", "mavlink")
    with pytest.raises(SimConfigError, match="no team with transport = 'serial'"):
        pick_team(MISSION, None, "serial")
    with pytest.raises(MissionError, match="no team named 'boats'"):
        pick_team(MISSION, "boats", "zenoh")


def test_both_simulators_refuse_bad_input_the_same_way(capsys):
    for sim in (uav, ugv):
        for argv in ([str(CASE_STUDY), "--speedup", "0"], [str(CASE_STUDY), "--seed", "x"],
                     [str(CASE_STUDY), "--team", "boats"]):
            assert sim.main([*argv, "--no-signing"] if sim is uav else argv) == 2, argv
            err = capsys.readouterr().err
            assert err.startswith(f"{sim.PROG}: error: ") and err.count("\n") == 1, err


def test_c2_loss_counts_every_packet_both_ways():
    loss = C2Loss(0.25, np.random.default_rng(11))
    kept_in = sum(loss.keep_in() for _ in range(4000))
    packets = list(range(4000))
    kept_out = loss.keep_out(packets)
    assert kept_in == loss.passed_in and loss.seen_in == 4000
    assert len(kept_out) == loss.passed_out and loss.seen_out == 4000
    assert kept_out == sorted(set(kept_out)) and set(kept_out) <= set(packets)  # order kept
    sigma = math.sqrt(4000 * 0.25 * 0.75)  # Bernoulli(0.25) losses: within 5 sigma of 1000
    assert abs(loss.lost_in - 1000) < 5 * sigma and abs(loss.lost_out - 1000) < 5 * sigma


def test_c2_loss_is_reproducible_from_its_seed_and_free_when_off():
    def decisions(seed: int) -> list[bool]:
        loss = C2Loss(0.5, np.random.default_rng(seed))
        return [loss.keep_in() for _ in range(200)]

    assert decisions(3) == decisions(3) and decisions(3) != decisions(4)
    rng = np.random.default_rng(5)
    off = C2Loss(0.0, rng)
    assert all(off.keep_in() for _ in range(100)) and off.keep_out([1, 2]) == [1, 2]
    assert (off.lost_in, off.lost_out, off.passed_in) == (0, 0, 100)
    assert rng.random() == np.random.default_rng(5).random()  # no draws spent on p = 0
    gone = C2Loss(1.0, np.random.default_rng(5))
    assert not gone.keep_in() and gone.keep_out([1, 2, 3]) == [] and gone.lost_out == 3
