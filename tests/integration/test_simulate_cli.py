"""`groundstation simulate` as users run it: a real process, exit codes, files."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from groundstation.cli import main

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent


@pytest.mark.xdist_group("drills")  # it reads the session's make-demo drill (conftest.calm_drill)
def test_make_demo_command_writes_results_and_plots(calm_drill):
    assert calm_drill.code == 0, calm_drill.text
    doc = calm_drill.results()
    assert doc["converged_at"] is not None
    # the drill plays through GNSS noise and real latencies: within 10% of the team optimum
    assert doc["equilibrium_fraction_of_team_optimal"] >= 0.9
    assert len(doc["lambda2_believed"]) == len(doc["updates"]) == 20
    assert (calm_drill.out / "fig2a_configuration.png").stat().st_size > 1000
    assert str(calm_drill.out) in calm_drill.text  # says where the results are


def test_simulate_attack_all_writes_runs_and_comparison(tmp_path):
    out = tmp_path / "sim"
    argv = [str(BIN / "groundstation"), "simulate", str(ROOT / "missions" / "paper_case_study.toml"),
            "--attack", "all", "--out", str(out)]
    proc = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, timeout=240,
                          env={**os.environ, "COLUMNS": "120"})
    assert proc.returncode == 0, proc.stderr
    doc = json.loads((out / "results.json").read_text())
    assert doc["converged_at"] is not None
    # README: the equilibrium is 99.6% of the team optimum 5.725
    assert doc["equilibrium_fraction_of_team_optimal"] >= 0.99
    assert doc["team_optimal_lambda2"] == pytest.approx(5.725, abs=5e-3)
    for name in ("fig2a_configuration.png", "fig2b_lambda2.png", "fig3_attacks.png"):
        assert (out / name).stat().st_size > 1000
    for kind in ("gps", "jam", "dos"):
        run = json.loads((out / kind / "results.json").read_text())
        assert run["attack_analysis"][0]["kind"] == kind
    ranking = json.loads((out / "comparison.json").read_text())["ranking"]
    assert sorted(r["run"] for r in ranking) == ["dos", "gps", "jam"]
    assert "equilibrium at update" in proc.stdout


def test_one_row_per_update(tmp_path, capsys):
    code = main(["simulate", str(ROOT / "missions" / "paper_case_study.toml"), "--updates", "3",
                 "--no-team-optimal", "--out", str(tmp_path)])
    assert code == 0
    rows = [line for line in capsys.readouterr().out.splitlines()
            if re.match(r"^\s+\d+\s+(uav|ugv)\s", line)]
    assert [int(r.split()[0]) for r in rows] == [1, 2, 3]
    assert json.loads((tmp_path / "results.json").read_text())["updates"][2]["k"] == 3


def test_bad_mission_is_one_line_and_exit_2(tmp_path):
    bad = tmp_path / "bad.toml"
    text = (ROOT / "missions" / "paper_case_study.toml").read_text().replace("alpha = 5.0",
                                                                              "alpha = -1.0")
    bad.write_text(text)
    proc = subprocess.run([str(BIN / "groundstation"), "simulate", str(bad)], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "bad.toml" in lines[0] and "links.same_team.alpha" in lines[0]
    assert "Traceback" not in proc.stderr


@pytest.mark.parametrize(("flags", "message"), [
    (["--updates", "0"], "--updates must be an integer >= 1"),
    (["--attack-start", "0"], "--attack-start must be an integer >= 1"),
    (["--attack-duration", "-1"], "--attack-duration must be an integer >= 0"),
])
def test_bad_flag_is_one_line_and_exit_2(tmp_path, capsys, flags, message):
    assert main(["simulate", str(ROOT / "missions" / "paper_case_study.toml"), *flags,
                 "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
    assert not (tmp_path / "results.json").exists()


def test_missing_mission_file(tmp_path, capsys):
    assert main(["simulate", str(tmp_path / "none.toml")]) == 2
    assert "cannot read" in capsys.readouterr().err


def test_help_explains_the_commands():
    proc = subprocess.run([str(BIN / "groundstation"), "simulate", "--help"], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 0 and "--attack" in proc.stdout and "results.json" in proc.stdout
