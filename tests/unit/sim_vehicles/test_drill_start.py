"""A process started by a drill (``--t0-from-drill``): the flag excludes ``--t0-wall``; when
a simulator adopts the drill's clock, mission time jumps and what it keeps in mission time
moves with it (an offboard vehicle stays offboard, the radios heard stay heard)."""

from pathlib import Path

import numpy as np
import pytest

from groundstation.cli import main as groundstation_main
from groundstation.protocol.clock import PENDING_T0_LEAD_S, MissionClock
from sim_vehicles import ugv
from sim_vehicles.adversary import jammer
from sim_vehicles.gnss import GnssReceiver
from sim_vehicles.kinematics import KinematicLimits
from sim_vehicles.radio import NeighbourTable
from sim_vehicles.vehicle import Mode, SimVehicle

SPEEDUP = 5.0
CASE_STUDY = Path(__file__).resolve().parents[3] / "missions" / "paper_case_study.toml"
BOTH = ["--t0-wall", "1800000000", "--t0-from-drill"]


@pytest.mark.parametrize("main", [ugv.main, jammer.main,
                                  lambda argv: groundstation_main(["plan", "--team", "ugv", *argv])],
                         ids=["ugv", "jammer", "plan"])
def test_t0_wall_and_t0_from_drill_together_are_one_line_exit_2(main, capsys):
    assert main([str(CASE_STUDY), *BOTH]) == 2
    err = capsys.readouterr().err
    assert "--t0-wall and --t0-from-drill exclude each other" in err and err.count("\n") == 1


def test_adopting_a_t0_returns_the_jump_of_mission_time():
    wall = [1000.0]
    clock = MissionClock(SPEEDUP, 1000.0 + PENDING_T0_LEAD_S, wall=lambda: wall[0])
    before = clock.now_s()
    assert before == pytest.approx(-PENDING_T0_LEAD_S * SPEEDUP)  # far below any game time
    jump = clock.adopt(1001.5)
    assert clock.now_s() == pytest.approx(-1.5 * SPEEDUP) == pytest.approx(before + jump)
    assert clock.t0_wall == 1001.5 and jump > 0
    with pytest.raises(ValueError, match="finite"):
        clock.adopt(float("nan"))


def offboard_uav(t_s: float) -> SimVehicle:
    v = SimVehicle("uav1", "uav", (0.0, 0.0, 3.0), KinematicLimits(2.0, 2.0), GnssReceiver(0.0))
    v.arm()
    v.set_setpoint((1.0, 0.0, 3.0), t_s)
    assert v.set_mode(Mode.OFFBOARD, t_s)
    return v


def test_an_offboard_vehicle_stays_offboard_across_the_jump_when_rebased():
    rng = np.random.default_rng(0)
    jump = 18000.0
    kept, missed = offboard_uav(-18010.0), offboard_uav(-18010.0)
    kept.rebase(jump)
    for v in (kept, missed):
        v.tick(-18010.0 + 0.05 + jump, 0.05, rng)
    assert kept.mode == Mode.OFFBOARD and kept.failsafes == 0
    assert missed.mode == Mode.HOLD and missed.failsafes == 1  # what rebase prevents


def test_the_radios_heard_stay_heard_across_the_jump():
    table = NeighbourTable(window_s=1.0)
    table.observe("ugv2", 0.8, -18010.0)
    table.rebase(18000.0)
    assert table.neighbours(-9.8) == {"ugv2": 0.8}
    assert table.neighbours(-8.5) == {}  # and age as before
