"""The model is pure: no transport or plotting imported, no socket opened, no clock read."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_model_imports_no_io_and_opens_no_socket():
    # numpy.testing (pulled in by cvxpy) imports the socket module through email.utils,
    # so "socket not in sys.modules" cannot hold; instead no socket may be created.
    code = (
        "import socket, sys\n"
        "def refuse(*a, **k): raise AssertionError('the model opened a socket')\n"
        "socket.socket = refuse\n"
        "import groundstation.model.game as g, groundstation.mission as m\n"
        f"mission = m.load_mission(r'{ROOT / 'missions' / 'paper_case_study.toml'}')\n"
        "g.play(mission.game_spec(), updates=2, with_team_optimal=False)\n"
        "bad = [n for n in ('pymavlink', 'zenoh', 'matplotlib', 'mavsdk', 'rich', 'mcap')\n"
        "       if n in sys.modules]\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == ""


def test_model_sources_import_no_io_modules():
    forbidden = ("socket", "zenoh", "pymavlink", "matplotlib", "time", "random", "mavsdk")
    offenders = []
    for p in (ROOT / "groundstation" / "model").glob("*.py"):
        for line in p.read_text().splitlines():
            words = line.split()
            if words[:1] in (["import"], ["from"]) and words[1].split(".")[0] in forbidden:
                offenders.append(f"{p.name}: {line.strip()}")
    # planning's injected default clock (clock=time.perf_counter) times solve_ms
    assert offenders == ["planning.py: import time"]


def test_groundstation_never_imports_sim_vehicles():
    offenders = [p.name for p in (ROOT / "groundstation").rglob("*.py")
                 if "import sim_vehicles" in p.read_text() or "from sim_vehicles" in p.read_text()]
    assert offenders == []


def test_model_sources_never_name_the_mission_module():
    offenders = [p.name for p in (ROOT / "groundstation" / "model").glob("*.py")
                 if "groundstation.mission" in p.read_text() or "import mission" in p.read_text()]
    assert offenders == []
