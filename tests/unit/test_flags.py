"""One rule per numeric flag, the same in every command; bad values exit 2 with one line."""

import math
from pathlib import Path

import pytest

from groundstation import cli
from groundstation.protocol.flags import RULES, FlagError, check
from sim_vehicles import cli as sim_cli

CASE = str(Path(__file__).resolve().parents[2] / "missions" / "paper_case_study.toml")


@pytest.mark.parametrize(("flag", "good", "bad"), [
    ("--warmup", [0.001, 10, 1e6], [0, -5, math.nan, math.inf]),
    ("--speedup", [0.01, 1000], [0, -1, 1000.5, math.nan]),
    ("--c2-loss", [0, 0.5, 0.999], [1, -0.1, math.nan]),
    ("--updates", [1, 40], [0, -3, 2.5]),
    ("--attack-duration", [0, 3], [-1]),
    ("--rate", [100, 0.5], [0, 100.5]),
])
def test_each_rule_takes_its_range_and_names_the_flag(flag, good, bad):
    for v in good:
        assert check(flag, v) == v
    for v in bad:
        with pytest.raises(FlagError, match=f"^{flag} must be "):
            check(flag, v)


def test_integers_come_back_as_int_and_optional_flags_pass_none():
    assert isinstance(check("--seed", 3.0), int)
    assert check("--duration", None, optional=True) is None
    with pytest.raises(FlagError, match="got nothing"):
        check("--duration", None)
    with pytest.raises(FlagError):
        check("--seed", True)
    assert all(flag.startswith("--") for flag in RULES)


@pytest.mark.parametrize("argv", [
    ["drill", CASE, "--warmup", "-5"],
    ["drill", CASE, "--warmup", "0"],
    ["drill", CASE, "--c2-loss", "1"],
    ["drill", CASE, "--attack-start", "0"],
    ["drill", CASE, "--foxglove", "host:port"],
    ["plan", CASE, "--team", "uav", "--stale-s", "-1"],
    ["simulate", CASE, "--attack-duration", "-2"],
])
def test_a_bad_flag_exits_2_with_one_line_naming_it(argv, capsys):
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("groundstation: error: --"), err
    assert argv[-2] in err


def test_the_simulators_use_the_same_rules(capsys):
    assert sim_cli.main(["ugv", CASE, "--c2-loss", "1.5"]) == 2
    err = capsys.readouterr().err
    assert "--c2-loss must be a finite number in [0, 1)" in err and err.count("\n") == 1
