"""`groundstation plan` exit codes as a user sees them: bad input is one line and 2 (no
traceback), a UDP port in use is one line naming it and 1, SIGINT is 130 and leaves no child."""

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from proc_helpers import processes_with

from groundstation.drill.supervise import free_udp_ports

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[2]
CASE = str(ROOT / "missions" / "paper_case_study.toml")
GS = str(Path(sys.executable).parent / "groundstation")


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([GS, *args], capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize("args, needle", [
    (["plan", CASE, "--team", "uav", "--speedup", "0"],
     "--speedup must be a finite number in (0, 1000], got 0"),
    (["plan", CASE, "--team", "uav", "--speedup", "1001"], "--speedup must be a finite number in (0, 1000]"),
    (["plan", CASE, "--team", "uav", "--updates", "0"], "--updates must be an integer >= 1"),
    (["plan", CASE, "--team", "uav", "--stale-s", "0"], "--stale-s must be a finite number > 0"),
    (["plan", CASE, "--team", "uav", "--t0-wall", "nan"],
     "--t0-wall must be a finite number > 0 (Unix seconds)"),
    (["plan", CASE, "--team", "tank"], "no team named 'tank'"),
    (["plan", CASE, "--team", "uav", "--signing-key", "/nonexistent/uav.key"], "cannot read signing key"),
    (["plan", CASE, "--team", "uav", "--mavlink-gcs", "udpout://127.0.0.1:14540"], "udpin"),
    (["plan", CASE, "--team", "ugv", "--c2", "pymavlink"],
     "--c2 pymavlink does not fit team ugv (transport zenoh)"),
    (["plan", CASE, "--team", "uav", "--c2", "zenoh"], "--c2 zenoh does not fit team uav"),
    (["drill", CASE, "--speedup", "-1"], "--speedup"),
    (["drill", CASE, "--c2-loss", "1.5"], "--c2-loss"),
    (["drill", CASE, "--insecure", "--insider"], "--insider needs security"),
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


SIM = str(Path(sys.executable).parent / "sim-vehicles")


@pytest.fixture(scope="module")
def keys_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("keys") / "keys"
    assert run("keys", "init", str(d)).returncode == 0
    return d


def _steal(bundle: Path, src: Path) -> None:
    fd = os.open(bundle / src.name, os.O_WRONLY | os.O_CREAT, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(src.read_bytes())


@pytest.mark.parametrize("who", ["plan-ugv", "ugv-sim", "spoofer"])
@pytest.mark.parametrize("given", ["whole folder", "ca.key", "another role's key",
                                   "another role's bundle"])
def test_a_process_refuses_a_bundle_that_is_not_only_its_own(keys_dir, tmp_path, who, given):
    """Each process holds its own credential only: handed more (or another's), it refuses in
    one line, exit 2, before opening anything."""
    role = {"plan-ugv": "ugv-planner", "ugv-sim": "ugv-sim", "spoofer": "adversary"}[who]
    bundle = tmp_path / role
    bundle.mkdir(mode=0o700)
    for f in (keys_dir / role).iterdir():
        _steal(bundle, f)
    if given == "whole folder":
        bundle = keys_dir
    elif given == "ca.key":
        _steal(bundle, keys_dir / "ca" / "ca.key")
    elif given == "another role's key":
        _steal(bundle, keys_dir / "uav-planner" / "uav-planner.key")
    else:
        bundle = keys_dir / "uav-sim"
    argv = {"plan-ugv": [GS, "plan", CASE, "--team", "ugv"],
            "ugv-sim": [SIM, "ugv", CASE], "spoofer": [SIM, "spoofer", CASE]}[who]
    p = subprocess.run([*argv, "--security", str(bundle), "--updates", "1"][
        : None if who == "plan-ugv" else -2], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2, (p.stdout, p.stderr)
    lines = [ln for ln in p.stderr.strip().splitlines() if ln]
    assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    assert str(bundle) in lines[0] or "bundle" in lines[0], lines[0]


def test_planner_after_the_game_ended_says_so(tmp_path):
    p = run("plan", CASE, "--team", "ugv", "--updates", "2", "--t0-wall", str(time.time() - 100))
    assert p.returncode == 1
    assert "nothing to play" in p.stdout


def test_a_udp_port_in_use_is_one_line_naming_it_exit_1():
    base = free_udp_ports(6)
    taken = base + 2  # UAV 3's port (base + k - 1)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as squatter:
        squatter.bind(("127.0.0.1", taken))
        p = run("plan", CASE, "--team", "uav", "--mavlink-gcs", f"udpin://127.0.0.1:{base}")
    assert p.returncode == 1, (p.stdout, p.stderr)
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and str(taken) in lines[0] and "Traceback" not in p.stderr, p.stderr
    assert lines[0].startswith("groundstation: error: ")


@pytest.mark.drill  # a planner process that runs until Ctrl-C
def test_sigint_of_a_running_planner_exits_130_and_leaves_no_child(tmp_path):
    marker = f"gs-sigint-{os.getpid()}-{time.monotonic_ns()}"
    out = tmp_path / marker  # the marker in the command line finds the planner and its children
    base = free_udp_ports(6)
    proc = subprocess.Popen([GS, "plan", CASE, "--team", "uav", "--out", str(out),
                             "--mavlink-gcs", f"udpin://127.0.0.1:{base}",
                             "--t0-wall", repr(time.time() + 3600)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        line = proc.stdout.readline()  # the start line: links open, handlers installed
        assert line.startswith("uav planner: 6 vehicles"), (line, proc.stderr.read())
        proc.send_signal(signal.SIGINT)
        code = proc.wait(60)
        err = proc.stderr.read()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)
        proc.stdout.close()
        proc.stderr.close()
    assert code == 130, err
    assert "Traceback" not in err, err
    deadline = time.monotonic() + 30
    while group_alive(proc.pid) or processes_with(marker):
        assert time.monotonic() < deadline, processes_with(marker)
        time.sleep(0.2)


def group_alive(pgid: int) -> bool:
    """True while any process of the group (the planner's session: every child) is left."""
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True
