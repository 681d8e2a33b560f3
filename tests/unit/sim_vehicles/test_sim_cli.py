"""``sim-vehicles`` dispatch and the UGV simulator's argument and mission errors (no sockets)."""

from pathlib import Path

import pytest

from groundstation.mission import MissionError, load_mission
from sim_vehicles import cli, ugv

CASE_STUDY = Path(__file__).resolve().parents[3] / "missions" / "paper_case_study.toml"


def test_help_and_unknown_subcommand(capsys):
    assert cli.main(["--help"]) == 0
    assert "ugv" in capsys.readouterr().out
    assert cli.main([]) == 2
    assert cli.main(["boat"]) == 2
    assert "unknown subcommand 'boat'" in capsys.readouterr().err
    assert cli.main(["ugv", "--help"]) == 0
    out = capsys.readouterr().out
    assert "--zenoh-connect" in out and "--speedup" in out


def test_missing_mission_is_exit_2_one_line(capsys):
    assert ugv.main(["/nonexistent/mission.toml"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("sim-vehicles ugv: error: /nonexistent/mission.toml: cannot read")
    assert err.count("\n") == 1


def test_mavlink_team_and_bad_numbers_refused(capsys):
    assert ugv.main([str(CASE_STUDY), "--team", "uav"]) == 2
    assert "hosts Zenoh teams" in capsys.readouterr().err
    assert ugv.main([str(CASE_STUDY), "--team", "boats"]) == 2
    assert "no team named 'boats'" in capsys.readouterr().err
    assert ugv.main([str(CASE_STUDY), "--speedup", "0"]) == 2
    assert ugv.main([str(CASE_STUDY), "--c2-loss", "2"]) == 2
    assert ugv.main([str(CASE_STUDY), "--rate-hz", "x"]) == 2


def test_team_selection_and_vehicles_on_the_ground():
    mission = load_mission(CASE_STUDY)
    assert ugv.pick_team(mission, None) == "ugv"
    with pytest.raises(MissionError):
        ugv.pick_team(mission, "uav")
    vehicles = ugv.build_vehicles(mission, "ugv")
    assert list(vehicles) == list(mission.team("ugv").vehicle_ids)
    for v, p in zip(vehicles.values(), mission.team("ugv").positions_enu_m, strict=True):
        assert v.ground and v.position_enu_m[2] == 0.0
        assert tuple(v.position_enu_m[:2]) == pytest.approx(p[:2])


def test_non_finite_t0_wall_refused(capsys):
    assert ugv.main([str(CASE_STUDY), "--t0-wall", "nan"]) == 2
    assert "--t0-wall finite" in capsys.readouterr().err
