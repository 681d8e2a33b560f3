"""`groundstation plan` and `drill` refuse bad input with one line and exit 2 (no traceback)."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
CASE = str(ROOT / "missions" / "paper_case_study.toml")
GS = str(Path(sys.executable).parent / "groundstation")


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([GS, *args], capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize("args, needle", [
    (["plan", CASE, "--team", "uav", "--speedup", "0"], "--speedup must be > 0"),
    (["plan", CASE, "--team", "uav", "--updates", "0"], "--updates must be >= 1"),
    (["plan", CASE, "--team", "uav", "--t0-wall", "nan"], "t0_wall must be finite"),
    (["plan", CASE, "--team", "tank"], "no team named 'tank'"),
    (["plan", CASE, "--team", "uav", "--signing-key", "/nonexistent/uav.key"], "cannot read signing key"),
    (["plan", CASE, "--team", "uav", "--mavlink-gcs", "udpout://127.0.0.1:14540"], "udpin"),
    (["plan", CASE, "--team", "ugv", "--c2", "pymavlink"], "does not fit team ugv"),
    (["drill", CASE, "--speedup", "-1"], "--speedup must be > 0"),
    (["drill", CASE, "--c2-loss", "1.5"], "--c2-loss"),
])
def test_bad_input_is_one_line_exit_2(args, needle):
    p = run(*args)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], p.stderr


def test_bad_key_file_content(tmp_path):
    key = tmp_path / "uav.key"
    key.write_text("not hex\n")
    p = run("plan", CASE, "--team", "uav", "--signing-key", str(key))
    assert p.returncode == 2 and "64 hex characters" in p.stderr and "Traceback" not in p.stderr


def test_planner_after_the_game_ended_says_so(tmp_path):
    import time

    p = run("plan", CASE, "--team", "ugv", "--updates", "2", "--t0-wall", str(time.time() - 100))
    assert p.returncode == 1
    assert "nothing to play" in p.stdout
