"""Diagnostics through ``logging``: one format, ``--log-level`` on every command, set up once
in each entry point; a bad level is one line and exit 2."""

import logging
import re
from pathlib import Path

import pytest

from groundstation import cli
from groundstation.drill.children import common_args
from groundstation.drill.config import DrillConfig
from groundstation.protocol import logs
from sim_vehicles import cli as sim_cli
from sim_vehicles import ugv
from sim_vehicles.adversary import jammer, spoofer
from sim_vehicles.uav import sim as uav

CASE = Path(__file__).resolve().parents[2] / "missions" / "paper_case_study.toml"
#: A debug line of ``keys init`` in :data:`logs.FORMAT`.
DEBUG_LINE = re.compile(r"^\d{4}-\d\d-\d\d \d\d:\d\d:\d\d,\d{3} DEBUG "
                        r"groundstation\.security\.keys: wrote .*uav\.key \(mode 0600\)$", re.M)


@pytest.fixture(autouse=True)
def _logging_as_it_was():
    """main() sets up logging for the process: put it back for the other tests."""
    root = logging.getLogger()
    saved = root.level, list(root.handlers), {n: logging.getLogger(n).level for n in logs.PROJECT}
    yield
    root.setLevel(saved[0])
    root.handlers[:] = saved[1]
    for name, level in saved[2].items():
        logging.getLogger(name).setLevel(level)


def test_debug_shows_a_line_the_default_hides(tmp_path, capsys):
    assert cli.main(["keys", "init", str(tmp_path / "a")]) == 0
    out, err = capsys.readouterr()
    assert "keys init: wrote" in out and "DEBUG" not in err, err
    assert cli.main(["keys", "init", str(tmp_path / "b"), "--log-level", "debug"]) == 0
    out, err = capsys.readouterr()
    assert "keys init: wrote" in out and DEBUG_LINE.search(err), err
    assert cli.main(["--log-level", "debug", "keys", "init", str(tmp_path / "c")]) == 0
    assert DEBUG_LINE.search(capsys.readouterr().err)


@pytest.mark.parametrize("argv", [
    ["keys", "init", "DIR", "--log-level", "loud"],
    ["--log-level", "verbose", "keys", "init", "DIR"],
    ["analyze", "DIR", "--log-level", "trace"],
])
def test_a_bad_level_is_one_line_and_exit_2(argv, tmp_path, capsys):
    argv = [str(tmp_path / a) if a == "DIR" else a for a in argv]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("groundstation: error: --log-level must be "
                                                   "one of debug, info, warning, error"), err
    assert not (tmp_path / "DIR").exists()


def test_the_simulators_refuse_a_bad_level_the_same_way(capsys):
    assert sim_cli.main(["ugv", str(CASE), "--log-level", "chatty"]) == 2
    err = capsys.readouterr().err
    assert err == ("sim-vehicles ugv: error: --log-level must be one of debug, info, warning, "
                   "error, got 'chatty'\n")


def test_every_command_takes_the_flag_and_the_drill_passes_it_on():
    p = cli._parser()
    for argv in (["simulate", "M"], ["plan", "M", "--team", "uav"], ["drill", "M"],
                 ["analyze", "P"], ["study"], ["keys", "init", "D"]):
        assert p.parse_args(argv).log_level == "info"
        assert p.parse_args([*argv, "--log-level", "warning"]).log_level == "warning"
        assert p.parse_args(["--log-level", "error", *argv]).log_level == "error"
    for module, extra in ((uav, ["--no-signing"]), (ugv, []), (spoofer, []), (jammer, [])):
        args = module.parser().parse_args([str(CASE), *extra, "--log-level", "debug"])
        assert args.log_level == "debug"
    cfg = DrillConfig(mission_path=CASE, log_level="DEBUG")
    assert common_args(cfg, "tcp/127.0.0.1:7447", "adversary")[-2:] == ["--log-level", "debug"]


def test_only_the_projects_loggers_follow_the_level():
    logs.configure("debug")
    assert logging.getLogger("groundstation.planner").getEffectiveLevel() == logging.DEBUG
    assert logging.getLogger("sim_vehicles.uav").getEffectiveLevel() == logging.DEBUG
    assert logging.getLogger("another.library").getEffectiveLevel() == logging.WARNING
    logs.configure("error")
    assert logging.getLogger("another.library").getEffectiveLevel() == logging.ERROR
    assert sum(isinstance(h, logs._Stderr) for h in logging.getLogger().handlers) == 1
