"""``sim-vehicles`` dispatch and the UGV simulator's argument and mission errors (no sockets)."""

import subprocess
import sys
from pathlib import Path

import pytest

from groundstation.mission import MissionError, load_mission
from sim_vehicles import cli, ugv
from sim_vehicles.config import SimConfigError, pick_team
from sim_vehicles.process import build_vehicles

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
    assert "--team uav: the team uses mavlink, not zenoh" in capsys.readouterr().err
    assert ugv.main([str(CASE_STUDY), "--team", "boats"]) == 2
    assert "no team named 'boats'" in capsys.readouterr().err
    for flags, flag in ((["--speedup", "0"], "--speedup"), (["--c2-loss", "2"], "--c2-loss"),
                        (["--rate-hz", "x"], "--rate-hz"), (["--rate-hz", "0"], "--rate-hz"),
                        (["--setpoint-timeout", "-1"], "--setpoint-timeout")):
        assert ugv.main([str(CASE_STUDY), *flags]) == 2, flags
        err = capsys.readouterr().err
        assert err.startswith("sim-vehicles ugv: error: ") and flag in err, err
        assert err.count("\n") == 1, err


def test_team_selection_and_vehicles_on_the_ground():
    mission = load_mission(CASE_STUDY)
    assert pick_team(mission, None, "zenoh") == "ugv"
    with pytest.raises(SimConfigError):
        pick_team(mission, "uav", "zenoh")
    with pytest.raises(MissionError):
        pick_team(mission, "boats", "zenoh")
    vehicles = build_vehicles(mission, "ugv", ground=True)
    assert list(vehicles) == list(mission.team("ugv").vehicle_ids)
    for v, p in zip(vehicles.values(), mission.team("ugv").positions_enu_m, strict=True):
        assert v.ground and v.position_enu_m[2] == 0.0
        assert tuple(v.position_enu_m[:2]) == pytest.approx(p[:2])


def test_non_finite_t0_wall_refused(capsys):
    assert ugv.main([str(CASE_STUDY), "--t0-wall", "nan"]) == 2
    err = capsys.readouterr().err
    assert "--t0-wall must be a finite number > 0 (Unix seconds)" in err and err.count("\n") == 1


@pytest.mark.integration  # starts the installed console script as a process
def test_installed_console_script_dispatches_and_refuses_bad_input():
    script = Path(sys.executable).parent / "sim-vehicles"  # what `pip install` put in the venv
    assert script.is_file(), f"console script sim-vehicles is not installed at {script}"
    shown = subprocess.run([str(script), "--help"], capture_output=True, text=True, timeout=60)
    assert shown.returncode == 0 and "ugv" in shown.stdout, shown.stderr
    bad = subprocess.run([str(script), "boat"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2
    assert "unknown subcommand 'boat'" in bad.stderr and bad.stderr.count("\n") == 1, bad.stderr
